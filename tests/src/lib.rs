//! # diffusion-harness
//!
//! (skeleton, being written)
