//! Resilient combination: a node scores each neighbour's reconstruction on its own data and
//! leaves the worst out of the combination (R-DLMS: Li, Abbas and Koutsoukos, *Resilient
//! Distributed Diffusion in Networks With Adversaries*, IEEE TSIPN 2020).
//!
//! Why: certificates keep strangers out, not a node that holds a valid certificate and lies
//! (or whose sensor broke). Without this, one such neighbour moves every honest node as far
//! as it likes, since the combination trusts every reconstruction it holds.
//!
//! Node `k` keeps, for each neighbour `l`, the cost of `l`'s reconstruction `a_l` on `k`'s own
//! last `W` samples, `J_k(a_l) = (1/W) sum (d_k(s) - u_k(s)^T a_l(s))^2`, and combines without
//! the `F` neighbours of largest cost, the weights renormalized over the rest. The guarantee
//! of the paper: honest nodes converge when no honest neighbourhood holds more than `F`
//! attackers. It needs only what a receiver already holds, so it fits every scheme, the
//! compressed ones included; an excluded neighbour is still decoded (its replica follows its
//! updates), so that it can come back. The cost is a sliding sum over a ring of the last `W`
//! squared errors per neighbour, `O(m)` per neighbour per iteration (the dot product), not a
//! replay of `W` samples; the sum is recomputed from the ring once per window, so rounding
//! does not accumulate.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The resilience of one scheme: leave the `exclude` worst neighbours out, scored over the
/// last `window` samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Resilience {
    /// `F`: neighbours left out of each combination.
    pub exclude: usize,
    /// `W`: samples a cost is taken over.
    pub window: usize,
}

/// The resilient combination as configuration writes it, `{exclude = F, window = W}` in a
/// scenario file and `{"exclude": F, "window": W}` in the control API: every node leaves out
/// of its combination up to `exclude` neighbours that score clearly worse than its own
/// estimate on its own last `window` samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct ResilienceBody {
    /// `F`: neighbours left out at most (below every node's neighbour count; 0: off).
    pub exclude: usize,
    /// `W`: samples a neighbour is scored over (1..=4096; default 100).
    #[serde(default)]
    pub window: Option<usize>,
}

impl ResilienceBody {
    pub fn of(r: Resilience) -> Self {
        Self {
            exclude: r.exclude,
            window: Some(r.window),
        }
    }

    pub fn resilience(&self) -> Resilience {
        Resilience {
            exclude: self.exclude,
            window: self.window.unwrap_or(DEFAULT_WINDOW),
        }
    }
}

/// A resilience setting that cannot work on a graph.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ResilienceError {
    #[error("resilience window must be at least 1 sample, got {0}")]
    Window(usize),
    #[error("resilience window must be in 1..={MAX_WINDOW} samples, got {0}")]
    WindowTooLarge(usize),
    #[error(
        "resilience exclude = {exclude} leaves node {node} no neighbour to combine with (it has {neighbours}): exclude must be below every node's neighbour count"
    )]
    Exclude {
        exclude: usize,
        node: usize,
        neighbours: usize,
    },
}

/// The window of a resilience setting that leaves it out.
pub const DEFAULT_WINDOW: usize = 100;

/// Largest window a setting may ask for: a node keeps `W` squared errors per neighbour, so
/// this bounds its memory (`(neighbours + 1) * W` values: 352 kB at 10 neighbours).
pub const MAX_WINDOW: usize = 4096;

impl Default for Resilience {
    /// Off (`F = 0`), with the default window.
    fn default() -> Self {
        Self {
            exclude: 0,
            window: DEFAULT_WINDOW,
        }
    }
}

impl Resilience {
    /// How much worse than the node's own estimate a neighbour must score to be left out:
    /// `1 + 3 sqrt(2 / W)`, three standard deviations of a mean of `W` squared Gaussian errors
    /// (1.42 for `W = 100`). Without it the rule leaves out an honest neighbour whenever one
    /// scores a little worse by chance, which cost 0.7 dB of steady state on the paper
    /// network with no attack at all.
    pub fn margin(&self) -> f64 {
        1.0 + 3.0 * (2.0 / self.window.max(1) as f64).sqrt()
    }

    /// Whether any neighbour is ever left out (`F > 0`).
    pub fn is_on(&self) -> bool {
        self.exclude > 0
    }

    /// Checks the setting against the neighbour counts of the nodes it protects (`(node,
    /// neighbours)`, node 0-based): `W >= 1`, and `F` below every such node's neighbour count
    /// (so every one keeps at least one neighbour; `F = 0` is resilience off).
    pub fn check(
        &self,
        degrees: impl IntoIterator<Item = (usize, usize)>,
    ) -> Result<(), ResilienceError> {
        if self.window == 0 {
            return Err(ResilienceError::Window(self.window));
        }
        if self.window > MAX_WINDOW {
            return Err(ResilienceError::WindowTooLarge(self.window));
        }
        if self.exclude == 0 {
            return Ok(());
        }
        for (i, d) in degrees {
            if self.exclude >= d {
                return Err(ResilienceError::Exclude {
                    exclude: self.exclude,
                    node: i + 1,
                    neighbours: d,
                });
            }
        }
        Ok(())
    }
}

/// One node's costs of its neighbours' reconstructions (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct NeighbourCosts {
    window: usize,
    /// `neighbours * window` squared errors, neighbour-major.
    ring: Vec<f64>,
    sums: Vec<f64>,
    /// The ring position the next sample goes to, and how many samples it holds (up to W).
    next: usize,
    filled: usize,
}

impl NeighbourCosts {
    /// Costs of `neighbours` neighbours over `window` samples (at least 1).
    pub fn new(neighbours: usize, window: usize) -> Self {
        let window = window.max(1);
        Self {
            window,
            ring: vec![0.0; neighbours * window],
            sums: vec![0.0; neighbours],
            next: 0,
            filled: 0,
        }
    }

    /// Samples a cost is taken over.
    pub fn window(&self) -> usize {
        self.window
    }

    /// Neighbours scored.
    pub fn len(&self) -> usize {
        self.sums.len()
    }

    pub fn is_empty(&self) -> bool {
        self.sums.is_empty()
    }

    /// Adds the node's sample `(u, d)`: for neighbour slot `j`, the squared error of
    /// `estimates[j]` on it (`estimates` in slot order, one per neighbour).
    pub fn record<'a>(
        &mut self,
        u: &[f64],
        d: f64,
        estimates: impl IntoIterator<Item = &'a [f64]>,
    ) {
        let (w, at) = (self.window, self.next);
        for (j, a) in estimates.into_iter().enumerate().take(self.sums.len()) {
            let e = d - u.iter().zip(a).map(|(x, y)| x * y).sum::<f64>();
            let e2 = e * e;
            let slot = &mut self.ring[j * w + at];
            self.sums[j] += e2 - *slot;
            *slot = e2;
        }
        self.next = (at + 1) % w;
        self.filled = (self.filled + 1).min(w);
        if self.next == 0 {
            // once per window: the sums again from the ring, so rounding does not pile up
            for (j, s) in self.sums.iter_mut().enumerate() {
                *s = self.ring[j * w..(j + 1) * w].iter().sum();
            }
        }
    }

    /// `J(a_j)`: the mean squared error of neighbour slot `j` over the samples held (0 before
    /// the first).
    pub fn cost(&self, j: usize) -> f64 {
        if self.filled == 0 {
            return 0.0;
        }
        self.sums.get(j).copied().unwrap_or(0.0) / self.filled as f64
    }

    /// Writes into `out` the slots of the `exclude` largest costs among the slots `candidate`
    /// allows (a tie goes against the higher slot, so the choice is deterministic); nothing
    /// before the first sample.
    pub fn worst(&self, exclude: usize, candidate: impl Fn(usize) -> bool, out: &mut Vec<usize>) {
        out.clear();
        if self.filled == 0 || exclude == 0 {
            return;
        }
        out.extend((0..self.sums.len()).filter(|&j| candidate(j)));
        out.sort_by(|&a, &b| {
            self.sums[b]
                .partial_cmp(&self.sums[a])
                .unwrap_or(std::cmp::Ordering::Equal)
                .then(b.cmp(&a))
        });
        out.truncate(exclude);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_are_checked_against_the_graph() {
        let ok = Resilience {
            exclude: 1,
            window: 100,
        };
        assert_eq!(ok.check([(0, 2), (1, 3), (2, 2)]), Ok(()));
        assert_eq!(
            ok.check([(0, 2), (1, 1), (2, 3)]),
            Err(ResilienceError::Exclude {
                exclude: 1,
                node: 2,
                neighbours: 1
            })
        );
        let no_window = Resilience {
            exclude: 0,
            window: 0,
        };
        assert_eq!(no_window.check([(0, 1)]), Err(ResilienceError::Window(0)));
        let off = Resilience {
            exclude: 0,
            window: 1,
        };
        assert_eq!(off.check([(0, 0), (1, 1)]), Ok(()), "F = 0 is off");
    }

    /// The sliding cost equals the mean over the last W samples computed from scratch, and the
    /// neighbour whose estimate is far from the truth is the worst.
    #[test]
    fn the_sliding_cost_is_the_mean_of_the_last_w_squared_errors() {
        let w_o = [0.5, -1.0, 2.0];
        let honest = [0.45, -0.95, 2.1];
        let liar = [-0.5, 1.0, -2.0];
        let (window, samples) = (7, 40);
        let mut costs = NeighbourCosts::new(2, window);
        let mut history: Vec<[f64; 2]> = Vec::new();
        let mut x = 0.3f64;
        for s in 0..samples {
            // a deterministic regressor sequence
            let u: Vec<f64> = (0..3)
                .map(|j| {
                    x = (x * 3.7 + 0.1 * j as f64).sin();
                    x
                })
                .collect();
            let d = u.iter().zip(w_o).map(|(a, b)| a * b).sum::<f64>() + 0.01 * (s as f64).cos();
            costs.record(&u, d, [&honest[..], &liar[..]]);
            let e = |a: &[f64; 3]| {
                let e = d - u.iter().zip(a).map(|(x, y)| x * y).sum::<f64>();
                e * e
            };
            history.push([e(&honest), e(&liar)]);
            let from = history.len().saturating_sub(window);
            for j in 0..2 {
                let held = &history[from..];
                let mean = held.iter().map(|h| h[j]).sum::<f64>() / held.len() as f64;
                assert!(
                    (costs.cost(j) - mean).abs() <= 1e-12 * mean.max(1.0),
                    "sample {s}, neighbour {j}: {} against {mean}",
                    costs.cost(j)
                );
            }
        }
        let mut out = Vec::new();
        costs.worst(1, |_| true, &mut out);
        assert_eq!(out, vec![1]);
        costs.worst(1, |j| j != 1, &mut out);
        assert_eq!(out, vec![0], "only the candidates");
        costs.worst(0, |_| true, &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn nothing_is_excluded_before_the_first_sample_and_ties_are_deterministic() {
        let mut costs = NeighbourCosts::new(3, 4);
        let mut out = vec![9];
        costs.worst(1, |_| true, &mut out);
        assert!(out.is_empty());
        let a = [1.0];
        costs.record(&[1.0], 0.0, [&a[..], &a[..], &[0.0][..]]);
        costs.worst(1, |_| true, &mut out);
        assert_eq!(out, vec![1], "a tie goes against the higher slot");
        assert_eq!(costs.cost(2), 0.0);
    }
}
