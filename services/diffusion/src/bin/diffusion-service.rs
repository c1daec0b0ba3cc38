//! `diffusion-service`: the slim binary of a deployment's containers: a node, the control
//! service, the zenoh router, the certificates and the health probe, the same subcommands and
//! flags as `diffusion`'s ([`ServiceCommand`]), without the dashboard (no rerun linked in).
//! The slim image installs it as `/usr/local/bin/diffusion`, so a compose file names the same
//! commands for both images.

use std::process::ExitCode;

use clap::Parser;
use diffusion_cli::ServiceCommand;

/// diffusion-net's services for a deployment (the dashboard is in the full `diffusion` binary).
#[derive(Debug, Parser)]
#[command(name = "diffusion", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: ServiceCommand,
}

fn main() -> ExitCode {
    diffusion_cli::install_crypto_provider();
    diffusion_cli::exit(Cli::parse().command.run())
}
