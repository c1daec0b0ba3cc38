//! The control service's integration tests, one test binary with a module per concern (one
//! link of zenoh and the API stack instead of five):
//!
//! - [`api`]: handlers with `oneshot` on the paper network (versions, ETags, laggards,
//!   analysis, metrics, the OpenAPI document, `serve`);
//! - [`bad_requests`]: every bad request is a 4xx that changes nothing;
//! - [`durable`]: the state file across restarts, unwritable and corrupt;
//! - [`fuzz`]: random bodies never get a 5xx, and what is accepted is stable;
//! - [`zenoh_nodes`]: the acknowledgement protocol against simulated zenoh nodes.
//!
//! `connections.rs` stays a binary of its own: it opens thousands of descriptors and measures
//! the process's memory, which other tests running beside it would disturb.

#[path = "../common/mod.rs"]
mod common;

mod api;
mod bad_requests;
mod durable;
mod fuzz;
mod zenoh_nodes;
