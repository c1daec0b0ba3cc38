//! The resilient combination: every node's costs of its neighbours' replicas, per lane, the
//! weights without the worst, and the exclusions counted; only built when a scheme asks.

use crate::lanes::Real;
use crate::resilience::{NeighbourCosts, Resilience};
use crate::scheme::{SchemeKind, kernel};
use crate::weights::CombinationWeights;

/// The exclusions honest nodes made, counted over links and iterations: a link is one honest
/// node and one of its neighbours at one iteration (from the attack's start on, when there is
/// one; per trial lane).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Exclusions {
    /// Links to a compromised neighbour, and how many of them were left out.
    pub attacker_links: u64,
    pub attackers_excluded: u64,
    /// Links to an honest neighbour, and how many of them were left out.
    pub honest_links: u64,
    pub honest_excluded: u64,
}

impl Exclusions {
    pub fn add(&mut self, other: &Self) {
        self.attacker_links += other.attacker_links;
        self.attackers_excluded += other.attackers_excluded;
        self.honest_links += other.honest_links;
        self.honest_excluded += other.honest_excluded;
    }

    /// The fraction of links to compromised neighbours left out (`None` without any).
    pub fn attacker_fraction(&self) -> Option<f64> {
        (self.attacker_links > 0)
            .then(|| self.attackers_excluded as f64 / self.attacker_links as f64)
    }

    /// The fraction of links to honest neighbours left out (`None` without any).
    pub fn honest_fraction(&self) -> Option<f64> {
        (self.honest_links > 0).then(|| self.honest_excluded as f64 / self.honest_links as f64)
    }
}

/// The resilient combination's state: every node's costs of its neighbours, per lane.
#[derive(Debug, Clone)]
pub(super) struct Resilient<R: Real> {
    exclude: usize,
    /// A neighbour is a candidate for exclusion when its cost exceeds the node's own times
    /// this ([`Resilience::margin`]).
    margin: f64,
    /// `costs[i * lanes + b]`: node `i`'s costs in lane `b`; the last slot is its own `phi`.
    costs: Vec<NeighbourCosts>,
    /// One lane of `u_i`, and of every estimate scored (the neighbours', then the node's own).
    u: Vec<f64>,
    estimates: Vec<f64>,
    worst: Vec<usize>,
    /// This node's weights this iteration (per lane: 0 for a neighbour left out).
    pub(super) weights: Vec<R>,
    pub(super) self_weight: R,
    pub(super) exclusions: Exclusions,
}

impl<R: Real> Resilient<R> {
    pub(super) fn new(resilience: Resilience, weights: &CombinationWeights, m: usize) -> Self {
        let n = weights.len();
        let degrees: Vec<usize> = (0..n).map(|i| weights.neighbour_weights(i).len()).collect();
        let max = degrees.iter().copied().max().unwrap_or(0);
        Self {
            exclude: resilience.exclude,
            margin: resilience.margin(),
            costs: degrees
                .iter()
                .flat_map(|&d| {
                    (0..R::LANES).map(move |_| NeighbourCosts::new(d + 1, resilience.window))
                })
                .collect(),
            u: vec![0.0; m],
            estimates: vec![0.0; (max + 1) * m],
            worst: Vec::with_capacity(max),
            weights: vec![R::splat(0.0); max],
            self_weight: R::splat(0.0),
            exclusions: Exclusions::default(),
        }
    }

    /// Scores node `i`'s neighbours on its sample `(u, d)` (every lane) and sets
    /// `self_weight` and `weights` for its combination: its `F` worst neighbours among those
    /// scoring worse than its own `phi` get weight 0, the others share the node's weights
    /// renormalized. `counted`: `None` when this node's exclusions are not counted, else the
    /// honest mask (`None` inside: no attack, every neighbour honest).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn choose<const M: usize>(
        &mut self,
        i: usize,
        kind: SchemeKind,
        weights: &CombinationWeights,
        (u, d): (&[R], R),
        (phi, own): (&[R], &[R]),
        source: &[R],
        counted: Option<Option<&[bool]>>,
    ) {
        let m = phi.len();
        let neighbours = weights.neighbour_weights(i);
        let degree = neighbours.len();
        let self_weight = weights.self_weight(i);
        let scale = kernel::combine_scale::<M, R>(kind, phi);
        let Self {
            exclude,
            margin,
            costs,
            u: u_b,
            estimates,
            worst,
            weights: out,
            self_weight: self_out,
            exclusions,
        } = self;
        for b in 0..R::LANES {
            for (x, y) in u_b.iter_mut().zip(u) {
                *x = y.lane(b);
            }
            let scale_b = scale.lane(b);
            for (j, &(k, _)) in neighbours.iter().enumerate() {
                let a = &source[k * m..(k + 1) * m];
                for (x, y) in estimates[j * m..(j + 1) * m].iter_mut().zip(a) {
                    *x = scale_b * y.lane(b);
                }
            }
            for (x, y) in estimates[degree * m..(degree + 1) * m].iter_mut().zip(own) {
                *x = y.lane(b);
            }
            let cost = &mut costs[i * R::LANES + b];
            cost.record(u_b, d.lane(b), estimates.chunks_exact(m).take(degree + 1));
            let own = cost.cost(degree);
            let cost: &NeighbourCosts = cost;
            let bar = own * *margin;
            cost.worst(*exclude, |j| j < degree && cost.cost(j) > bar, worst);
            let norm = self_weight
                + neighbours
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| !worst.contains(j))
                    .map(|(_, &(_, l))| l)
                    .sum::<f64>();
            self_out.set_lane(b, self_weight / norm);
            for (j, (&(k, lambda), o)) in neighbours.iter().zip(out.iter_mut()).enumerate() {
                let excluded = worst.contains(&j);
                o.set_lane(b, if excluded { 0.0 } else { lambda / norm });
                if let Some(mask) = counted {
                    let honest = mask.is_none_or(|h| h[k]);
                    match (honest, excluded) {
                        (true, e) => {
                            exclusions.honest_links += 1;
                            exclusions.honest_excluded += u64::from(e);
                        }
                        (false, e) => {
                            exclusions.attacker_links += 1;
                            exclusions.attackers_excluded += u64::from(e);
                        }
                    }
                }
            }
        }
    }
}
