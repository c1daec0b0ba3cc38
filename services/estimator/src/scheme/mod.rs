//! The exchange schemes of docs/algorithms.md ("The schemes") as encoder/decoder pairs.
//!
//! An [`Encoder`] turns a node's intermediate estimate `phi_k` into a [`Payload`] (what goes on
//! the wire); a [`Decoder`] at a neighbour updates its replica `a_k` of `phi_k` from that payload.
//! The combination step ([`combine`]) then mixes `phi_i` with the replicas. All of it is pure
//! and deterministic: the only randomness is the shared
//! [`Projection`](crate::projection::Projection) of the iteration.
//!
//! | scheme | payload | decoder |
//! |---|---|---|
//! | `no-cooperation` | nothing | none (`w_i = phi_i`) |
//! | `full` | `phi_k` | `a_k = phi_k` |
//! | `reduced-dim` (r) | `z = C phi_k` | NLMS `a += sigma C^T (C C^T)^-1 (z - C a)` |
//! | `single-bit-sign` | `sign(c^T (phi_k - a_k))` | sign-LMS `a += sigma sign c` (sender keeps the same replica) |
//! | `single-bit-projection` | `sign(c^T phi_k)` | project unit `a` onto the half-sphere, renormalize |
//!
//! `sign(0)` is `+1`, as in the paper. `sigma` is always the *sender's* reconstruction step
//! size `sigma_k`, so all neighbours of `k` keep identical replicas.

// One idea per file:
// * `kind`: which scheme (SchemeKind, SchemeLevel): names, parsing, levels, bits, schedule;
// * `name`: the scheme as configuration writes it (SchemeName, SchemeBody);
// * `payload`: what goes on the wire (Payload);
// * `kernel`: the per-scheme arithmetic every path shares, generic over the number type;
// * `atc`: LMS adaptation and ATC combination for one trial (the f64 entry points);
// * `encoder`: the sending side (Encoder);
// * `decoder`: the receiving side (Decoder) and the checks of what it accepts;
// * `tests`: shared test fixtures and the tests of several of these together.

mod atc;
mod decoder;
mod encoder;
pub mod kernel;
mod kind;
mod name;
mod payload;
#[cfg(test)]
mod tests;

pub use atc::{adapt, combine, dot, squared_distance};
pub use decoder::Decoder;
pub use encoder::Encoder;
pub use kind::{BITS_PER_REAL, SchemeKind, SchemeLevel};
pub use name::{SchemeBody, SchemeName};
pub use payload::Payload;
