//! `diffusion`: the one binary of diffusion-net, every subcommand (the subcommands live in the
//! package's library, shared with the slim `diffusion-service`).

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use diffusion_cli::{ServiceCommand, analyze, dashboard, deploy, run, simulate};

/// Distributed adaptive estimation with single-bit and reduced-dimension diffusion.
#[derive(Debug, Parser)]
#[command(name = "diffusion", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Monte-Carlo simulation of a scenario: writes msd.csv, summary.json and msd.png.
    Simulate(simulate::Args),
    /// Mean stability and theoretical steady-state MSD of a scenario, as JSON on stdout.
    Analyze(analyze::Args),
    /// The paper network in-process over zenoh, with a live progress line (the main job).
    Run(run::Args),
    /// The live rerun dashboard of a deployment: every node's telemetry, until Ctrl-C/SIGTERM.
    Dashboard(dashboard::Args),
    /// Writes a deployment from a network file: `deploy compose` (the compose files, the
    /// network file, the identity plan), for any size.
    Deploy(deploy::Args),
    // node, control, router, certs, probe, feed (also in diffusion-service)
    #[command(flatten)]
    Service(ServiceCommand),
}

fn main() -> ExitCode {
    diffusion_cli::install_crypto_provider();
    let cli = Cli::parse();
    diffusion_cli::exit(match cli.command {
        Command::Simulate(args) => simulate::run(args),
        Command::Analyze(args) => analyze::run(args),
        Command::Run(args) => run::run(args),
        Command::Dashboard(args) => dashboard::run(args),
        Command::Deploy(args) => deploy::run(args),
        Command::Service(command) => command.run(),
    })
}
