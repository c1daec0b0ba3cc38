//! # diffusion-estimator
//!
//! The pure estimation core of diffusion-net: distributed LMS with adapt-then-combine (ATC)
//! diffusion, where nodes exchange compressed updates (Sayin & Kozat, *Single Bit and Reduced
//! Dimension Diffusion Strategies Over Distributed Networks*).
//!
//! Everything here is synchronous and deterministic: no async runtime, no network, no clock.
//! Randomness enters only through seeds, by random access, so the simulator, every networked
//! node and the tests compute the same numbers.
//!
//! | module | holds |
//! |---|---|
//! | [`rng`] | ChaCha8 streams by `(seed, domain, stream)`, uniforms and inverse-CDF normals (the exact derivation) |
//! | [`projection`] | the synchronized projections `C(t)`, `c(t)` |
//! | [`data`] | the data model `d_i(t) = w_o^T u_i(t) + v_i(t)` and each node's observation stream |
//! | [`topology`] | connected graphs: edge lists, ring, grid, random geometric |
//! | [`weights`] | combination rules and the checked combination matrix |
//! | [`lanes`] | the kernels' number type: one trial (`f64`) or several in lockstep |
//! | [`limits`] | bounds on what a node accepts from the network (values, seqs, versions) |
//! | [`frontier`] | the kernels of the schemes beyond the paper: adaptive single bit, quantized differential, partial diffusion, batching |
//! | [`scheme`] | the exchange schemes as encoder/decoder pairs, LMS adaptation and ATC combination |
//! | [`network`] | one network under one scheme, stepped an iteration at a time |
//! | [`node`] | one node of a deployed network as a sans-IO state machine (ordering, resync, liveness) |
//! | [`scenario`] | scenario files (TOML) and built-ins, checked into a [`Scenario`] |
//! | [`sim`] | Monte-Carlo trials in parallel, deterministic whatever the thread count |
//! | [`analysis`] | mean stability (paper §IV) and theoretical steady-state MSD |
//! | [`stability`] | the one stability check (mean and mean square) every configuration path runs |
//! | [`attack`] | the attack models of red-team runs (falsify, offset, noise, stuck, sensor) |
//! | [`resilience`] | R-DLMS: each node's sliding cost of its neighbours' reconstructions, the worst left out |
//!
//! ## Reproducing the random numbers elsewhere
//!
//! For a trial seed `S` (trial `r` of a scenario with seed `S0` has `S = S0 + r`):
//! * ChaCha8 key = `S` (8 bytes LE) ‖ domain tag (8 bytes LE) ‖ 16 zero bytes; the stream
//!   number is the 64-bit nonce; `u64`s are pairs of 32-bit keystream words, low word first
//!   ([`rng`]).
//! * `w_o` then `beta_i`: domain 1, stream 0 ([`data`]).
//! * `u_k(t)`, `v_k(t)`: domain 2, stream `k` (1-based), `m + 1` normals per iteration at a fixed
//!   offset ([`data`]).
//! * `C(t)`: domain 3, stream `t`, `std` times the first `r` rows of a row-major matrix of
//!   normals; `c(t)` is its first row ([`projection`]).
//! * A `noise` attacker's draws: domain 6, stream `k` (1-based), `m` normals per iteration
//!   at a fixed offset ([`attack`]).

pub mod analysis;
pub mod attack;
pub mod data;
pub mod error;
pub mod frontier;
pub mod lanes;
pub mod limits;
pub mod mean_square;
pub mod network;
pub mod node;
pub mod per_node;
pub mod projection;
pub mod resilience;
pub mod revocation;
pub mod rng;
pub mod scenario;
pub mod scheme;
pub mod sim;
pub mod stability;
pub mod topology;
pub mod weights;

pub use error::{ConfigError, DecodeError};
pub use scenario::Scenario;
