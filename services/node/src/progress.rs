//! What a running node tells its own process about itself: its iteration, configuration
//! version and MSD, and when it last iterated. The health endpoint of `diffusion node --health`
//! reads it, instead of reading the node's telemetry back over zenoh (which a router's ACL,
//! a lost link or a forger on the telemetry key could make say anything).

use std::sync::Mutex;
use std::time::Instant;

/// The latest state of a node ([`Progress::get`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ProgressSnapshot {
    pub iteration: u64,
    pub config_version: u64,
    pub msd: Option<f64>,
    /// When the node last finished an iteration (`None`: not yet).
    pub at: Option<Instant>,
}

/// Shared between a node's loop (which updates it every iteration) and whoever watches it.
#[derive(Debug, Default)]
pub struct Progress(Mutex<ProgressSnapshot>);

impl Progress {
    pub fn get(&self) -> ProgressSnapshot {
        *self.0.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub(crate) fn set(&self, iteration: u64, config_version: u64, msd: Option<f64>) {
        *self.0.lock().unwrap_or_else(|e| e.into_inner()) = ProgressSnapshot {
            iteration,
            config_version,
            msd,
            at: Some(Instant::now()),
        };
    }
}
