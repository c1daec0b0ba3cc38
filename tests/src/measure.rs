//! What tests measure against: the simulator's reference MSD for a networked run, dB, a
//! scheme's index by label, the process's resident memory, and the lock that keeps paced
//! networks of one test binary from running at once.

use std::ops::RangeInclusive;

use diffusion_estimator::Scenario;

use crate::HarnessError;

/// The index of the scheme labelled `label` (e.g. `full`, `reduced-dim-r1`).
pub fn scheme_index(scenario: &Scenario, label: &str) -> Option<usize> {
    scenario.schemes.iter().position(|s| s.label == label)
}

/// `10 log10(x)` (the simulator's, so that a test and the figures it checks convert alike).
pub use diffusion_estimator::sim::db;

/// The simulator's reference for a networked run: the network MSD (linear) of scheme
/// `scheme` averaged over `trials` Monte-Carlo trials with seeds `first_seed..` and over the
/// iterations in `window`. A networked node with seed `S` draws the same observations and
/// projections as the simulator's trial with seed `S` (common random numbers), so with the
/// same seeds only the networking differs.
pub fn simulated_mean_msd(
    scenario: &Scenario,
    scheme: usize,
    first_seed: u64,
    trials: u64,
    window: RangeInclusive<u64>,
) -> Result<f64, HarnessError> {
    let spec = scenario
        .schemes
        .get(scheme)
        .ok_or(HarnessError::NoSuchScheme {
            index: scheme,
            schemes: scenario.schemes.len(),
        })?;
    let mut s = scenario.clone();
    s.schemes = vec![spec.clone()];
    s.iterations = *window.end();
    s.trials = trials.max(1);
    s.seed = first_seed;
    let out = diffusion_estimator::sim::simulate(&s, &|_| {});
    let from = window.start().saturating_sub(1) as usize;
    let curve = out.msd.first().map_or(&[][..], |c| &c[from.min(c.len())..]);
    Ok(curve.iter().sum::<f64>() / curve.len().max(1) as f64)
}

/// Serializes the paced networks of one test binary (the tests of a binary run in parallel
/// threads, and two 7-node networks at 2000 Hz on a small machine would slow each other):
/// hold the guard for the duration of a run.
pub async fn one_at_a_time() -> tokio::sync::MutexGuard<'static, ()> {
    static LOCK: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());
    LOCK.lock().await
}

/// Resident memory of this process in bytes (`VmRSS` of `/proc/self/status`; `None` where
/// there is no procfs).
pub fn rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rss_is_read_where_there_is_procfs() {
        if std::path::Path::new("/proc/self/status").exists() {
            assert!(rss_bytes().is_some_and(|b| b > 0));
        }
    }
}
