//! # diffusion-control
//!
//! (skeleton, being written)
