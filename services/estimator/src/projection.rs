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

use crate::lanes::{ProjectionView, Real};
use crate::rng::{Domain, Stream};
use crate::scheme::kernel;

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
/// once per iteration and shared by all nodes: for one trial (`R = f64`) or, in the simulator,
/// for several trials in lockstep (`R = Lanes4`, each lane that trial's own `C(t)`).
#[derive(Debug, Clone)]
pub struct Projection<R: Real = f64> {
    /// The iteration `t` this is the projection of (the schemes beyond the paper read it:
    /// rotating coordinates, dither, batch boundaries).
    t: u64,
    /// Rows `r` and columns `m` of `C(t)` (for the single-bit schemes `r = 1`).
    rows: usize,
    m: usize,
    /// `C(t)` row-major (`r * m`): row `l` is contiguous; row 0 is `c(t)`.
    rows_major: Vec<R>,
    /// `K = C^T (C C^T)^-1`, column-major `m x r` (only for reduced-dim; empty otherwise).
    gain: Vec<R>,
    /// `||c||^2` of the first row.
    first_row_norm_sq: R,
    /// Reused every iteration (reduced-dim with `r > 1`): the Cholesky factor of `C C^T`, its
    /// inverted diagonal, the forward solutions, and how many leading rows factorized (in
    /// every lane).
    factor: Vec<R>,
    inv_diag: Vec<R>,
    forward: Vec<R>,
    factored_rows: usize,
}

/// The Cholesky factorization `C C^T = L L^T` of the row-major `r x m` matrix `c`, and the
/// forward solutions `y_j = L^-1 c_j` for every column `c_j`, into `factor` (`L`, row-major),
/// `inv_diag` (`1 / L_ii`) and `forward` (`y_j` at `j * r`). Returns how many leading rows
/// factorized: a pivot that is not numerically positive (in any lane) stops it.
///
/// The factor and the forward solutions of the leading `k` rows are those of `C`'s first `k`
/// rows alone, so one factorization serves every rank `k <= r` ([`back_substitute`]).
fn factorize<R: Real>(
    c: &[R],
    r: usize,
    m: usize,
    factor: &mut Vec<R>,
    inv_diag: &mut Vec<R>,
    forward: &mut Vec<R>,
) -> usize {
    let row = |i: usize| &c[i * m..(i + 1) * m];
    let zero = R::splat(0.0);
    factor.clear();
    factor.resize(r * r, zero);
    inv_diag.clear();
    inv_diag.resize(r, zero);
    forward.clear();
    forward.resize(r * m, zero);
    let dot = kernel::dot::<0, R>;
    let mut factored = r;
    'rows: for i in 0..r {
        for k in 0..=i {
            let mut sum = dot(row(i), row(k));
            for p in 0..k {
                sum = sum - factor[i * r + p] * factor[k * r + p];
            }
            if i == k {
                // not positive definite (or NaN): rows from here on are singular
                if !R::all(sum.gt(R::splat(1e-14) * dot(row(i), row(i)))) {
                    factored = i;
                    break 'rows;
                }
                factor[i * r + i] = sum.sqrt();
                inv_diag[i] = R::splat(1.0) / factor[i * r + i];
            } else {
                factor[i * r + k] = sum * inv_diag[k];
            }
        }
    }
    for j in 0..m {
        for i in 0..factored {
            let mut v = c[i * m + j];
            for p in 0..i {
                v = v - factor[i * r + p] * forward[j * r + p];
            }
            forward[j * r + i] = v * inv_diag[i];
        }
    }
    factored
}

/// `K = C_k^T (C_k C_k^T)^-1` (column-major `m x k`) for the first `k` rows of a matrix
/// factorized by [`factorize`] with `r >= k` rows: row `j` of `K` is `L_k^-T y_j[..k]`.
fn back_substitute<R: Real>(
    factor: &[R],
    inv_diag: &[R],
    forward: &[R],
    r: usize,
    k: usize,
    m: usize,
    gain: &mut [R],
) {
    let mut x = vec![R::splat(0.0); k];
    for j in 0..m {
        x.copy_from_slice(&forward[j * r..j * r + k]);
        for i in (0..k).rev() {
            let mut v = x[i];
            for p in i + 1..k {
                v = v - factor[p * r + i] * x[p];
            }
            x[i] = v * inv_diag[i];
        }
        for (i, xi) in x.iter().enumerate() {
            gain[i * m + j] = *xi;
        }
    }
}

/// `K` of one trial's `C` (row-major `rows x m`) when it could not be had from a shared
/// factorization: its own Cholesky when that works, else the pseudo-inverse (`C` has full row
/// rank with probability one; for a numerically singular draw the pseudo-inverse is the
/// minimum-disturbance solution on the row space that `C` does span).
fn single_gain(c: &[f64], rows: usize, m: usize) -> Vec<f64> {
    let (mut factor, mut inv_diag, mut forward) = (Vec::new(), Vec::new(), Vec::new());
    let mut gain = vec![0.0; m * rows];
    if factorize(c, rows, m, &mut factor, &mut inv_diag, &mut forward) == rows {
        back_substitute(&factor, &inv_diag, &forward, rows, rows, m, &mut gain);
    } else if let Ok(pinv) = DMatrix::from_row_slice(rows, m, c).pseudo_inverse(1e-12) {
        gain.copy_from_slice(pinv.as_slice());
    }
    gain
}

impl<R: Real> Projection<R> {
    /// An empty projection for schemes that use none.
    pub fn none() -> Self {
        Self {
            t: 0,
            rows: 0,
            m: 0,
            rows_major: Vec::new(),
            gain: Vec::new(),
            first_row_norm_sq: R::splat(0.0),
            factor: Vec::new(),
            inv_diag: Vec::new(),
            forward: Vec::new(),
            factored_rows: 0,
        }
    }

    /// Builds the projection of one iteration from the standard normals `g` (row-major, at
    /// least `rows * m` values), scaled by `std`, into the existing buffers (no allocation when
    /// the shape is unchanged: this runs once per scheme and iteration). `with_gain` also
    /// computes the NLMS gain `C^T (C C^T)^-1`, by a Cholesky factorization of the Gram matrix:
    /// the matrices are at most `m x m`, where plain loops beat general dense routines.
    pub fn refill(&mut self, g: &[R], rows: usize, m: usize, std: f64, with_gain: bool) {
        self.rows = rows;
        self.m = m;
        let std = R::splat(std);
        self.rows_major.clear();
        self.rows_major
            .extend(g[..rows * m].iter().map(|&x| std * x));
        self.first_row_norm_sq = kernel::dot::<0, R>(self.first_row(), self.first_row());
        if !with_gain {
            self.gain.clear();
            return;
        }
        self.factored_rows = if rows > 1 {
            factorize(
                &self.rows_major,
                rows,
                m,
                &mut self.factor,
                &mut self.inv_diag,
                &mut self.forward,
            )
        } else {
            0
        };
        self.fill_gain(None);
    }

    /// This projection for the first `rows` rows of `master` (same `G(t)` and std), reusing
    /// its factorization: the same numbers as [`refill`](Self::refill) with those rows, without
    /// factorizing again. `master` must have been refilled with its gain.
    pub fn derive(&mut self, master: &Self, rows: usize) {
        let m = master.m;
        self.rows = rows;
        self.m = m;
        self.rows_major.clear();
        self.rows_major
            .extend_from_slice(&master.rows_major[..rows * m]);
        self.first_row_norm_sq = master.first_row_norm_sq;
        self.fill_gain(Some(master));
    }

    /// `K = C^T (C C^T)^-1` from the factorization of `source` (`self` when `None`).
    fn fill_gain(&mut self, source: Option<&Self>) {
        let (rows, m) = (self.rows, self.m);
        let mut gain = std::mem::take(&mut self.gain);
        gain.clear();
        gain.resize(m * rows, R::splat(0.0));
        if rows == 1 {
            // K = c / ||c||^2
            for (kj, cj) in gain.iter_mut().zip(&self.rows_major) {
                *kj = *cj / self.first_row_norm_sq;
            }
        } else {
            let src = source.unwrap_or(self);
            if rows <= src.factored_rows {
                back_substitute(
                    &src.factor,
                    &src.inv_diag,
                    &src.forward,
                    src.rows,
                    rows,
                    m,
                    &mut gain,
                );
            } else {
                // some trial's leading rows are singular: every lane on its own
                for b in 0..R::LANES {
                    let c: Vec<f64> = self.rows_major.iter().map(|x| x.lane(b)).collect();
                    for (k, v) in gain.iter_mut().zip(single_gain(&c, rows, m)) {
                        k.set_lane(b, v);
                    }
                }
            }
        }
        self.gain = gain;
    }

    /// Sets the iteration this projection belongs to.
    #[inline(always)]
    pub fn set_iteration(&mut self, t: u64) {
        self.t = t;
    }

    /// The iteration this projection belongs to.
    #[inline(always)]
    pub fn iteration(&self) -> u64 {
        self.t
    }

    /// What the kernels read of this projection.
    #[inline(always)]
    pub fn view(&self) -> ProjectionView<'_, R> {
        ProjectionView {
            t: self.t,
            rows: &self.rows_major,
            gain: &self.gain,
            first_row_norm_sq: self.first_row_norm_sq,
            m: self.m,
        }
    }

    /// The first row `c(t)`, contiguous.
    #[inline(always)]
    pub fn first_row(&self) -> &[R] {
        &self.rows_major[..self.m]
    }

    /// Row `l` of `C(t)`, contiguous.
    #[inline(always)]
    pub fn row(&self, l: usize) -> &[R] {
        &self.rows_major[l * self.m..(l + 1) * self.m]
    }
}

impl Projection<f64> {
    /// [`refill`](Self::refill) into a new projection.
    pub fn from_standard(g: &[f64], rows: usize, m: usize, std: f64, with_gain: bool) -> Self {
        let mut p = Self::none();
        p.refill(g, rows, m, std, with_gain);
        p
    }

    /// `C(t)` as a matrix (`r x m`).
    pub fn matrix(&self) -> DMatrix<f64> {
        DMatrix::from_row_slice(self.rows, self.m, &self.rows_major)
    }

    /// The gain `K` as an `m x r` matrix.
    pub fn gain_matrix(&self) -> DMatrix<f64> {
        DMatrix::from_column_slice(self.m, self.gain.len() / self.m.max(1), &self.gain)
    }

    /// `||c(t)||^2`.
    pub fn first_row_norm_sq(&self) -> f64 {
        self.first_row_norm_sq
    }

    /// The single-bit projection vector `c(t)` (row 0 of `C(t)`).
    pub fn vector(&self) -> DVector<f64> {
        DVector::from_column_slice(self.first_row())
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

    /// The derivation documented in `rng` and here, implemented from scratch (ChaCha8 block
    /// function with the original 64-bit counter / 64-bit nonce layout, then AS 241), gives
    /// exactly `C(5000)`: another implementation following the docs reproduces the projections.
    #[test]
    fn documented_derivation_reproduces_c_5000() {
        fn chacha8_block(key: &[u8; 32], counter: u64, nonce: u64) -> [u32; 16] {
            let mut st = [0u32; 16];
            st[..4].copy_from_slice(&[0x6170_7865, 0x3320_646e, 0x7962_2d32, 0x6b20_6574]);
            for i in 0..8 {
                st[4 + i] = u32::from_le_bytes(key[4 * i..4 * i + 4].try_into().unwrap());
            }
            st[12] = counter as u32;
            st[13] = (counter >> 32) as u32;
            st[14] = nonce as u32;
            st[15] = (nonce >> 32) as u32;
            let mut x = st;
            let qr = |x: &mut [u32; 16], a: usize, b: usize, c: usize, d: usize| {
                x[a] = x[a].wrapping_add(x[b]);
                x[d] = (x[d] ^ x[a]).rotate_left(16);
                x[c] = x[c].wrapping_add(x[d]);
                x[b] = (x[b] ^ x[c]).rotate_left(12);
                x[a] = x[a].wrapping_add(x[b]);
                x[d] = (x[d] ^ x[a]).rotate_left(8);
                x[c] = x[c].wrapping_add(x[d]);
                x[b] = (x[b] ^ x[c]).rotate_left(7);
            };
            for _ in 0..4 {
                qr(&mut x, 0, 4, 8, 12);
                qr(&mut x, 1, 5, 9, 13);
                qr(&mut x, 2, 6, 10, 14);
                qr(&mut x, 3, 7, 11, 15);
                qr(&mut x, 0, 5, 10, 15);
                qr(&mut x, 1, 6, 11, 12);
                qr(&mut x, 2, 7, 8, 13);
                qr(&mut x, 3, 4, 9, 14);
            }
            std::array::from_fn(|i| x[i].wrapping_add(st[i]))
        }
        let (seed, t, rows, m, std) = (3u64, 5000u64, 2usize, 6usize, 0.5);
        let mut key = [0u8; 32];
        key[..8].copy_from_slice(&seed.to_le_bytes());
        key[8..16].copy_from_slice(&3u64.to_le_bytes()); // domain 3: projections
        let words = chacha8_block(&key, 0, t); // one block: 8 u64
        let words2 = chacha8_block(&key, 1, t);
        let all: Vec<u32> = words.iter().chain(&words2).copied().collect();
        let expected: Vec<f64> = (0..rows * m)
            .map(|i| {
                let x = u64::from(all[2 * i]) | (u64::from(all[2 * i + 1]) << 32);
                std * crate::rng::std_normal_quantile(
                    ((x >> 11) as f64 + 0.5) / (1u64 << 53) as f64,
                )
            })
            .collect();
        let c = ProjectionSource::new(seed).matrix(t, rows, m, std);
        for i in 0..rows {
            for j in 0..m {
                assert_eq!(c[(i, j)], expected[i * m + j], "C(5000)[{i}][{j}]");
            }
        }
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
        assert!(p.gain_matrix().iter().all(|x| x.is_finite()));
        // C K C = C (K is a generalized inverse)
        let c = p.matrix();
        let ckc = &c * p.gain_matrix() * &c;
        assert_relative_eq!(ckc, c, epsilon = 1e-10);
    }

    #[test]
    fn derived_projections_equal_refilled_ones() {
        let src = ProjectionSource::new(8);
        let mut g = Vec::new();
        src.fill_standard(4, 6, 6, &mut g);
        let mut master = Projection::none();
        master.refill(&g, 6, 6, 0.5, true);
        for rows in 1..=6 {
            let mut derived = Projection::none();
            derived.derive(&master, rows);
            let direct = Projection::from_standard(&g, rows, 6, 0.5, true);
            assert_eq!(derived.gain, direct.gain, "rows {rows}");
            assert_eq!(derived.rows_major, direct.rows_major);
            assert_eq!(derived.first_row_norm_sq, direct.first_row_norm_sq);
        }
        // a master whose third row repeats the first: ranks up to 2 factorize, 3.. fall back
        let mut h = g.clone();
        h.copy_within(0..6, 12);
        master.refill(&h, 6, 6, 0.5, true);
        for rows in 1..=6 {
            let mut derived = Projection::none();
            derived.derive(&master, rows);
            let direct = Projection::from_standard(&h, rows, 6, 0.5, true);
            assert_eq!(derived.gain, direct.gain, "singular, rows {rows}");
        }
    }

    #[test]
    fn gain_is_right_inverse() {
        let src = ProjectionSource::new(5);
        let mut g = Vec::new();
        src.fill_standard(3, 4, 6, &mut g);
        let p = Projection::from_standard(&g, 4, 6, 0.5, true);
        let id = p.matrix() * p.gain_matrix();
        assert_relative_eq!(id, DMatrix::identity(4, 4), epsilon = 1e-10);
        let v = p.vector();
        assert_relative_eq!(p.first_row_norm_sq(), v.norm_squared());
        let x = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        assert_relative_eq!(p.first_row_dot(&x), v.dot(&DVector::from_row_slice(&x)));
    }
}
