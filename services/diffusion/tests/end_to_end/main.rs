//! The `diffusion` binary as a user meets it, one test binary with a module per concern (one
//! link of zenoh, rustls and the HTTP client instead of five):
//!
//! - [`cli`]: the command line against its contract (docs/contract.md): output files, flags,
//!   one-line errors with exit 2;
//! - [`processes`]: three `diffusion node` processes, lockstep equal to the simulator;
//! - [`outside_client`]: an outside zenoh peer decodes `diffusion run`'s traffic;
//! - [`control_api`]: the API over real HTTP, `diffusion run --api` and `diffusion control`
//!   reconfiguring node processes;
//! - [`secured_processes`]: a secured deployment as separate processes;
//! - [`deploy_hosts`]: a deployment over several hosts, each holding its own identities only.
//!
//! Every test that starts a network of processes holds [`common::one_network_at_a_time`].

mod common;

mod certs_rotation;
mod cli;
mod control_api;
mod deploy_hosts;
mod feed;
mod outside_client;
mod processes;
mod secured_processes;
