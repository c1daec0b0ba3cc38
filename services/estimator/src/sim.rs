//! Monte-Carlo simulation of a scenario: many independent trials, averaged.
//!
//! A [`Trial`] runs every scheme of the scenario on the *same* data (common random numbers:
//! one draw of `w_o`, `beta`, `u_i(t)`, `v_i(t)` and `G(t)` per trial, fed to all schemes), so
//! curves differ only by the scheme. [`simulate`] runs the trials in parallel with rayon; trial
//! `r` uses seed `seed + r`, and partial sums are combined in a fixed order, so the result is
//! bit-for-bit identical whatever the number of threads.

use rayon::prelude::*;

use crate::data::{NodeSource, TrialDraw};
use crate::network::SchemeNetwork;
use crate::projection::{Projection, ProjectionSource};
use crate::scenario::Scenario;

/// One trial of a scenario, stepped one iteration at a time.
pub struct Trial<'a> {
    scenario: &'a Scenario,
    draw: TrialDraw,
    sources: Vec<NodeSource>,
    projections: ProjectionSource,
    networks: Vec<SchemeNetwork>,
    /// One projection buffer per scheme, refilled every iteration.
    scheme_projections: Vec<Projection>,
    u: Vec<f64>,
    d: Vec<f64>,
    g: Vec<f64>,
    /// Rows of `G(t)` the schemes need (0: no projection at all).
    g_rows: usize,
    t: u64,
}

impl<'a> Trial<'a> {
    /// Trial with seed `seed` (the scenario's trial `r` has seed `scenario.seed + r`).
    pub fn new(scenario: &'a Scenario, seed: u64) -> Self {
        let n = scenario.nodes();
        let m = scenario.dimension();
        let draw = scenario.data.draw_trial(n, seed);
        let sources = (0..n)
            .map(|k| NodeSource::new(seed, k, &scenario.data, draw.noise_variance[k]))
            .collect();
        let networks = scenario
            .schemes
            .iter()
            .map(|s| SchemeNetwork::new(s, n, m))
            .collect();
        let g_rows = scenario
            .schemes
            .iter()
            .map(|s| s.kind.projection_rows())
            .max()
            .unwrap_or(0);
        Self {
            scenario,
            draw,
            sources,
            projections: ProjectionSource::new(seed),
            networks,
            scheme_projections: vec![Projection::none(); scenario.schemes.len()],
            u: vec![0.0; n * m],
            d: vec![0.0; n],
            g: Vec::new(),
            g_rows,
            t: 0,
        }
    }

    /// The unknown `w_o` of this trial.
    pub fn target(&self) -> &[f64] {
        &self.draw.target
    }

    /// The network state of scheme `s` (scenario order).
    pub fn network(&self, s: usize) -> &SchemeNetwork {
        &self.networks[s]
    }

    /// Iterations done so far.
    pub fn iteration(&self) -> u64 {
        self.t
    }

    /// Runs the next iteration; writes each scheme's network MSD into `msd`.
    pub fn step(&mut self, msd: &mut [f64]) {
        self.t += 1;
        let t = self.t;
        let m = self.scenario.dimension();
        let target = &self.draw.target;
        for (k, src) in self.sources.iter_mut().enumerate() {
            self.d[k] = src.sample(t, target, &mut self.u[k * m..(k + 1) * m]);
        }
        if self.g_rows > 0 {
            self.projections
                .fill_standard(t, self.g_rows, m, &mut self.g);
        }
        for (s, spec) in self.scenario.schemes.iter().enumerate() {
            let rows = spec.kind.projection_rows();
            if rows > 0 {
                let with_gain = matches!(spec.kind, crate::scheme::SchemeKind::ReducedDim { .. });
                self.scheme_projections[s].refill(&self.g, rows, m, spec.projection_std, with_gain);
            }
            msd[s] = self.networks[s].step(
                &self.scenario.weights,
                &self.u,
                &self.d,
                &self.scheme_projections[s],
                target,
            );
        }
    }
}

/// Trial-averaged network MSD (linear) per scheme and iteration.
#[derive(Debug, Clone, PartialEq)]
pub struct SimOutput {
    pub labels: Vec<String>,
    /// `msd[s][t - 1]`: mean over trials of the network MSD of scheme `s` after iteration `t`.
    pub msd: Vec<Vec<f64>>,
    pub iterations: u64,
    pub trials: u64,
}

/// How often (in iterations) a trial reports progress.
const PROGRESS_EVERY: u64 = 256;

/// Runs all trials of `scenario`, in parallel. `progress` is called with the number of
/// trial-iterations just completed (the total is `trials * iterations`).
pub fn simulate(scenario: &Scenario, progress: &(dyn Fn(u64) + Sync)) -> SimOutput {
    let schemes = scenario.schemes.len();
    let iterations = scenario.iterations as usize;
    // Fixed chunking of the trials (depends only on the trial count, not on the threads):
    // at most 64 chunks, each summed in trial order, then the chunks in chunk order.
    let chunk = scenario.trials.div_ceil(64).max(1);
    let chunks = scenario.trials.div_ceil(chunk);
    let partial: Vec<Vec<Vec<f64>>> = (0..chunks)
        .into_par_iter()
        .map(|c| {
            let mut acc = vec![vec![0.0; iterations]; schemes];
            let mut msd = vec![0.0; schemes];
            let first = c * chunk;
            let last = ((c + 1) * chunk).min(scenario.trials);
            for r in first..last {
                let mut trial = Trial::new(scenario, scenario.seed.wrapping_add(r));
                for t in 0..iterations {
                    trial.step(&mut msd);
                    for (a, x) in acc.iter_mut().zip(&msd) {
                        a[t] += x;
                    }
                    if (t as u64 + 1).is_multiple_of(PROGRESS_EVERY) {
                        progress(PROGRESS_EVERY);
                    }
                }
                progress(scenario.iterations % PROGRESS_EVERY);
            }
            acc
        })
        .collect();
    let mut msd = vec![vec![0.0; iterations]; schemes];
    for part in &partial {
        for (total, p) in msd.iter_mut().zip(part) {
            total.iter_mut().zip(p).for_each(|(a, b)| *a += b);
        }
    }
    let trials = scenario.trials as f64;
    msd.iter_mut()
        .for_each(|curve| curve.iter_mut().for_each(|x| *x /= trials));
    SimOutput {
        labels: scenario.labels(),
        msd,
        iterations: scenario.iterations,
        trials: scenario.trials,
    }
}

/// `10 log10(x)`.
pub fn db(x: f64) -> f64 {
    10.0 * x.log10()
}

/// Steady state and convergence of one curve.
#[derive(Debug, Clone, PartialEq)]
pub struct CurveSummary {
    /// Mean of the linear MSD over the last 10% of iterations, in dB.
    pub steady_state_msd_db: f64,
    /// MSD after the last iteration, in dB.
    pub final_msd_db: f64,
    /// First iteration (1-based) whose MSD is within 1 dB of the steady state.
    pub iterations_to_within_1db: Option<u64>,
}

/// Summarizes a linear MSD curve (`curve[t - 1]` after iteration `t`).
pub fn summarize(curve: &[f64]) -> CurveSummary {
    let tail = (curve.len() / 10).max(1);
    let tail_mean = curve[curve.len() - tail..].iter().sum::<f64>() / tail as f64;
    let steady = db(tail_mean);
    let within = curve
        .iter()
        .position(|&x| db(x) <= steady + 1.0)
        .map(|i| i as u64 + 1);
    CurveSummary {
        steady_state_msd_db: steady,
        final_msd_db: curve.last().map_or(f64::NAN, |&x| db(x)),
        iterations_to_within_1db: within,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> Scenario {
        let mut s = Scenario::paper_fig3();
        s.iterations = 300;
        s.trials = 6;
        s
    }

    #[test]
    fn result_does_not_depend_on_threads() {
        let s = small();
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let three = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .unwrap();
        let a = one.install(|| simulate(&s, &|_| {}));
        let b = three.install(|| simulate(&s, &|_| {}));
        assert_eq!(a, b);
    }

    #[test]
    fn progress_adds_up() {
        let s = small();
        let done = std::sync::atomic::AtomicU64::new(0);
        simulate(&s, &|k| {
            done.fetch_add(k, std::sync::atomic::Ordering::Relaxed);
        });
        assert_eq!(done.into_inner(), s.trials * s.iterations);
    }

    #[test]
    fn trial_zero_is_seed() {
        let mut s = small();
        s.trials = 1;
        let out = simulate(&s, &|_| {});
        let mut trial = Trial::new(&s, s.seed);
        let mut msd = vec![0.0; s.schemes.len()];
        for t in 0..s.iterations as usize {
            trial.step(&mut msd);
            for (curve, x) in out.msd.iter().zip(&msd) {
                assert_eq!(curve[t], *x);
            }
        }
    }

    #[test]
    fn every_scheme_learns() {
        let out = simulate(&small(), &|_| {});
        for (label, curve) in out.labels.iter().zip(&out.msd) {
            assert!(
                curve.iter().all(|x| x.is_finite()),
                "{label} has non-finite MSD"
            );
            assert!(
                curve[299] < curve[0],
                "{label} did not improve: {} -> {}",
                curve[0],
                curve[299]
            );
        }
    }

    #[test]
    fn summary_of_a_known_curve() {
        let curve: Vec<f64> = (0..100).map(|t| if t < 50 { 1.0 } else { 0.01 }).collect();
        let s = summarize(&curve);
        assert!((s.steady_state_msd_db + 20.0).abs() < 1e-12);
        assert_eq!(s.iterations_to_within_1db, Some(51));
    }
}
