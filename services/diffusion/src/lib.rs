//! The subcommands of diffusion-net's binaries, as a library that the two binaries share
//! (one build, two link steps):
//!
//! - `diffusion` (src/main.rs): every subcommand, the dashboard and `run` included, so it links
//!   rerun and its web viewer;
//! - `diffusion-service` (src/bin/diffusion-service.rs): what a deployment's node, control and
//!   router containers run (`node`, `control`, `router`, `certs`, `probe`), without the
//!   dashboard: the linker leaves rerun out, and the slim image carries only this binary.
//!
//! Thin: every subcommand parses its flags, calls into the libraries and reports. Errors print
//! as one line on stderr; a configuration error (bad scenario, bad flag value) exits with 2, any
//! other failure with 1 ([`exit`]). It uses `anyhow` as a binary does: nothing outside this
//! package depends on it.

pub mod analyze;
pub mod certs;
pub mod control;
pub mod dashboard;
pub mod deploy;
pub mod feed;
pub mod health;
pub mod node;
pub mod plot;
pub mod probe;
pub mod router;
pub mod run;
mod service;
pub mod session;
pub mod shutdown;
pub mod simulate;
pub mod summary;

use std::process::ExitCode;

use diffusion_estimator::ConfigError;
use diffusion_node::ConfigFileError;
pub use service::ServiceCommand;

/// A bad flag value or combination: reported like a configuration error (exit 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

/// One process-wide rustls provider, ring (what zenoh's TLS links use): with both ring and
/// aws-lc-rs compiled in (the dashboard's dependencies bring the latter), rustls cannot pick
/// one by itself. Installing fails only if one is already installed, which is fine.
pub fn install_crypto_provider() {
    #[allow(deprecated)] // ring has no post-quantum key exchange; zenoh's links use it anyway
    let _ = rustls::crypto::ring::default_provider().install_default();
}

/// The exit status of a subcommand's result, its error printed as one line on stderr.
pub fn exit(result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            let line = format!("{err:#}").replace('\n', " ");
            eprintln!("error: {line}");
            if err.downcast_ref::<ConfigError>().is_some()
                || err.downcast_ref::<ConfigFileError>().is_some()
                || err.downcast_ref::<UsageError>().is_some()
            {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
