//! The command line of `netbench` (clap): how many rounds, repeats and pings, which schemes,
//! and how the nodes reach zenoh.

use std::path::PathBuf;

use clap::Parser;

#[derive(Debug, Parser)]
#[command(
    name = "netbench",
    about = "Lockstep rounds/s of the paper network over zenoh against zenoh's ping-pong, and encoded bytes per update"
)]
pub(crate) struct Args {
    /// Lockstep rounds N: every scheme runs N and 2N rounds, rate = N / (wall(2N) - wall(N)).
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) rounds: u64,
    /// Repeats of the whole measurement (ping-pong, then every scheme); best and median reported.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) repeat: u64,
    /// Schemes of paper-fig3 to run in lockstep (labels, comma-separated).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "full,reduced-dim-r1,single-bit-sign,single-bit-projection"
    )]
    pub(crate) schemes: Vec<String>,
    /// Sequential ping-pong round trips per repeat.
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) pings: u64,
    /// Ping payload in bytes (12: a single-bit update).
    #[arg(long, default_value_t = 12, value_parser = clap::value_parser!(u64).range(8..=65536))]
    pub(crate) ping_bytes: u64,
    /// Iterations (seq 1..=T) over which the encoded bytes are averaged.
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) bytes_iterations: u64,
    /// Keyframe period of the stateful schemes for the amortised bytes (the node's default).
    #[arg(long, default_value_t = 100)]
    pub(crate) keyframe_every: u64,
    /// Trial seed of the scenarios.
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Also run every scheme over a router, plaintext and mutual TLS + ACL, and report the
    /// ratio of their rounds/s (each repeat pairs the two).
    #[arg(long)]
    pub(crate) tls: bool,
    /// Also write every figure as JSON to this file.
    #[arg(long)]
    pub(crate) json: Option<PathBuf>,
    /// How the nodes reach zenoh: `per-node`, one peer session per node in a TCP clique (one
    /// process per node, as deployed), or `shared`, every node on one session (what `diffusion
    /// run` does in-process: zenoh delivers between them without TCP, and routes everything
    /// to outside clients).
    #[arg(long, value_enum, default_value_t = Sessions::PerNode)]
    pub(crate) sessions: Sessions,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum Sessions {
    PerNode,
    Shared,
}
