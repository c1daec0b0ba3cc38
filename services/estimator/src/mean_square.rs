//! Mean-square stability and the steady-state MSD of diffusion LMS, by direct methods in
//! bounded work.
//!
//! Under the independence assumption with Gaussian regressors (see [`crate::analysis`]) the
//! error covariance obeys `P' = F(P) + C` with
//!
//! ```text
//! F(P) = B P B^T + Lambda diag(gamma ∘ diag P) Lambda^T,   B = Lambda diag(1 - mu_k r_u),
//! gamma_k = mu_k^2 r_u^2 (m + 1),   C = Lambda diag(mu_k^2 r_u sigma_v,k^2) Lambda^T,
//! ```
//!
//! and the network is mean-square stable exactly when `rho(F) < 1`. Iterating the recursion
//! to its fixed point needs about `1 / (1 - rho)` steps: millions for small step sizes, an
//! unbounded number near the edge. Instead:
//!
//! 1. **A sufficient condition in `O(E)` per step** (after one `O(N^2)` read of the matrix). For `P ⪰ 0`, `|P_ij| <= sqrt(P_ii P_jj)` and
//!    Cauchy–Schwarz over each (stochastic) row give `diag F(P) <= M diag P` entrywise with
//!    `M_ij = s_i lambda_ij c_j^2 + lambda_ij^2 gamma_j` (`c_j = 1 - mu_j r_u`, `s_i` the row
//!    sum). `F` is monotone on the cone, so `rho(M) < 1` implies `F^k(P) -> 0`. Without
//!    cooperation (`Lambda = I`) this is each node's own bound `mu_k < 2 / ((m + 2) r_u)`; with
//!    it, neighbours with small steps make room for one with a large step. `rho(M) < 1` is
//!    certified by a Collatz–Wielandt bound (`max_i (Mv)_i / v_i < 1` for some `v > 0`).
//! 2. **The exact condition.** `F = F_0 + G` with `F_0(P) = B P B^T` (`rho(F_0) = rho(B)^2 < 1`
//!    once the network is mean stable) and `G >= 0` depending on `diag P` only, so
//!    `rho(F) < 1` iff `rho(T) < 1` for the non-negative `N x N` matrix
//!    `T v = diag S(Lambda diag(gamma ∘ v) Lambda^T)`, where `S = (I - F_0)^{-1}` is the
//!    solution of the Stein equation `X = B X B^T + Q`. `S` is computed by **doubling**
//!    (`X <- X + A X A^T`, `A <- A^2`: `2^K` terms of the series in `K` steps, `K` about
//!    `log2(1 / (1 - rho(B)))`, at most [`MAX_DOUBLINGS`]), and `rho(T)` is bracketed by
//!    Collatz–Wielandt bounds along a power iteration: decided as soon as the bracket
//!    excludes 1. A bracket that closes around 1 (within `1e-9`) is "at the edge": refused.
//! 3. **The steady state** solves `(I - T) p = diag S(C)` for `p = diag P`: by its Neumann
//!    series when that converges within a few dozen terms (one Stein solve each), else directly
//!    (LU on the explicit `T`, one Stein solve per column): `MSD = m sum(p) / N`.
//!
//! Every step is charged to a [`Budget`] (floating-point operations, counted the same way on
//! every machine, so that the control service and a node that re-checks a configuration
//! agree) that a caller may also cancel from another thread: the work stops at the next
//! matrix product, leaving nothing running behind.

use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

use crate::data::DataSpec;

/// Most squarings of `B` (the series then has `2^64` terms): beyond, `rho(B)` is within
/// about `1e-18` of 1 and the question is not decidable in floating point.
pub const MAX_DOUBLINGS: usize = 64;

/// Most power-iteration steps of either Collatz–Wielandt bracket.
const MAX_POWER_STEPS: usize = 500;

/// The doubling stops when `||B^(2^K)||_F^2` (the relative size of the series' tail) is below
/// this.
const TAIL: f64 = 1e-17;

/// Most terms of the Neumann series of the steady state before the explicit solve.
const NEUMANN_TERMS: usize = 40;

/// A bracket narrower than this around 1 is "at the edge of stability".
const EDGE: f64 = 1e-9;

/// Why a computation stopped before its answer.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum Stop {
    #[error("the check needs more than its work bound of {limit:.1e} floating-point operations")]
    Exhausted { limit: f64 },
    #[error("the check was cancelled")]
    Cancelled,
}

/// Work bound of a computation: a number of floating-point operations, and an optional flag
/// another thread sets to stop it.
#[derive(Debug)]
pub struct Budget<'a> {
    limit: f64,
    used: f64,
    cancel: Option<&'a AtomicBool>,
}

impl<'a> Budget<'a> {
    /// At most `limit` floating-point operations.
    pub fn new(limit: f64) -> Self {
        Self {
            limit,
            used: 0.0,
            cancel: None,
        }
    }

    /// Also stops when `flag` is set.
    pub fn cancelled_by(mut self, flag: &'a AtomicBool) -> Self {
        self.cancel = Some(flag);
        self
    }

    /// What was spent so far.
    pub fn used(&self) -> f64 {
        self.used
    }

    fn spend(&mut self, flops: f64) -> Result<(), Stop> {
        if self.cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            return Err(Stop::Cancelled);
        }
        self.used += flops;
        if self.used > self.limit {
            return Err(Stop::Exhausted { limit: self.limit });
        }
        Ok(())
    }
}

/// The steady-state network MSD (linear) of both forms of the recursion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SteadyStates {
    /// With the Gaussian fourth-moment term (what a simulation should match).
    pub gaussian: Option<f64>,
    /// The second-order form, without it.
    pub second_order: Option<f64>,
}

/// What the checks found.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Mean-square stable; `certificate` says which test showed it.
    Stable { certificate: &'static str },
    /// Mean-square unstable: `rho(F) >= lower >= 1`.
    Unstable { lower: f64 },
    /// The spectral radius is within [`EDGE`] of 1 (or `B` is within `1e-18` of it).
    Edge { lower: f64, upper: f64 },
}

/// The second-order recursion of one configuration (module docs).
#[derive(Debug, Clone)]
pub struct Recursion {
    lambda: DMatrix<f64>,
    /// `c_k = 1 - mu_k r_u`.
    c: Vec<f64>,
    b: DMatrix<f64>,
    gamma: Vec<f64>,
    noise: Vec<f64>,
    dimension: f64,
}

impl Recursion {
    /// The recursion of ATC diffusion LMS with combination matrix `lambda` (row `i`: node
    /// `i`'s weights) and step sizes `mu`; `fourth_moment` adds the Gaussian fourth-order
    /// term (without it `gamma = 0`: the second-order form).
    pub fn new(lambda: &DMatrix<f64>, data: &DataSpec, mu: &[f64], fourth_moment: bool) -> Self {
        let n = lambda.nrows();
        let m = data.dimension as f64;
        let r = data.regressor_variance;
        let noise = data.mean_noise_variances(n);
        let c: Vec<f64> = mu.iter().map(|mu| 1.0 - mu * r).collect();
        Self {
            lambda: lambda.clone(),
            b: DMatrix::from_fn(n, n, |i, k| lambda[(i, k)] * c[k]),
            c,
            gamma: mu
                .iter()
                .map(|mu| {
                    if fourth_moment {
                        mu * mu * r * r * (m + 1.0)
                    } else {
                        0.0
                    }
                })
                .collect(),
            noise: mu
                .iter()
                .zip(&noise)
                .map(|(mu, s)| mu * mu * r * s)
                .collect(),
            dimension: m,
        }
    }

    fn n(&self) -> usize {
        self.lambda.nrows()
    }

    /// Step 1 of the module docs: `true` when `rho(M) < 1` is certified.
    pub fn diagonal_bound_holds(&self, budget: &mut Budget) -> Result<bool, Stop> {
        let n = self.n();
        let row_sum: Vec<f64> = (0..n).map(|i| self.lambda.row(i).sum()).collect();
        let entries: Vec<(usize, usize, f64)> = (0..n)
            .flat_map(|i| (0..n).map(move |j| (i, j)))
            .filter_map(|(i, j)| {
                let l = self.lambda[(i, j)];
                let c2 = self.c[j] * self.c[j];
                (l != 0.0).then(|| (i, j, row_sum[i] * l * c2 + l * l * self.gamma[j]))
            })
            .collect();
        budget.spend((n * n) as f64)?;
        let bracket = perron_bracket(n, EDGE, budget, |v, budget| {
            budget.spend(2.0 * entries.len() as f64)?;
            let mut w = DVector::zeros(n);
            for &(i, j, x) in &entries {
                w[i] += x * v[j];
            }
            Ok(w)
        })?;
        Ok(matches!(bracket, Bracket::Below))
    }

    /// Steps 1 and 2 of the module docs (the network is assumed mean stable: `rho(B) < 1`).
    pub fn decide(&self, budget: &mut Budget) -> Result<Verdict, Stop> {
        if self.diagonal_bound_holds(budget)? {
            return Ok(Verdict::Stable {
                certificate: "diagonal bound rho(M) < 1",
            });
        }
        let Some(stein) = Stein::new(&self.b, budget)? else {
            return Ok(Verdict::Edge {
                lower: 1.0,
                upper: 1.0,
            });
        };
        let bracket = perron_bracket(self.n(), EDGE, budget, |v, budget| {
            self.apply_t(&stein, v, budget)
        })?;
        Ok(match bracket {
            Bracket::Below => Verdict::Stable {
                certificate: "exact: rho(T) < 1 (Stein equation by doubling)",
            },
            Bracket::AtLeast(lower) => Verdict::Unstable { lower },
            Bracket::Around(lower, upper) => Verdict::Edge { lower, upper },
        })
    }

    /// Step 3: the steady-state network MSD (linear) with the fourth-moment term (when this
    /// recursion has it) and without it, from one Stein operator; each `None` when the
    /// recursion has no non-negative fixed point (mean-square unstable, or `B` too close to
    /// the edge).
    pub fn steady_states(&self, budget: &mut Budget) -> Result<SteadyStates, Stop> {
        let none = SteadyStates {
            gaussian: None,
            second_order: None,
        };
        let Some(stein) = Stein::new(&self.b, budget)? else {
            return Ok(none);
        };
        let c = self.congruence(&DVector::from_column_slice(&self.noise), budget)?;
        // without the fourth-moment term T = 0: p = p0
        let p0 = stein.solve(c, budget)?.diagonal();
        let second_order = self.msd(&p0);
        let gaussian = if self.gamma.iter().all(|&g| g == 0.0) {
            second_order
        } else if let Some(p) = self.neumann(&stein, &p0, budget)? {
            self.msd(&p)
        } else {
            self.explicit(&stein, &p0, budget)?
                .and_then(|p| self.msd(&p))
        };
        Ok(SteadyStates {
            gaussian,
            second_order,
        })
    }

    /// [`steady_states`](Self::steady_states): the form this recursion was built for.
    pub fn steady_state_msd(&self, budget: &mut Budget) -> Result<Option<f64>, Stop> {
        Ok(self.steady_states(budget)?.gaussian)
    }

    /// `m sum(p) / N`, or `None` for an impossible `p = diag P`.
    fn msd(&self, p: &DVector<f64>) -> Option<f64> {
        if p.iter().any(|x| !x.is_finite() || *x < 0.0) {
            return None;
        }
        Some(self.dimension * p.sum() / self.n() as f64)
    }

    /// `p = sum_k T^k p0` while it converges fast (the fourth-moment coupling is usually a small
    /// perturbation), one Stein solve a term; `None` after [`NEUMANN_TERMS`] terms (or `N`, if fewer), when the explicit `T`
    /// (`N` solves) is cheaper.
    fn neumann(
        &self,
        stein: &Stein,
        p0: &DVector<f64>,
        budget: &mut Budget,
    ) -> Result<Option<DVector<f64>>, Stop> {
        let mut p = p0.clone();
        let mut term = p0.clone();
        for _ in 0..NEUMANN_TERMS.min(self.n()) {
            term = self.apply_t(stein, &term, budget)?;
            p += &term;
            if !p.iter().all(|x| x.is_finite()) {
                return Ok(None);
            }
            if term.lp_norm(1) <= 1e-15 * p.lp_norm(1) {
                return Ok(Some(p));
            }
        }
        Ok(None)
    }

    /// `p = (I - T)^{-1} p0` by LU on the explicit `T` (one Stein solve per column).
    fn explicit(
        &self,
        stein: &Stein,
        p0: &DVector<f64>,
        budget: &mut Budget,
    ) -> Result<Option<DVector<f64>>, Stop> {
        let n = self.n();
        let mut t = DMatrix::zeros(n, n);
        for j in 0..n {
            let mut e = DVector::zeros(n);
            e[j] = 1.0;
            t.set_column(j, &self.apply_t(stein, &e, budget)?);
        }
        budget.spend((n * n * n) as f64)?;
        Ok((DMatrix::identity(n, n) - t).lu().solve(p0))
    }

    /// `Lambda diag(d) Lambda^T`.
    fn congruence(&self, d: &DVector<f64>, budget: &mut Budget) -> Result<DMatrix<f64>, Stop> {
        let n = self.n();
        budget.spend(2.0 * (n * n * n) as f64)?;
        let scaled = DMatrix::from_fn(n, n, |i, k| self.lambda[(i, k)] * d[k]);
        Ok(scaled * self.lambda.transpose())
    }

    /// `T v = diag S(Lambda diag(gamma ∘ v) Lambda^T)`.
    fn apply_t(
        &self,
        stein: &Stein,
        v: &DVector<f64>,
        budget: &mut Budget,
    ) -> Result<DVector<f64>, Stop> {
        let d = DVector::from_fn(self.n(), |k, _| self.gamma[k] * v[k]);
        let q = self.congruence(&d, budget)?;
        Ok(stein.solve(q, budget)?.diagonal())
    }
}

/// `X = B X B^T + Q` by doubling: the squarings `B^(2^j)` are kept, so each solve costs two
/// products per level.
struct Stein {
    powers: Vec<DMatrix<f64>>,
}

impl Stein {
    /// `None` when `B^(2^64)` is still not small (or not finite).
    fn new(b: &DMatrix<f64>, budget: &mut Budget) -> Result<Option<Self>, Stop> {
        let cube = (b.nrows() as f64).powi(3);
        let mut powers = Vec::new();
        let mut a = b.clone();
        loop {
            let norm = a.norm_squared();
            if !norm.is_finite() {
                return Ok(None);
            }
            if norm <= TAIL {
                return Ok(Some(Self { powers }));
            }
            if powers.len() == MAX_DOUBLINGS {
                return Ok(None);
            }
            budget.spend(2.0 * cube)?;
            let next = &a * &a;
            powers.push(a);
            a = next;
        }
    }

    fn solve(&self, q: DMatrix<f64>, budget: &mut Budget) -> Result<DMatrix<f64>, Stop> {
        let cube = (q.nrows() as f64).powi(3);
        let mut x = q;
        for a in &self.powers {
            budget.spend(4.0 * cube)?;
            x += a * &x * a.transpose();
        }
        Ok(x)
    }
}

/// Where a power iteration left the Perron root of a non-negative operator.
enum Bracket {
    /// Certified below 1.
    Below,
    /// Certified at least this, which is at least 1.
    AtLeast(f64),
    /// Still around 1 when the bracket closed (within `edge`) or the steps ran out.
    Around(f64, f64),
}

/// Power iteration of `apply` (a non-negative operator on `R^n`) from the ones vector, with
/// the Collatz–Wielandt bracket of its spectral radius after each step: stops as soon as the
/// bracket excludes 1, closes within `edge` of it, or after [`MAX_POWER_STEPS`].
fn perron_bracket(
    n: usize,
    edge: f64,
    budget: &mut Budget,
    mut apply: impl FnMut(&DVector<f64>, &mut Budget) -> Result<DVector<f64>, Stop>,
) -> Result<Bracket, Stop> {
    let mut v = DVector::from_element(n, 1.0);
    let mut last = (0.0, f64::INFINITY);
    for _ in 0..MAX_POWER_STEPS {
        let w = apply(&v, budget)?;
        let (lower, upper) = collatz_wielandt(&v, &w);
        if upper < 1.0 {
            return Ok(Bracket::Below);
        }
        if lower >= 1.0 {
            return Ok(Bracket::AtLeast(lower));
        }
        if upper - lower <= edge * upper.max(1.0) {
            return Ok(Bracket::Around(lower, upper));
        }
        last = (lower, upper);
        v = normalized(w);
    }
    Ok(Bracket::Around(last.0, last.1))
}

/// `(min_i w_i / v_i, max_i w_i / v_i)` for `w = A v`, `A >= 0`, `v > 0`: the bracket of
/// `rho(A)` (Collatz–Wielandt).
fn collatz_wielandt(v: &DVector<f64>, w: &DVector<f64>) -> (f64, f64) {
    v.iter()
        .zip(w.iter())
        .fold((f64::INFINITY, 0.0), |(lo, hi), (v, w)| {
            let ratio = if *v > 0.0 {
                w / v
            } else if *w > 0.0 {
                f64::INFINITY
            } else {
                0.0
            };
            (lo.min(ratio), hi.max(ratio))
        })
}

/// `w / max(w)`, with zero entries lifted so the next bracket stays defined.
fn normalized(w: DVector<f64>) -> DVector<f64> {
    let top = w.amax();
    if top > 0.0 && top.is_finite() {
        w.map(|x| (x / top).max(f64::MIN_POSITIVE))
    } else {
        DVector::from_element(w.len(), 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;
    use approx::assert_relative_eq;

    fn unlimited() -> Budget<'static> {
        Budget::new(f64::INFINITY)
    }

    /// The fixed point, iterated: what this module replaces, as the reference.
    fn iterated(r: &Recursion, steps: usize) -> Option<f64> {
        let n = r.n();
        let mut p = DMatrix::zeros(n, n);
        let c = r
            .congruence(&DVector::from_column_slice(&r.noise), &mut unlimited())
            .unwrap();
        for _ in 0..steps {
            let d = DVector::from_fn(n, |k, _| r.gamma[k] * p[(k, k)]);
            p = &r.b * &p * r.b.transpose() + r.congruence(&d, &mut unlimited()).unwrap() + &c;
            if !p.trace().is_finite() || p.trace() > 1e12 {
                return None;
            }
        }
        Some(r.dimension * p.trace() / n as f64)
    }

    #[test]
    fn the_direct_steady_state_equals_the_iterated_one() {
        let s = Scenario::paper_fig3();
        for (mu, fourth) in [(0.3, true), (0.3, false), (1.0, true), (0.05, true)] {
            let r = Recursion::new(s.weights.matrix(), &s.data, &[mu; 7], fourth);
            let direct = r.steady_state_msd(&mut unlimited()).unwrap().unwrap();
            let reference = iterated(&r, 200_000).unwrap();
            assert_relative_eq!(direct, reference, max_relative = 1e-9);
        }
    }

    #[test]
    fn the_series_and_the_explicit_solve_agree() {
        let s = Scenario::paper_fig3();
        let t = crate::topology::Topology::random_geometric(60, 0.3, 3).unwrap();
        let w = crate::weights::CombinationWeights::new(
            &crate::weights::CombinationRule::Metropolis,
            &t,
        )
        .unwrap();
        let r = Recursion::new(w.matrix(), &s.data, &[0.9; 60], true);
        let b = &mut unlimited();
        let stein = Stein::new(&r.b, b).unwrap().unwrap();
        let c = r
            .congruence(&DVector::from_column_slice(&r.noise), b)
            .unwrap();
        let p0 = stein.solve(c, b).unwrap().diagonal();
        let series = r.neumann(&stein, &p0, b).unwrap().expect("converges");
        let direct = r.explicit(&stein, &p0, b).unwrap().expect("solves");
        assert_relative_eq!(series, direct, max_relative = 1e-12);
    }

    #[test]
    fn verdicts_match_the_iterated_recursion() {
        let s = Scenario::paper_fig3();
        let bound = 2.0 / (8.0 * 0.1);
        // one node far above its own bound: neighbours carry it, or not
        let mut seen = Vec::new();
        for mu1 in [0.5, 1.06, 1.1, 1.12, 1.14, 1.16, 1.18, 1.2, 2.0, 4.0].map(|x| x * bound) {
            let mut mu = vec![0.3; 7];
            mu[0] = mu1;
            let r = Recursion::new(s.weights.matrix(), &s.data, &mu, true);
            let verdict = r.decide(&mut unlimited()).unwrap();
            let reference = iterated(&r, 100_000);
            seen.push(match &verdict {
                Verdict::Stable { certificate } => *certificate,
                Verdict::Unstable { .. } => "unstable",
                Verdict::Edge { .. } => "edge",
            });
            match verdict {
                Verdict::Stable { .. } => assert!(reference.is_some(), "mu1 {mu1}"),
                Verdict::Unstable { lower } => {
                    assert!(lower >= 1.0);
                    assert!(reference.is_none(), "mu1 {mu1}: {reference:?}");
                }
                Verdict::Edge { .. } => panic!("mu1 {mu1}: {verdict:?}"),
            }
        }
        // every path was taken: the diagonal bound, the exact test either way
        for path in ["diagonal", "exact", "unstable"] {
            assert!(seen.iter().any(|s| s.contains(path)), "{path}: {seen:?}");
        }
        // the per-node bound is what the diagonal bound gives without cooperation
        let alone = DMatrix::identity(7, 7);
        let r = Recursion::new(&alone, &s.data, &[0.99 * bound; 7], true);
        assert!(r.diagonal_bound_holds(&mut unlimited()).unwrap());
        let r = Recursion::new(&alone, &s.data, &[1.01 * bound; 7], true);
        assert!(!r.diagonal_bound_holds(&mut unlimited()).unwrap());
        assert!(matches!(
            r.decide(&mut unlimited()).unwrap(),
            Verdict::Unstable { .. }
        ));
    }

    #[test]
    fn mu_5_on_node_1_is_unstable_and_tiny_steps_are_quick() {
        let s = Scenario::paper_fig3();
        let mut mu = vec![0.3; 7];
        mu[0] = 5.0;
        let r = Recursion::new(s.weights.matrix(), &s.data, &mu, true);
        assert!(matches!(
            r.decide(&mut unlimited()).unwrap(),
            Verdict::Unstable { .. }
        ));
        // rho(B) = 1 - 1e-7: 2^24 terms in 24 doublings
        let mut mu = vec![1e-6; 7];
        mu[0] = 5.0;
        let r = Recursion::new(s.weights.matrix(), &s.data, &mu, true);
        let mut b = unlimited();
        let v = r.decide(&mut b).unwrap();
        assert!(b.used() < 1e8, "{} flops for {v:?}", b.used());
    }

    #[test]
    fn a_budget_stops_the_work() {
        let t = crate::topology::Topology::random_geometric(60, 0.3, 3).unwrap();
        // heavy self weights (the paper's rule): the diagonal bound cannot carry node 1
        let w = crate::weights::CombinationWeights::new(
            &crate::weights::CombinationRule::ScaledMetropolis { alpha: 0.1 },
            &t,
        )
        .unwrap();
        let s = Scenario::paper_fig3();
        let mut mu = vec![0.01; 60];
        mu[0] = 5.0;
        let r = Recursion::new(w.matrix(), &s.data, &mu, true);
        assert!(!r.diagonal_bound_holds(&mut unlimited()).unwrap());
        assert!(r.decide(&mut unlimited()).is_ok());
        assert_eq!(
            r.decide(&mut Budget::new(1e6)),
            Err(Stop::Exhausted { limit: 1e6 })
        );
        let flag = AtomicBool::new(true);
        assert_eq!(
            r.decide(&mut Budget::new(f64::INFINITY).cancelled_by(&flag)),
            Err(Stop::Cancelled)
        );
    }
}
