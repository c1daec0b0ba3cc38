//! Monte-Carlo simulation of a scenario: many independent trials, averaged.
//!
//! A [`Trial`] runs every scheme of the scenario on the *same* data (common random numbers:
//! one draw of `w_o`, `beta`, `u_i(t)`, `v_i(t)` and `G(t)` per trial, fed to all schemes), so
//! curves differ only by the scheme. [`simulate`] runs the trials in parallel with rayon; trial
//! `r` uses seed `seed + r`, and partial sums are combined in a fixed order, so the result is
//! bit-for-bit identical whatever the number of threads.

use rayon::prelude::*;

use crate::data::{NodeSource, TargetWalk, TrialDraw};
use crate::lanes::{Lanes4, Real};
use crate::network::{Exclusions, SchemeNetwork};
use crate::projection::{Projection, ProjectionSource};
use crate::scenario::Scenario;

/// Where each scheme's projection of an iteration comes from. Reduced-dim schemes with the
/// same projection std share one factorization of the largest `C(t)` among them (the
/// projections of smaller ranks are its leading rows, see [`Projection::derive`]); the
/// results are the same numbers as refilling each one on its own.
#[derive(Debug, Clone)]
struct ProjectionPlan {
    /// `(rows, std)` of each shared factorization.
    masters: Vec<(usize, f64)>,
    /// Per scheme: `None` (no projection), `Some(None)` (its own, no gain), `Some(Some(i))`
    /// (derived from master `i`).
    schemes: Vec<Option<Option<usize>>>,
    /// Rows of `G(t)` needed each iteration (0: no projection at all).
    g_rows: usize,
}

/// Every scheme's network in its initial state, under the scenario's attack if it has one
/// (lane `b` under the trial seed `seeds[b]`).
fn networks<R: Real>(scenario: &Scenario, seeds: &[u64]) -> Vec<SchemeNetwork<R>> {
    let (n, m) = (scenario.nodes(), scenario.dimension());
    scenario
        .schemes
        .iter()
        .map(|s| {
            let network = SchemeNetwork::new(s, n, m);
            match &scenario.attack {
                Some(attack) => network.with_attack(attack, seeds),
                None => network,
            }
        })
        .collect()
}

/// The observation stream of node `k` under `seed`, with its sensor broken if the scenario's
/// attack says so.
fn node_source(scenario: &Scenario, seed: u64, k: usize, noise_variance: f64) -> NodeSource {
    let mut source = NodeSource::new(seed, k, &scenario.data, noise_variance);
    if let Some((start, factor)) = scenario.attack.as_ref().and_then(|a| a.sensor(k)) {
        source.corrupt(start, factor);
    }
    source
}

impl ProjectionPlan {
    fn new(scenario: &Scenario) -> Self {
        let mut masters: Vec<(usize, f64)> = Vec::new();
        let schemes = scenario
            .schemes
            .iter()
            .map(|spec| match spec.kind {
                crate::scheme::SchemeKind::ReducedDim { r } => {
                    let std = spec.projection_std;
                    let i = match masters
                        .iter()
                        .position(|&(_, s)| s.to_bits() == std.to_bits())
                    {
                        Some(i) => i,
                        None => {
                            masters.push((0, std));
                            masters.len() - 1
                        }
                    };
                    masters[i].0 = masters[i].0.max(r);
                    Some(Some(i))
                }
                kind if kind.projection_rows() > 0 => Some(None),
                _ => None,
            })
            .collect();
        let g_rows = scenario
            .schemes
            .iter()
            .map(|s| s.kind.projection_rows())
            .max()
            .unwrap_or(0);
        Self {
            masters,
            schemes,
            g_rows,
        }
    }

    /// Refills `masters` and each scheme's projection from `G(t)` (one trial's, or the lanes
    /// of several).
    fn refill<R: Real>(
        &self,
        scenario: &Scenario,
        g: &[R],
        masters: &mut [Projection<R>],
        out: &mut [Projection<R>],
    ) {
        let m = scenario.dimension();
        for (p, &(rows, std)) in masters.iter_mut().zip(&self.masters) {
            p.refill(g, rows, m, std, true);
        }
        for ((spec, plan), p) in scenario.schemes.iter().zip(&self.schemes).zip(out) {
            match plan {
                Some(Some(i)) => p.derive(&masters[*i], spec.kind.projection_rows()),
                Some(None) => p.refill(
                    g,
                    spec.kind.projection_rows(),
                    m,
                    spec.projection_std,
                    false,
                ),
                None => {}
            }
        }
    }
}

/// One trial of a scenario, stepped one iteration at a time.
pub struct Trial<'a> {
    scenario: &'a Scenario,
    draw: TrialDraw,
    sources: Vec<NodeSource>,
    projections: ProjectionSource,
    networks: Vec<SchemeNetwork>,
    /// One projection buffer per scheme and per shared factorization, refilled every iteration.
    scheme_projections: Vec<Projection>,
    master_projections: Vec<Projection>,
    plan: ProjectionPlan,
    u: Vec<f64>,
    d: Vec<f64>,
    g: Vec<f64>,
    /// Rows of `G(t)` the schemes need (0: no projection at all).
    g_rows: usize,
    /// `w_o(t)` (`draw.target` holds the current one).
    walk: TargetWalk,
    t: u64,
}

impl<'a> Trial<'a> {
    /// Trial with seed `seed` (the scenario's trial `r` has seed `scenario.seed + r`).
    pub fn new(scenario: &'a Scenario, seed: u64) -> Self {
        let n = scenario.nodes();
        let m = scenario.dimension();
        let draw = scenario.data.draw_trial(n, seed);
        let sources = (0..n)
            .map(|k| node_source(scenario, seed, k, draw.noise_variance[k]))
            .collect();
        let networks = networks(scenario, &[seed]);
        let plan = ProjectionPlan::new(scenario);
        let g_rows = plan.g_rows;
        let walk = scenario.data.walk(seed, &draw.target);
        Self {
            scenario,
            draw,
            walk,
            sources,
            projections: ProjectionSource::new(seed),
            networks,
            scheme_projections: vec![Projection::none(); scenario.schemes.len()],
            master_projections: vec![Projection::none(); plan.masters.len()],
            plan,
            u: vec![0.0; n * m],
            d: vec![0.0; n],
            g: Vec::new(),
            g_rows,
            t: 0,
        }
    }

    /// The unknown `w_o` of this trial (at the last iteration run, when it drifts).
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

    /// The honest nodes' MSD of scheme `s` after the last iteration (the network's without
    /// an attack).
    pub fn honest_msd(&self, s: usize) -> f64 {
        self.networks[s].honest_msd()
    }

    /// Runs the next `iterations` iterations, keeping none of their MSDs (a reference
    /// state to compare a networked run with).
    pub fn run(&mut self, iterations: u64) {
        let mut msd = vec![0.0; self.networks.len()];
        for _ in 0..iterations {
            self.step(&mut msd);
        }
    }

    /// Runs the next iteration; writes each scheme's network MSD into `msd`.
    pub fn step(&mut self, msd: &mut [f64]) {
        self.t += 1;
        let t = self.t;
        let m = self.scenario.dimension();
        if self.walk.drifts() {
            let w = self.walk.at(t);
            self.draw.target.copy_from_slice(w);
        }
        let target = &self.draw.target;
        for (k, src) in self.sources.iter_mut().enumerate() {
            self.d[k] = src.sample(t, target, &mut self.u[k * m..(k + 1) * m]);
        }
        if self.g_rows > 0 {
            self.projections
                .fill_standard(t, self.g_rows, m, &mut self.g);
            self.plan.refill(
                self.scenario,
                &self.g,
                &mut self.master_projections,
                &mut self.scheme_projections,
            );
        }
        for p in &mut self.scheme_projections {
            p.set_iteration(t);
        }
        for ((network, projection), msd_s) in self
            .networks
            .iter_mut()
            .zip(&self.scheme_projections)
            .zip(msd)
        {
            *msd_s = network.step(
                &self.scenario.weights,
                &self.u,
                &self.d,
                &projection.view(),
                target,
            );
        }
    }
}

/// Trials run side by side by [`Batch`] (the lanes of [`Lanes4`]).
pub const LANES: usize = 4;
const B: usize = LANES;

/// [`LANES`] trials of a scenario stepped in lockstep: the same kernels as [`Trial`] on
/// [`Lanes4`], so each arithmetic instruction serves four trials. Lane `b` computes exactly
/// what `Trial::new(scenario, seeds[b])` computes (a test checks it bit for bit).
pub struct Batch<'a> {
    scenario: &'a Scenario,
    sources: Vec<[NodeSource; B]>,
    projections: [ProjectionSource; B],
    networks: Vec<SchemeNetwork<Lanes4>>,
    /// The projections of every scheme and shared factorization, all lanes at once.
    scheme_projections: Vec<Projection<Lanes4>>,
    master_projections: Vec<Projection<Lanes4>>,
    plan: ProjectionPlan,
    target: Vec<Lanes4>,
    lane_targets: [Vec<f64>; B],
    u: Vec<Lanes4>,
    d: Vec<Lanes4>,
    u_lane: Vec<f64>,
    /// `u` of one node, lane-major, while the lanes are drawn.
    u_lanes: Vec<[f64; B]>,
    /// `G(t)` of each lane, then all lanes packed.
    g: [Vec<f64>; B],
    g_lanes: Vec<Lanes4>,
    g_rows: usize,
    walks: [TargetWalk; B],
    t: u64,
}

impl<'a> Batch<'a> {
    /// The trials with seeds `seeds`.
    pub fn new(scenario: &'a Scenario, seeds: [u64; B]) -> Self {
        let n = scenario.nodes();
        let m = scenario.dimension();
        let draws = seeds.map(|seed| scenario.data.draw_trial(n, seed));
        let sources = (0..n)
            .map(|k| {
                std::array::from_fn(|b| {
                    node_source(scenario, seeds[b], k, draws[b].noise_variance[k])
                })
            })
            .collect();
        let target = (0..m)
            .map(|j| Lanes4::from_array(std::array::from_fn(|b| draws[b].target[j])))
            .collect();
        let networks = networks(scenario, &seeds);
        let plan = ProjectionPlan::new(scenario);
        let g_rows = plan.g_rows;
        let walks = std::array::from_fn(|b| scenario.data.walk(seeds[b], &draws[b].target));
        Self {
            scenario,
            sources,
            walks,
            projections: seeds.map(ProjectionSource::new),
            networks,
            scheme_projections: vec![Projection::none(); scenario.schemes.len()],
            master_projections: vec![Projection::none(); plan.masters.len()],
            plan,
            target,
            lane_targets: draws.map(|d| d.target),
            u: vec![Lanes4::splat(0.0); n * m],
            d: vec![Lanes4::splat(0.0); n],
            u_lane: vec![0.0; m],
            u_lanes: vec![[0.0; B]; m],
            g: std::array::from_fn(|_| Vec::new()),
            g_lanes: Vec::new(),
            g_rows,
            t: 0,
        }
    }

    /// The network state of scheme `s` (scenario order), all lanes.
    pub fn network(&self, s: usize) -> &SchemeNetwork<Lanes4> {
        &self.networks[s]
    }

    /// Runs the next iteration; writes each scheme's network MSD (one per lane) into `msd`.
    pub fn step(&mut self, msd: &mut [Lanes4]) {
        self.t += 1;
        let t = self.t;
        let m = self.scenario.dimension();
        if self.walks[0].drifts() {
            for (b, walk) in self.walks.iter_mut().enumerate() {
                self.lane_targets[b].copy_from_slice(walk.at(t));
            }
            for (j, w) in self.target.iter_mut().enumerate() {
                *w = Lanes4::from_array(std::array::from_fn(|b| self.lane_targets[b][j]));
            }
        }
        let u_lanes = &mut self.u_lanes;
        for (k, lanes) in self.sources.iter_mut().enumerate() {
            let mut d = [0.0; B];
            for (b, src) in lanes.iter_mut().enumerate() {
                d[b] = src.sample(t, &self.lane_targets[b], &mut self.u_lane);
                for (j, uj) in self.u_lane.iter().enumerate() {
                    u_lanes[j][b] = *uj;
                }
            }
            self.d[k] = Lanes4::from_array(d);
            for (j, uj) in u_lanes.iter().enumerate() {
                self.u[k * m + j] = Lanes4::from_array(*uj);
            }
        }
        if self.g_rows > 0 {
            for (source, g) in self.projections.iter().zip(&mut self.g) {
                source.fill_standard(t, self.g_rows, m, g);
            }
            let g = &self.g;
            self.g_lanes.clear();
            self.g_lanes.extend(
                (0..g[0].len()).map(|i| Lanes4::from_array(std::array::from_fn(|b| g[b][i]))),
            );
            self.plan.refill(
                self.scenario,
                &self.g_lanes,
                &mut self.master_projections,
                &mut self.scheme_projections,
            );
        }
        for p in &mut self.scheme_projections {
            p.set_iteration(t);
        }
        for (s, projection) in self.scheme_projections.iter().enumerate() {
            let view = projection.view();
            msd[s] = self.networks[s].step(
                &self.scenario.weights,
                &self.u,
                &self.d,
                &view,
                &self.target,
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
    /// The same over the honest nodes only: equal to `msd` without an attack.
    pub honest_msd: Vec<Vec<f64>>,
    /// Per scheme, the exclusions its honest nodes made, summed over the trials.
    pub exclusions: Vec<Exclusions>,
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
    // at most 64 chunks, each summed in trial order, then the chunks in chunk order. With
    // enough trials the chunks are whole multiples of LANES so they run as batches; with few,
    // one trial per chunk keeps every core busy.
    let lanes = LANES as u64;
    let chunk = if scenario.trials >= 2 * lanes {
        scenario.trials.div_ceil(64).div_ceil(lanes) * lanes
    } else {
        1
    };
    let chunks = scenario.trials.div_ceil(chunk);
    let attacked = scenario.attack.is_some();
    // per chunk: the network MSD sums, the honest MSD sums (only with an attack), exclusions
    type Part = (Vec<Vec<f64>>, Vec<Vec<f64>>, Vec<Exclusions>);
    let partial: Vec<Part> = (0..chunks)
        .into_par_iter()
        .map(|c| {
            let mut acc = vec![vec![0.0; iterations]; schemes];
            let mut honest = vec![vec![0.0; if attacked { iterations } else { 0 }]; schemes];
            let mut exclusions = vec![Exclusions::default(); schemes];
            let mut msd = vec![0.0; schemes];
            let first = c * chunk;
            let last = ((c + 1) * chunk).min(scenario.trials);
            // Groups of LANES trials in lockstep, the rest one by one; either way each trial's
            // curve is added in trial order, so the sums do not depend on the grouping.
            let mut r = first;
            let mut lanes = vec![Lanes4::splat(0.0); schemes];
            while r + LANES as u64 <= last {
                let seeds: [u64; LANES] =
                    std::array::from_fn(|b| scenario.seed.wrapping_add(r + b as u64));
                let mut batch = Batch::new(scenario, seeds);
                for t in 0..iterations {
                    batch.step(&mut lanes);
                    for (a, x) in acc.iter_mut().zip(&lanes) {
                        for lane in x.to_array() {
                            a[t] += lane;
                        }
                    }
                    if attacked {
                        for (s, h) in honest.iter_mut().enumerate() {
                            for lane in batch.network(s).honest_msd().to_array() {
                                h[t] += lane;
                            }
                        }
                    }
                    if (t as u64 + 1).is_multiple_of(PROGRESS_EVERY) {
                        progress(PROGRESS_EVERY * LANES as u64);
                    }
                }
                for (s, e) in exclusions.iter_mut().enumerate() {
                    e.add(&batch.network(s).exclusions());
                }
                progress((scenario.iterations % PROGRESS_EVERY) * LANES as u64);
                r += LANES as u64;
            }
            for r in r..last {
                let mut trial = Trial::new(scenario, scenario.seed.wrapping_add(r));
                for t in 0..iterations {
                    trial.step(&mut msd);
                    for (a, x) in acc.iter_mut().zip(&msd) {
                        a[t] += x;
                    }
                    if attacked {
                        for (s, h) in honest.iter_mut().enumerate() {
                            h[t] += trial.honest_msd(s);
                        }
                    }
                    if (t as u64 + 1).is_multiple_of(PROGRESS_EVERY) {
                        progress(PROGRESS_EVERY);
                    }
                }
                for (s, e) in exclusions.iter_mut().enumerate() {
                    e.add(&trial.network(s).exclusions());
                }
                progress(scenario.iterations % PROGRESS_EVERY);
            }
            (acc, honest, exclusions)
        })
        .collect();
    let mut msd = vec![vec![0.0; iterations]; schemes];
    let mut honest = vec![vec![0.0; if attacked { iterations } else { 0 }]; schemes];
    let mut exclusions = vec![Exclusions::default(); schemes];
    for (part, honest_part, excl) in &partial {
        for (total, p) in msd.iter_mut().zip(part) {
            total.iter_mut().zip(p).for_each(|(a, b)| *a += b);
        }
        for (total, p) in honest.iter_mut().zip(honest_part) {
            total.iter_mut().zip(p).for_each(|(a, b)| *a += b);
        }
        for (total, e) in exclusions.iter_mut().zip(excl) {
            total.add(e);
        }
    }
    let trials = scenario.trials as f64;
    for curve in msd.iter_mut().chain(honest.iter_mut()) {
        curve.iter_mut().for_each(|x| *x /= trials);
    }
    if !attacked {
        honest = msd.clone();
    }
    SimOutput {
        labels: scenario.labels(),
        msd,
        honest_msd: honest,
        exclusions,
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

/// The first iteration (1-based) whose MSD is within 1 dB above `level_db` (`curve` linear,
/// `curve[t - 1]` after iteration `t`): for the frontier, `level_db` is `full`'s steady state.
pub fn iterations_to_within_1db_of(curve: &[f64], level_db: f64) -> Option<u64> {
    curve
        .iter()
        .position(|&x| db(x) <= level_db + 1.0)
        .map(|i| i as u64 + 1)
}

/// Payload bits one node has sent after `t` iterations of `kind` (`batched-single-bit`: the
/// bits of the batches sent so far).
pub fn cumulative_payload_bits(kind: crate::scheme::SchemeKind, m: usize, t: u64) -> u64 {
    match kind {
        crate::scheme::SchemeKind::BatchedSingleBit { batch } => t / batch as u64 * batch as u64,
        other => t * other.payload_bits(m),
    }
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

    /// Every lane of a batch is bit-identical to the single trial with its seed, for all
    /// schemes, for a dimension with a compiled kernel (6) and one without (7, 17).
    #[test]
    fn batch_lanes_equal_single_trials() {
        for m in [6, 7, 17] {
            let mut s = Scenario::paper_fig4();
            s.schemes.extend(Scenario::paper_fig3().schemes);
            s.schemes
                .extend(Scenario::frontier().schemes.into_iter().skip(4));
            s.data.dimension = m;
            // and a drifting w_o
            s.data.drift = if m == 7 { 0.01 } else { 0.0 };
            for spec in &mut s.schemes {
                if let crate::scheme::SchemeKind::ReducedDim { r } = &mut spec.kind {
                    *r = (*r).min(m);
                }
            }
            let seeds = [11, 12, 13, 14];
            let mut batch = Batch::new(&s, seeds);
            let mut singles: Vec<Trial> = seeds.iter().map(|&seed| Trial::new(&s, seed)).collect();
            let mut lanes = vec![Lanes4::splat(0.0); s.schemes.len()];
            let mut msd = vec![0.0; s.schemes.len()];
            for _ in 0..120 {
                batch.step(&mut lanes);
                for (b, single) in singles.iter_mut().enumerate() {
                    single.step(&mut msd);
                    for (x, lane) in msd.iter().zip(&lanes) {
                        assert_eq!(*x, lane.to_array()[b], "m = {m}, lane {b}");
                    }
                }
            }
        }
    }

    /// The same with an attack (a noise attacker, whose draws are per lane, and a broken
    /// sensor) and the resilient combination, which chooses per lane.
    #[test]
    fn batch_lanes_equal_single_trials_under_attack() {
        use crate::attack::{Attack, AttackModel};
        for model in [
            AttackModel::Noise,
            AttackModel::Sensor,
            AttackModel::Falsify,
        ] {
            let mut s = Scenario::resilience();
            s.attack = Some(Attack::new(&[2], model, 40, 0.5, None, 7, 6).unwrap());
            let seeds = [21, 22, 23, 24];
            let mut batch = Batch::new(&s, seeds);
            let mut singles: Vec<Trial> = seeds.iter().map(|&seed| Trial::new(&s, seed)).collect();
            let mut lanes = vec![Lanes4::splat(0.0); s.schemes.len()];
            let mut msd = vec![0.0; s.schemes.len()];
            for _ in 0..300 {
                batch.step(&mut lanes);
                for (b, single) in singles.iter_mut().enumerate() {
                    single.step(&mut msd);
                    for (i, (x, lane)) in msd.iter().zip(&lanes).enumerate() {
                        assert_eq!(*x, lane.to_array()[b], "{model}, lane {b}");
                        assert_eq!(
                            single.honest_msd(i),
                            batch.network(i).honest_msd().to_array()[b]
                        );
                    }
                }
            }
            for (i, spec) in s.schemes.iter().enumerate() {
                let mut sum = crate::network::Exclusions::default();
                for single in &singles {
                    sum.add(&single.network(i).exclusions());
                }
                assert_eq!(sum, batch.network(i).exclusions(), "{}", spec.label);
                assert_eq!(spec.resilience.is_on(), sum.honest_links > 0);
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
    fn frontier_measures() {
        let curve: Vec<f64> = (0..100).map(|t| if t < 30 { 1.0 } else { 0.01 }).collect();
        assert_eq!(iterations_to_within_1db_of(&curve, -20.5), Some(31));
        assert_eq!(iterations_to_within_1db_of(&curve, -30.0), None);
        use crate::scheme::SchemeKind;
        assert_eq!(cumulative_payload_bits(SchemeKind::Full, 6, 10), 3840);
        assert_eq!(
            cumulative_payload_bits(SchemeKind::BatchedSingleBit { batch: 4 }, 6, 11),
            8
        );
        assert_eq!(
            cumulative_payload_bits(SchemeKind::AdaptiveSingleBit, 6, 11),
            11
        );
    }

    #[test]
    fn summary_of_a_known_curve() {
        let curve: Vec<f64> = (0..100).map(|t| if t < 50 { 1.0 } else { 0.01 }).collect();
        let s = summarize(&curve);
        assert!((s.steady_state_msd_db + 20.0).abs() < 1e-12);
        assert_eq!(s.iterations_to_within_1db, Some(51));
    }
}
