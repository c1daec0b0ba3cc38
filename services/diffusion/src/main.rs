//! `diffusion`: the one binary of diffusion-net. Thin: every subcommand parses its flags, calls
//! into the libraries and reports. Errors print as one line on stderr; a configuration error
//! (bad scenario, bad flag value) exits with 2, any other failure with 1.

mod analyze;
mod certs;
mod control;
mod dashboard;
mod health;
mod node;
mod plot;
mod probe;
mod router;
mod run;
mod session;
mod shutdown;
mod simulate;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use diffusion_estimator::ConfigError;
use diffusion_node::ConfigFileError;

/// A bad flag value or combination: reported like a configuration error (exit 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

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
    /// One node of a deployment: its own zenoh session, until done or Ctrl-C/SIGTERM.
    Node(node::Args),
    /// The control API of a deployment (REST): reconfigures the live nodes over zenoh.
    Control(control::Args),
    /// The live rerun dashboard of a deployment: every node's telemetry, until Ctrl-C/SIGTERM.
    Dashboard(dashboard::Args),
    /// A zenoh router for a deployment (nodes, control and dashboard as its clients).
    Router(router::Args),
    /// Certificates, keys, the router's ACL and an API token for a secured deployment.
    Certs(certs::Args),
    /// Health check of a service (`http://...` answers 2xx, or `tcp/HOST:PORT` accepts), for
    /// images without a shell.
    Probe(probe::Args),
}

fn main() -> ExitCode {
    // One process-wide rustls provider, ring (what zenoh's TLS links use): with both ring and
    // aws-lc-rs compiled in (the dashboard's dependencies bring the latter), rustls cannot
    // pick one by itself. Installing fails only if one is already installed, which is fine.
    #[allow(deprecated)] // ring has no post-quantum key exchange; zenoh's links use it anyway
    let _ = rustls::crypto::ring::default_provider().install_default();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(args) => simulate::run(args),
        Command::Analyze(args) => analyze::run(args),
        Command::Run(args) => run::run(args),
        Command::Node(args) => node::run(args),
        Command::Control(args) => control::run(args),
        Command::Dashboard(args) => dashboard::run(args),
        Command::Router(args) => router::run(args),
        Command::Probe(args) => probe::run(args),
        Command::Certs(args) => certs::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            let line = format!("{err:#}").replace('\n', " ");
            eprintln!("error: {line}");
            if err.downcast_ref::<ConfigError>().is_some()
                || err.downcast_ref::<ConfigFileError>().is_some()
                || err.downcast_ref::<UsageError>().is_some()
            {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
