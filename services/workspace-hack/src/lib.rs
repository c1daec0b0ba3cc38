//! No code: a dependency that unifies the features of the third-party crates across the
//! workspace (see this crate's Cargo.toml), so that `cargo run --bin diffusion` and
//! `cargo test --workspace` compile them once.
