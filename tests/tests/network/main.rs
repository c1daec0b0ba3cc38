//! The harness's end-to-end tests in one test binary: one link of zenoh and rerun instead of
//! fifteen (most of what `cargo test` builds after `cargo build` is linking test binaries).
//! Each module is one concern of the fault matrix; each network runs alone
//! ([`diffusion_harness::one_at_a_time`]), as it did when every module was its own binary.
//! `flood` (it installs the global tracing subscriber) and `scale` (it measures the process's
//! memory) stay binaries of their own.

mod attack;
mod control;
mod crash;
mod dashboard;
mod errors;
mod failover;
mod frontier_schemes;
mod hostile;
mod listener_flood;
mod lockstep;
mod lockstep_rejoin;
mod loss;
mod malformed;
mod partition;
mod revocation;
mod secured;
mod sensor;
mod steady_state;
mod warm_start;
mod wire_budget;
