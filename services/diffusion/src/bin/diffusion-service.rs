//! `diffusion-service`: the slim binary of a deployment's containers: a node, the control
//! service, the zenoh router, the certificates and the health probe, the same subcommands and
//! flags as `diffusion`'s, without the dashboard (no rerun linked in). The slim image installs
//! it as `/usr/local/bin/diffusion`, so a compose file names the same commands for both images.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use diffusion_cli::{certs, control, node, probe, router};

/// diffusion-net's services for a deployment (the dashboard is in the full `diffusion` binary).
#[derive(Debug, Parser)]
#[command(name = "diffusion", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// One node of a deployment: its own zenoh session, until done or Ctrl-C/SIGTERM.
    Node(node::Args),
    /// The control API of a deployment (REST): reconfigures the live nodes over zenoh.
    Control(control::Args),
    /// A zenoh router for a deployment (nodes, control and dashboard as its clients).
    Router(router::Args),
    /// Certificates, keys, the router's ACL and an API token for a secured deployment.
    Certs(certs::Args),
    /// Health check of a service (`http://...` answers 2xx, or `tcp/HOST:PORT` accepts), for
    /// images without a shell.
    Probe(probe::Args),
}

fn main() -> ExitCode {
    diffusion_cli::install_crypto_provider();
    let cli = Cli::parse();
    diffusion_cli::exit(match cli.command {
        Command::Node(args) => node::run(args),
        Command::Control(args) => control::run(args),
        Command::Router(args) => router::run(args),
        Command::Probe(args) => probe::run(args),
        Command::Certs(args) => certs::run(args),
    })
}
