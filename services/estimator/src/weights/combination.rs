//! The combination as configuration writes it ([`Combination`]): a named rule, explicit
//! weights on the graph's links, or a dense matrix, tagged by `rule`. Scenario files
//! (`[combination]`) and the control API's JSON take this one form; [`Combination::rule`]
//! turns it into the [`CombinationRule`] the checked weights are built from.

use serde::{Deserialize, Serialize};

use super::{CombinationRule, CombinationWeights};
use crate::topology::Topology;

/// The combination step's weights: a rule applied to the graph, explicit weights on the
/// graph's links (`links`: what `GET` shows when no rule rebuilds the matrix; `N + 2E`
/// values), or an explicit dense matrix (`matrix`: `N^2` values).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(tag = "rule", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Combination {
    /// `lambda_ik = alpha / max(n_i, n_k)` for neighbours (the paper: alpha = 0.1).
    ScaledMetropolis { alpha: f64 },
    /// `ScaledMetropolis` with `alpha = 1`. (Empty struct variants, not unit variants: serde
    /// ignores unknown fields next to the tag of a unit variant.)
    Metropolis {},
    /// `1 / n_i` over the closed neighbourhood.
    Uniform {},
    /// `n_k / sum_{l in N_i} n_l` over the closed neighbourhood.
    RelativeDegree {},
    /// An explicit `N x N` matrix; row `i` holds node `i`'s weights (rows sum to 1,
    /// non-negative, zero outside the graph).
    Matrix { rows: Vec<Vec<f64>> },
    /// Explicit weights on the graph's links: `self_weights[i - 1] = lambda_ii`, and every
    /// link given a weight (a link not listed weighs 0); each node's weights sum to 1.
    Links {
        self_weights: Vec<f64>,
        links: Vec<LinkWeight>,
    },
}

/// `lambda_ik`: the weight node `node` gives its graph neighbour `neighbour` (ids from 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct LinkWeight {
    pub node: usize,
    pub neighbour: usize,
    pub weight: f64,
}

impl Combination {
    /// The estimator's rule.
    pub fn rule(&self) -> CombinationRule {
        match self {
            Self::ScaledMetropolis { alpha } => CombinationRule::ScaledMetropolis { alpha: *alpha },
            Self::Metropolis {} => CombinationRule::Metropolis,
            Self::Uniform {} => CombinationRule::Uniform,
            Self::RelativeDegree {} => CombinationRule::RelativeDegree,
            Self::Matrix { rows } => CombinationRule::Matrix(rows.clone()),
            Self::Links {
                self_weights,
                links,
            } => CombinationRule::Links {
                self_weights: self_weights.clone(),
                // ids from 1; 0 (and anything past N) is refused by the graph check
                links: links
                    .iter()
                    .map(|l| {
                        (
                            l.node.wrapping_sub(1),
                            l.neighbour.wrapping_sub(1),
                            l.weight,
                        )
                    })
                    .collect(),
            },
        }
    }

    /// The named rule that builds exactly `weights` on `topology`, or the explicit links.
    ///
    /// A [`Scenario`](crate::Scenario) keeps only its checked matrix, not the rule it came
    /// from; recovering the rule lets `GET /v1/network` show `{"rule": "scaled-metropolis",
    /// "alpha": 0.1}` for the paper rather than 49 numbers. A rule is reported only if it
    /// rebuilds the matrix bit for bit, so the initial configuration is exactly the scenario's.
    pub fn infer(weights: &CombinationWeights, topology: &Topology) -> Self {
        let mut candidates = Vec::new();
        if let Some(&(i, k)) = topology.edges().first() {
            let degree = topology.closed_degree(i).max(topology.closed_degree(k)) as f64;
            let alpha = weights.matrix()[(i, k)] * degree;
            // alpha as a user wrote it: 0.1, not 0.10000000000000002.
            let rounded = format!("{alpha:.12e}").parse().unwrap_or(alpha);
            for alpha in [rounded, alpha] {
                if alpha == 1.0 {
                    candidates.push(Self::Metropolis {});
                } else {
                    candidates.push(Self::ScaledMetropolis { alpha });
                }
            }
        }
        candidates.push(Self::Uniform {});
        candidates.push(Self::RelativeDegree {});
        candidates
            .into_iter()
            .find(|c| {
                CombinationWeights::new(&c.rule(), topology)
                    .is_ok_and(|w| w.matrix() == weights.matrix())
            })
            .unwrap_or_else(|| Self::links_of(weights, topology))
    }

    /// `weights` as explicit links (every graph link, both ways, zero weights included).
    pub fn links_of(weights: &CombinationWeights, topology: &Topology) -> Self {
        let m = weights.matrix();
        Self::Links {
            self_weights: (0..topology.len()).map(|i| m[(i, i)]).collect(),
            links: (0..topology.len())
                .flat_map(|i| {
                    topology.neighbours(i).iter().map(move |&k| LinkWeight {
                        node: i + 1,
                        neighbour: k + 1,
                        weight: m[(i, k)],
                    })
                })
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Deserialize)]
    struct File {
        combination: Combination,
    }

    /// A scenario file's `[combination]` takes every form the control API does, explicit
    /// links included, and the paper's rule is inferred back from its matrix.
    #[test]
    fn files_take_the_apis_forms() {
        let t = Topology::from_edges(3, &[[1, 2], [2, 3]]).unwrap();
        let f: File = toml::from_str(
            "[combination]\nrule = \"links\"\nself_weights = [0.9, 0.8, 0.9]\n\
             links = [{ node = 1, neighbour = 2, weight = 0.1 }, { node = 2, neighbour = 1, weight = 0.1 },\n\
             { node = 2, neighbour = 3, weight = 0.1 }, { node = 3, neighbour = 2, weight = 0.1 }]",
        )
        .unwrap();
        let w = CombinationWeights::new(&f.combination.rule(), &t).unwrap();
        assert_eq!(w.matrix()[(1, 2)], 0.1);
        assert_eq!(Combination::links_of(&w, &t), f.combination);
        let f: File =
            toml::from_str("[combination]\nrule = \"scaled-metropolis\"\nalpha = 0.1").unwrap();
        let w = CombinationWeights::new(&f.combination.rule(), &t).unwrap();
        assert_eq!(Combination::infer(&w, &t), f.combination);
        assert!(toml::from_str::<File>("[combination]\nrule = \"uniform\"\nalpha = 1").is_err());
    }
}
