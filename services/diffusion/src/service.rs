//! The subcommands a deployment's containers run, shared by both binaries: `diffusion` has them
//! beside its own (flattened into its command list), `diffusion-service` has only these.

use crate::{certs, control, feed, node, probe, router};

#[derive(Debug, clap::Subcommand)]
pub enum ServiceCommand {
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
    /// A sensor: replays CSV observations into node K's samples key as sensor-K.
    Feed(feed::Args),
}

impl ServiceCommand {
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            Self::Node(args) => node::run(args),
            Self::Control(args) => control::run(args),
            Self::Router(args) => router::run(args),
            Self::Certs(args) => certs::run(args),
            Self::Probe(args) => probe::run(args),
            Self::Feed(args) => feed::run(args),
        }
    }
}
