//! Synchronized random projections `C(t)` and `c(t)`.
//!
//! The projections are never sent: every node derives them from the network seed and the
//! iteration index, so all nodes use the same `C(t)` at iteration `t` (as in the paper).
//!
//! Derivation (see [`crate::rng`] for the stream itself): `G(t)` is filled **row-major** with
//! standard normals from stream `t` of domain [`Domain::Projection`](crate::rng::Domain) under the
//! network seed, starting at its first word. The `r x m` reduced-dimension matrix is
//! `C(t) = std * (first r rows of G(t))`; the single-bit vector is `c(t) = std * (row 0 of G(t))`.
//! So `c(t)` is the first row of every `C(t)` for the same std, and `C(t)` for rank `r` is the top
//! of `C(t)` for rank `r + 1`. Asking for `t = 5000` first gives the same matrix as walking there.

use nalgebra::{DMatrix, DVector};

use crate::rng::{Domain, Stream};

/// Source of the standard-normal matrices `G(t)` for one network seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProjectionSource {
    seed: u64,
}

impl ProjectionSource {
    pub fn new(seed: u64) -> Self {
        Self { seed }
    }

    /// The first `rows` rows of `G(t)` (row-major `rows x m` standard normals), into `out`.
    pub fn fill_standard(&self, t: u64, rows: usize, m: usize, out: &mut Vec<f64>) {
        out.resize(rows * m, 0.0);
        Stream::new(self.seed, Domain::Projection, t).fill_normals(out, 1.0);
    }

    /// `C(t) = std * G(t)[..rows]` as an `rows x m` matrix.
    pub fn matrix(&self, t: u64, rows: usize, m: usize, std: f64) -> DMatrix<f64> {
        let mut g = Vec::new();
        self.fill_standard(t, rows, m, &mut g);
        DMatrix::from_row_slice(rows, m, &g) * std
    }
}

/// Everything the encoders and decoders need about the projection of one iteration, computed
/// once per iteration and shared by all nodes.
#[derive(Debug, Clone)]
pub struct Projection {
    /// Rows `r` and columns `m` of `C(t)` (for the single-bit schemes `r = 1`).
    rows: usize,
    m: usize,
    /// `K = C^T (C C^T)^-1`, `m x r` (only for reduced-dim; empty otherwise).
    pub gain: DMatrix<f64>,
    /// `||c||^2` of the first row.
    pub first_row_norm_sq: f64,
    /// `C(t)` row-major (`r * m`): row `l` is contiguous; row 0 is `c(t)`.
    rows_major: Vec<f64>,
    /// Work buffer for the gain (reused every iteration): the Cholesky factor of `C C^T`,
    /// its inverted diagonal and one solution vector.
    gram: Vec<f64>,
}

/// Writes `K = C^T (C C^T)^-1` (column-major `m x r`) for the row-major `r x m` matrix `c`.
/// Returns `false` (and leaves `gain` unspecified) if `C C^T` is not numerically positive
/// definite.
fn cholesky_gain(c: &[f64], r: usize, m: usize, work: &mut Vec<f64>, gain: &mut [f64]) -> bool {
    let row = |i: usize| &c[i * m..(i + 1) * m];
    // work = [L (r x r, row-major lower triangle) | 1 / diag(L) (r) | x (r)]
    work.clear();
    work.resize(r * r + 2 * r, 0.0);
    let (l, rest) = work.split_at_mut(r * r);
    let (inv_diag, x) = rest.split_at_mut(r);
    // Gram matrix G = C C^T and its Cholesky factor G = L L^T.
    for i in 0..r {
        for k in 0..=i {
            let mut sum = crate::scheme::dot(row(i), row(k));
            for p in 0..k {
                sum -= l[i * r + p] * l[k * r + p];
            }
            if i == k {
                // not positive definite (or NaN): let the caller fall back
                let positive = sum > 1e-14 * crate::scheme::dot(row(i), row(i));
                if !positive {
                    return false;
                }
                l[i * r + i] = sum.sqrt();
                inv_diag[i] = 1.0 / l[i * r + i];
            } else {
                l[i * r + k] = sum * inv_diag[k];
            }
        }
    }
    // Row j of K solves G x = c_j (the j-th column of C): forward then back substitution.
    for j in 0..m {
        for i in 0..r {
            let mut v = c[i * m + j];
            for p in 0..i {
                v -= l[i * r + p] * x[p];
            }
            x[i] = v * inv_diag[i];
        }
        for i in (0..r).rev() {
            let mut v = x[i];
            for p in i + 1..r {
                v -= l[p * r + i] * x[p];
            }
            x[i] = v * inv_diag[i];
        }
        for (i, xi) in x.iter().enumerate() {
            gain[i * m + j] = *xi;
        }
    }
    true
}

impl Projection {
    /// An empty projection for schemes that use none.
    pub fn none() -> Self {
        Self {
            rows: 0,
            m: 0,
            gain: DMatrix::zeros(0, 0),
            first_row_norm_sq: 0.0,
            rows_major: Vec::new(),
            gram: Vec::new(),
        }
    }

    /// Builds the projection of one iteration from the standard normals `g` (row-major, at least
    /// `rows * m` values), scaled by `std`. `with_gain` also computes `C^T (C C^T)^-1`.
    pub fn from_standard(g: &[f64], rows: usize, m: usize, std: f64, with_gain: bool) -> Self {
        let mut p = Self::none();
        p.refill(g, rows, m, std, with_gain);
        p
    }

    /// [`from_standard`](Self::from_standard) into existing buffers (no allocation when the
    /// shape is unchanged: this runs once per scheme and iteration).
    pub fn refill(&mut self, g: &[f64], rows: usize, m: usize, std: f64, with_gain: bool) {
        self.rows = rows;
        self.m = m;
        self.rows_major.clear();
        self.rows_major
            .extend(g[..rows * m].iter().map(|x| std * x));
        self.first_row_norm_sq = crate::scheme::dot(self.first_row(), self.first_row());
        if !with_gain {
            return;
        }
        if rows == 1 {
            // K = c / ||c||^2
            if self.gain.shape() != (m, 1) {
                self.gain = DMatrix::zeros(m, 1);
            }
            for j in 0..m {
                self.gain[(j, 0)] = self.rows_major[j] / self.first_row_norm_sq;
            }
            return;
        }
        if self.gain.shape() != (m, rows) {
            self.gain = DMatrix::zeros(m, rows);
        }
        // K = C^T (C C^T)^-1: Cholesky factor L of the r x r Gram matrix, then for every
        // column c_j of C solve L L^T x = c_j, which is row j of K. The matrices are at most
        // m x m, so plain loops over reused buffers beat general dense routines by far here
        // (this runs once per scheme and iteration).
        if !cholesky_gain(
            &self.rows_major,
            rows,
            m,
            &mut self.gram,
            self.gain.as_mut_slice(),
        ) {
            // C has full row rank with probability one (i.i.d. Gaussian entries, rows <= m).
            // A numerically singular draw falls back to the pseudo-inverse: the
            // minimum-disturbance solution on the row space that C does span.
            self.gain = self
                .matrix()
                .pseudo_inverse(1e-12)
                .unwrap_or_else(|_| DMatrix::zeros(m, rows));
        }
    }

    /// What the kernels read of this projection.
    #[inline(always)]
    pub fn view(&self) -> crate::lanes::ProjectionView<'_, f64> {
        crate::lanes::ProjectionView {
            rows: &self.rows_major,
            gain: self.gain.as_slice(),
            first_row_norm_sq: self.first_row_norm_sq,
            m: self.m,
        }
    }

    /// `C(t)` as a matrix (`r x m`).
    pub fn matrix(&self) -> DMatrix<f64> {
        DMatrix::from_row_slice(self.rows, self.m, &self.rows_major)
    }

    /// The single-bit projection vector `c(t)` (row 0 of `C(t)`).
    pub fn vector(&self) -> DVector<f64> {
        DVector::from_column_slice(self.first_row())
    }

    /// The first row `c(t)`, contiguous.
    #[inline(always)]
    pub fn first_row(&self) -> &[f64] {
        &self.rows_major[..self.m]
    }

    /// Row `l` of `C(t)`, contiguous.
    #[inline(always)]
    pub fn row(&self, l: usize) -> &[f64] {
        &self.rows_major[l * self.m..(l + 1) * self.m]
    }

    /// `c(t)^T x` with the first row.
    pub fn first_row_dot(&self, x: &[f64]) -> f64 {
        crate::scheme::dot(self.first_row(), x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn random_access_equals_sequential() {
        let src = ProjectionSource::new(99);
        let walked: Vec<DMatrix<f64>> = (1..=50).map(|t| src.matrix(t, 3, 6, 0.5)).collect();
        let src2 = ProjectionSource::new(99);
        assert_eq!(src2.matrix(37, 3, 6, 0.5), walked[36]);
        assert_eq!(src2.matrix(5, 3, 6, 0.5), walked[4]);
    }

    #[test]
    fn lower_rank_is_top_of_higher_rank() {
        let src = ProjectionSource::new(5);
        let c2 = src.matrix(8, 2, 6, 0.5);
        let c4 = src.matrix(8, 4, 6, 0.5);
        assert_eq!(c2, c4.rows(0, 2).into_owned());
    }

    #[test]
    fn singular_draw_falls_back_to_the_pseudo_inverse() {
        // two equal rows: C C^T is singular, the Cholesky path refuses it
        let row = [0.3, -1.0, 0.7, 0.2];
        let g: Vec<f64> = row.iter().chain(&row).copied().collect();
        let p = Projection::from_standard(&g, 2, 4, 1.0, true);
        assert!(p.gain.iter().all(|x| x.is_finite()));
        // C K C = C (K is a generalized inverse)
        let c = p.matrix();
        let ckc = &c * &p.gain * &c;
        assert_relative_eq!(ckc, c, epsilon = 1e-10);
    }

    #[test]
    fn gain_is_right_inverse() {
        let src = ProjectionSource::new(5);
        let mut g = Vec::new();
        src.fill_standard(3, 4, 6, &mut g);
        let p = Projection::from_standard(&g, 4, 6, 0.5, true);
        let id = p.matrix() * &p.gain;
        assert_relative_eq!(id, DMatrix::identity(4, 4), epsilon = 1e-10);
        let v = p.vector();
        assert_relative_eq!(p.first_row_norm_sq, v.norm_squared());
        let x = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        assert_relative_eq!(p.first_row_dot(&x), v.dot(&DVector::from_row_slice(&x)));
    }
}
