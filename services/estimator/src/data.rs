//! The data model `d_i(t) = w_o^T u_i(t) + v_i(t)` and its seeded random streams.
//!
//! Derivation (streams as in [`crate::rng`]), for a trial seed `S`:
//! * **Scenario draws**, domain `Scenario`, stream 0: the first `m` standard normals give `w_o`
//!   (`N(0, I_m)`, always drawn, used unless the target is fixed), then one uniform per node
//!   gives `beta_i ~ U[0, 1)` when the noise factors are drawn.
//! * **Observations of node `k`** (1-based id), domain `Data`, stream `k`, read in order with
//!   `rand_distr`'s ziggurat ([`Stream::ziggurat_normal`]): iteration `t` (1-based) takes the
//!   next `m + 1` standard normals `z_0..z_m`; `u_k(t) = sqrt(var_u) (z_0..z_{m-1})` and
//!   `v_k(t) = sqrt(var_v,k) z_m`. Asking for an iteration out of order replays the stream
//!   (`O(t)`, about 40 ns per iteration skipped at m = 6), so a networked node draws exactly
//!   what the simulator draws for it, whatever iteration it starts at.

use crate::rng::{Domain, Stream};

/// How the unknown `w_o` is chosen for each trial.
#[derive(Debug, Clone, PartialEq)]
pub enum TargetSpec {
    /// `w_o ~ N(0, I_m)`, drawn per trial (the paper: "randomly chosen").
    Gaussian,
    /// A fixed vector.
    Fixed(Vec<f64>),
}

/// How the noise factors `beta_i` (noise variance `noise_scale * beta_i`) are chosen.
#[derive(Debug, Clone, PartialEq)]
pub enum NoiseSpec {
    /// `beta_i ~ U[0, 1]`, drawn per trial (the paper).
    Uniform,
    /// Fixed factors, one per node.
    Fixed(Vec<f64>),
}

/// The validated data model of a scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct DataSpec {
    /// Dimension `m` of `w_o`.
    pub dimension: usize,
    /// Variance of every entry of `u_i(t)` (the paper: 0.1).
    pub regressor_variance: f64,
    /// Noise variance at node `i` is `noise_scale * beta_i` (the paper: 0.1).
    pub noise_scale: f64,
    pub beta: NoiseSpec,
    pub target: TargetSpec,
    /// Standard deviation of the random-walk step of every entry of `w_o` per iteration
    /// (`0`: a constant `w_o`, as in the paper), see [`TargetWalk`].
    pub drift: f64,
}

impl DataSpec {
    /// The paper's data model for dimension `m`.
    pub fn paper(m: usize) -> Self {
        Self {
            dimension: m,
            regressor_variance: 0.1,
            noise_scale: 0.1,
            beta: NoiseSpec::Uniform,
            target: TargetSpec::Gaussian,
            drift: 0.0,
        }
    }

    /// The unknown of a trial over time, starting from the trial's draw.
    pub fn walk(&self, seed: u64, start: &[f64]) -> TargetWalk {
        TargetWalk::new(seed, self.drift, start.to_vec())
    }

    /// Expected noise variance per node, averaged over the `beta` draw (`E[beta] = 1/2`).
    pub fn mean_noise_variances(&self, nodes: usize) -> Vec<f64> {
        match &self.beta {
            NoiseSpec::Uniform => vec![self.noise_scale * 0.5; nodes],
            NoiseSpec::Fixed(b) => b.iter().map(|b| self.noise_scale * b).collect(),
        }
    }

    /// `E[||w_o||^2]`, the initial MSD.
    pub fn mean_target_energy(&self) -> f64 {
        match &self.target {
            TargetSpec::Gaussian => self.dimension as f64,
            TargetSpec::Fixed(w) => w.iter().map(|x| x * x).sum(),
        }
    }

    /// Draws the per-trial quantities for `nodes` nodes under trial seed `seed`.
    pub fn draw_trial(&self, nodes: usize, seed: u64) -> TrialDraw {
        let mut stream = Stream::new(seed, Domain::Scenario, 0);
        let m = self.dimension;
        let mut drawn = vec![0.0; m];
        stream.fill_normals(&mut drawn, 1.0);
        let target = match &self.target {
            TargetSpec::Gaussian => drawn,
            TargetSpec::Fixed(w) => w.clone(),
        };
        let noise_variance = match &self.beta {
            NoiseSpec::Uniform => (0..nodes)
                .map(|_| self.noise_scale * stream.uniform())
                .collect(),
            NoiseSpec::Fixed(b) => b.iter().map(|b| self.noise_scale * b).collect(),
        };
        TrialDraw {
            target,
            noise_variance,
        }
    }
}

/// What a trial draws once: the unknown and the noise variances.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialDraw {
    /// `w_o`.
    pub target: Vec<f64>,
    /// `sigma_v,i^2` per node.
    pub noise_variance: Vec<f64>,
}

/// A drifting unknown: `w_o(0)` is the trial's draw and `w_o(t) = w_o(t - 1) + drift z(t)`,
/// with `z(t)` the `t`-th block of `m` standard normals of domain `Walk`, stream 0 (read in
/// order, `rand_distr`'s ziggurat). Iteration `t` observes `w_o(t)`, and its MSD is measured
/// against `w_o(t)`. With `drift = 0` it is constant and draws nothing.
#[derive(Debug, Clone)]
pub struct TargetWalk {
    seed: u64,
    drift: f64,
    start: Vec<f64>,
    current: Vec<f64>,
    stream: Stream,
    /// The iteration `current` belongs to.
    t: u64,
}

impl TargetWalk {
    pub fn new(seed: u64, drift: f64, start: Vec<f64>) -> Self {
        Self {
            seed,
            drift,
            current: start.clone(),
            start,
            stream: Stream::new(seed, Domain::Walk, 0),
            t: 0,
        }
    }

    /// Whether the unknown moves at all.
    pub fn drifts(&self) -> bool {
        self.drift > 0.0
    }

    /// `w_o(t)`; asking for an earlier iteration replays the walk from the start.
    pub fn at(&mut self, t: u64) -> &[f64] {
        if !self.drifts() {
            return &self.current;
        }
        if t < self.t {
            *self = Self::new(self.seed, self.drift, std::mem::take(&mut self.start));
        }
        while self.t < t {
            for w in &mut self.current {
                *w += self.drift * self.stream.ziggurat_normal();
            }
            self.t += 1;
        }
        &self.current
    }
}

/// The observation stream of one node: `(u_k(t), d_k(t))` for any `t`.
#[derive(Debug, Clone)]
pub struct NodeSource {
    seed: u64,
    index: usize,
    stream: Stream,
    next_t: u64,
    u_std: f64,
    noise_std: f64,
    /// A broken sensor: from this iteration on, the noise times this factor.
    corrupted: Option<(u64, f64)>,
}

impl NodeSource {
    /// The source of node `index` (0-based; its stream is the 1-based id).
    pub fn new(seed: u64, index: usize, spec: &DataSpec, noise_variance: f64) -> Self {
        Self {
            seed,
            index,
            stream: Self::stream(seed, index),
            next_t: 1,
            u_std: spec.regressor_variance.sqrt(),
            noise_std: noise_variance.sqrt(),
            corrupted: None,
        }
    }

    /// Breaks the sensor (the `sensor` attack): from iteration `start` on, the observation
    /// noise is `factor` times larger (the same draws, scaled).
    pub fn corrupt(&mut self, start: u64, factor: f64) {
        self.corrupted = Some((start, factor));
    }

    fn stream(seed: u64, index: usize) -> Stream {
        Stream::new(seed, Domain::Data, index as u64 + 1)
    }

    /// Whether the sensor is broken ([`corrupt`](Self::corrupt)).
    pub fn is_corrupted(&self) -> bool {
        self.corrupted.is_some()
    }

    /// Writes `u_k(t)` into `u` (length `m`) and returns `d_k(t)` for the unknown `target`.
    pub fn sample(&mut self, t: u64, target: &[f64], u: &mut [f64]) -> f64 {
        debug_assert!(t >= 1, "iterations are 1-based");
        if t < self.next_t {
            self.stream = Self::stream(self.seed, self.index);
            self.next_t = 1;
        }
        while self.next_t < t {
            for _ in 0..=u.len() {
                self.stream.ziggurat_normal();
            }
            self.next_t += 1;
        }
        self.next_t = t + 1;
        let mut d = 0.0;
        for (uj, wj) in u.iter_mut().zip(target) {
            *uj = self.stream.ziggurat_normal() * self.u_std;
            d += *uj * wj;
        }
        let v = self.stream.ziggurat_normal() * self.noise_std;
        match self.corrupted {
            Some((start, factor)) if t >= start => d + v * factor,
            _ => d + v,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_access_equals_sequential() {
        let spec = DataSpec::paper(6);
        let w = [1.0, 2.0, 3.0, -1.0, 0.5, 0.0];
        let mut seq = NodeSource::new(3, 2, &spec, 0.05);
        let mut u = [0.0; 6];
        let mut walked = Vec::new();
        for t in 1..=60 {
            let d = seq.sample(t, &w, &mut u);
            walked.push((u, d));
        }
        let mut jump = NodeSource::new(3, 2, &spec, 0.05);
        for t in [45u64, 2, 60, 17] {
            let d = jump.sample(t, &w, &mut u);
            assert_eq!((u, d), walked[t as usize - 1]);
        }
    }

    #[test]
    fn moments_match_the_model() {
        let spec = DataSpec::paper(5);
        let w = [0.0; 5];
        let mut src = NodeSource::new(9, 0, &spec, 0.04);
        let mut u = [0.0; 5];
        let (mut su, mut sd) = (0.0, 0.0);
        let n = 40_000;
        for t in 1..=n {
            sd += src.sample(t, &w, &mut u).powi(2);
            su += u.iter().map(|x| x * x).sum::<f64>();
        }
        assert!((su / (5 * n) as f64 - 0.1).abs() < 0.003);
        assert!((sd / n as f64 - 0.04).abs() < 0.002);
    }

    #[test]
    fn trial_draws() {
        let spec = DataSpec::paper(6);
        let a = spec.draw_trial(7, 1);
        assert_eq!(a, spec.draw_trial(7, 1));
        assert_ne!(a, spec.draw_trial(7, 2));
        assert_eq!(a.target.len(), 6);
        assert!(a.noise_variance.iter().all(|v| (0.0..0.1).contains(v)));
    }
}
