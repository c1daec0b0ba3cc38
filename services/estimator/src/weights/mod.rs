//! Combination weights `Lambda = [lambda_ik]` of the ATC step.
//!
//! A [`CombinationRule`] is what a user asks for; [`CombinationWeights`] is the checked result:
//! rows sum to 1, entries non-negative and finite, and `lambda_ik > 0` only where `i = k` or
//! `i`, `k` are linked. Only checked weights reach the algorithms (the `Valid*` pattern of linfa).
//! [`Combination`] is the rule as files and the control API write it.

use nalgebra::DMatrix;

use crate::error::ConfigError;
use crate::topology::Topology;

mod combination;

pub use combination::{Combination, LinkWeight};

/// Tolerance on row sums.
pub const ROW_SUM_TOLERANCE: f64 = 1e-9;

/// How to build the combination matrix from the graph. Degrees `n_k` are closed-neighbourhood
/// sizes `|N_k|` (neighbours plus the node itself), as in Sayed's and the paper's notation.
#[derive(Debug, Clone, PartialEq)]
pub enum CombinationRule {
    /// The paper's modified Metropolis rule: `lambda_ik = alpha / max(n_i, n_k)` for linked
    /// `i != k`, `lambda_ii = 1 - sum_k lambda_ik`. The paper uses `alpha = 0.1`.
    ScaledMetropolis { alpha: f64 },
    /// Metropolis: `ScaledMetropolis` with `alpha = 1`.
    Metropolis,
    /// `lambda_ik = 1 / n_i` over the closed neighbourhood.
    Uniform,
    /// Relative degree: `lambda_ik = n_k / sum_{l in N_i} n_l` over the closed neighbourhood.
    RelativeDegree,
    /// An explicit `N x N` matrix, row `i` holding node `i`'s weights.
    Matrix(Vec<Vec<f64>>),
    /// Explicit weights on the graph's links: `lambda_ii` by node, and `(i, k, lambda_ik)`
    /// (0-based) for the links given a weight (a link not listed weighs 0; each at most once).
    Links {
        self_weights: Vec<f64>,
        links: Vec<(usize, usize, f64)>,
    },
}

/// A validated combination matrix, stored densely and as sparse rows for the hot path.
#[derive(Debug, Clone, PartialEq)]
pub struct CombinationWeights {
    dense: DMatrix<f64>,
    self_weight: Vec<f64>,
    /// For each node `i`: `(k, lambda_ik)` for neighbours `k != i` with `lambda_ik > 0`.
    rows: Vec<Vec<(usize, f64)>>,
}

impl CombinationWeights {
    /// Builds and checks the weights of `rule` on `topology`.
    pub fn new(rule: &CombinationRule, topology: &Topology) -> Result<Self, ConfigError> {
        let n = topology.len();
        let deg = |k: usize| topology.closed_degree(k) as f64;
        let mut dense = DMatrix::zeros(n, n);
        match rule {
            CombinationRule::ScaledMetropolis { alpha } => {
                metropolis(&mut dense, topology, *alpha)?
            }
            CombinationRule::Metropolis => metropolis(&mut dense, topology, 1.0)?,
            CombinationRule::Uniform => {
                for i in 0..n {
                    dense[(i, i)] = 1.0 / deg(i);
                    for &k in topology.neighbours(i) {
                        dense[(i, k)] = 1.0 / deg(i);
                    }
                }
            }
            CombinationRule::RelativeDegree => {
                for i in 0..n {
                    let total: f64 =
                        deg(i) + topology.neighbours(i).iter().map(|&k| deg(k)).sum::<f64>();
                    dense[(i, i)] = deg(i) / total;
                    for &k in topology.neighbours(i) {
                        dense[(i, k)] = deg(k) / total;
                    }
                }
            }
            CombinationRule::Matrix(rows) => {
                if rows.len() != n {
                    return Err(ConfigError::WrongLength {
                        what: "combination matrix".into(),
                        expected: n,
                        got: rows.len(),
                    });
                }
                for (i, row) in rows.iter().enumerate() {
                    if row.len() != n {
                        return Err(ConfigError::WrongLength {
                            what: format!("combination matrix row {}", i + 1),
                            expected: n,
                            got: row.len(),
                        });
                    }
                    for (k, &v) in row.iter().enumerate() {
                        dense[(i, k)] = v;
                    }
                }
            }
            CombinationRule::Links {
                self_weights,
                links,
            } => {
                if self_weights.len() != n {
                    return Err(ConfigError::WrongLength {
                        what: "self weights".into(),
                        expected: n,
                        got: self_weights.len(),
                    });
                }
                for (i, &v) in self_weights.iter().enumerate() {
                    dense[(i, i)] = v;
                }
                let mut given = std::collections::HashSet::new();
                for &(i, k, v) in links {
                    if i >= n || k >= n || i == k || !topology.are_linked(i, k) {
                        return Err(ConfigError::WeightOutsideGraph {
                            row: i.saturating_add(1),
                            col: k.saturating_add(1),
                            value: v,
                        });
                    }
                    if !given.insert((i, k)) {
                        return Err(ConfigError::out_of_range(
                            "links",
                            "each link at most once",
                            format!("({}, {}) twice", i + 1, k + 1),
                        ));
                    }
                    dense[(i, k)] = v;
                }
            }
        }
        Self::from_dense(dense, topology)
    }

    /// Checks an explicit matrix against the graph.
    pub fn from_dense(dense: DMatrix<f64>, topology: &Topology) -> Result<Self, ConfigError> {
        let n = topology.len();
        if dense.nrows() != n || dense.ncols() != n {
            return Err(ConfigError::WrongLength {
                what: "combination matrix".into(),
                expected: n,
                got: dense.nrows(),
            });
        }
        let mut rows = vec![Vec::new(); n];
        let mut self_weight = vec![0.0; n];
        for i in 0..n {
            let mut sum = 0.0;
            for k in 0..n {
                let v = dense[(i, k)];
                if !(v.is_finite() && v >= 0.0) {
                    return Err(ConfigError::BadWeight {
                        row: i + 1,
                        col: k + 1,
                        value: v,
                    });
                }
                if v > 0.0 && i != k && !topology.are_linked(i, k) {
                    return Err(ConfigError::WeightOutsideGraph {
                        row: i + 1,
                        col: k + 1,
                        value: v,
                    });
                }
                sum += v;
                if i == k {
                    self_weight[i] = v;
                } else if v > 0.0 {
                    rows[i].push((k, v));
                }
            }
            if (sum - 1.0).abs() > ROW_SUM_TOLERANCE {
                return Err(ConfigError::NotStochastic { row: i + 1, sum });
            }
        }
        Ok(Self {
            dense,
            self_weight,
            rows,
        })
    }

    /// The identity (no cooperation).
    pub fn identity(n: usize) -> Self {
        Self {
            dense: DMatrix::identity(n, n),
            self_weight: vec![1.0; n],
            rows: vec![Vec::new(); n],
        }
    }

    pub fn len(&self) -> usize {
        self.self_weight.len()
    }

    pub fn is_empty(&self) -> bool {
        self.self_weight.is_empty()
    }

    /// `lambda_ii`.
    pub fn self_weight(&self, i: usize) -> f64 {
        self.self_weight[i]
    }

    /// `(k, lambda_ik)` for the neighbours with positive weight.
    pub fn neighbour_weights(&self, i: usize) -> &[(usize, f64)] {
        &self.rows[i]
    }

    /// The full matrix.
    pub fn matrix(&self) -> &DMatrix<f64> {
        &self.dense
    }
}

fn metropolis(
    dense: &mut DMatrix<f64>,
    topology: &Topology,
    alpha: f64,
) -> Result<(), ConfigError> {
    if !(alpha.is_finite() && alpha > 0.0 && alpha <= 1.0) {
        return Err(ConfigError::out_of_range(
            "metropolis alpha",
            "in (0, 1]",
            alpha,
        ));
    }
    for i in 0..topology.len() {
        let mut off = 0.0;
        for &k in topology.neighbours(i) {
            let w = alpha / topology.closed_degree(i).max(topology.closed_degree(k)) as f64;
            dense[(i, k)] = w;
            off += w;
        }
        dense[(i, i)] = 1.0 - off;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn paper_weights() {
        let t = Topology::paper();
        let w =
            CombinationWeights::new(&CombinationRule::ScaledMetropolis { alpha: 0.1 }, &t).unwrap();
        // node 1 (degree 2, closed 3) links nodes 2 and 3 (closed 4): 0.1/4 each.
        assert_relative_eq!(w.matrix()[(0, 1)], 0.025);
        assert_relative_eq!(w.self_weight(0), 0.95);
        for i in 0..7 {
            assert_relative_eq!(w.matrix().row(i).sum(), 1.0, epsilon = 1e-12);
        }
    }

    #[test]
    fn every_rule_is_stochastic_on_random_graphs() {
        let t = Topology::random_geometric(80, 0.25, 11).unwrap();
        for rule in [
            CombinationRule::Metropolis,
            CombinationRule::Uniform,
            CombinationRule::RelativeDegree,
            CombinationRule::ScaledMetropolis { alpha: 0.5 },
        ] {
            let w = CombinationWeights::new(&rule, &t).unwrap();
            for i in 0..80 {
                assert_relative_eq!(w.matrix().row(i).sum(), 1.0, epsilon = 1e-12);
                assert!(w.self_weight(i) > 0.0);
            }
        }
    }

    #[test]
    fn bad_matrices_are_rejected() {
        let t = Topology::from_edges(3, &[[1, 2], [2, 3]]).unwrap();
        let m = |rows: Vec<Vec<f64>>| CombinationWeights::new(&CombinationRule::Matrix(rows), &t);
        assert!(matches!(
            m(vec![
                vec![0.5, 0.4, 0.0],
                vec![0.5, 0.5, 0.0],
                vec![0.0, 0.5, 0.5]
            ]),
            Err(ConfigError::NotStochastic { row: 1, .. })
        ));
        assert!(matches!(
            m(vec![
                vec![0.5, 0.0, 0.5],
                vec![0.5, 0.5, 0.0],
                vec![0.0, 0.5, 0.5]
            ]),
            Err(ConfigError::WeightOutsideGraph { row: 1, col: 3, .. })
        ));
        assert!(matches!(
            m(vec![
                vec![1.5, -0.5, 0.0],
                vec![0.5, 0.5, 0.0],
                vec![0.0, 0.5, 0.5]
            ]),
            Err(ConfigError::BadWeight { row: 1, col: 2, .. })
        ));
        assert!(matches!(
            m(vec![vec![1.0; 3]; 2]),
            Err(ConfigError::WrongLength { .. })
        ));
        assert!(
            m(vec![
                vec![0.5, 0.5, 0.0],
                vec![0.25, 0.5, 0.25],
                vec![0.0, 0.5, 0.5]
            ])
            .is_ok()
        );
    }
}
