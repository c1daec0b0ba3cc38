//! The exchange schemes of DESIGN §1 as encoder/decoder pairs.
//!
//! An [`Encoder`] turns a node's intermediate estimate `phi_k` into a [`Payload`] (what goes on
//! the wire); a [`Decoder`] at a neighbour updates its replica `a_k` of `phi_k` from that payload.
//! The combination step ([`combine`]) then mixes `phi_i` with the replicas. All of it is pure
//! and deterministic: the only randomness is the shared [`Projection`] of the iteration.
//!
//! | scheme | payload | decoder |
//! |---|---|---|
//! | `no-cooperation` | nothing | none (`w_i = phi_i`) |
//! | `full` | `phi_k` | `a_k = phi_k` |
//! | `reduced-dim` (r) | `z = C phi_k` | NLMS `a += sigma C^T (C C^T)^-1 (z - C a)` |
//! | `single-bit-sign` | `sign(c^T (phi_k - a_k))` | sign-LMS `a += sigma sign c` (sender keeps the same replica) |
//! | `single-bit-projection` | `sign(c^T phi_k)` | project unit `a` onto the half-sphere, renormalize |
//!
//! `sign(0)` is `+1`, as in the paper. `sigma` is always the *sender's* reconstruction step
//! size `sigma_k`, so all neighbours of `k` keep identical replicas.

use std::fmt;

use crate::error::{ConfigError, DecodeError};
use crate::frontier;
use crate::projection::Projection;

/// Bits of one transmitted real number (`f64`).
pub const BITS_PER_REAL: u64 = 64;

/// Which exchange scheme a network runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SchemeKind {
    NoCooperation,
    Full,
    ReducedDim {
        r: usize,
    },
    SingleBitSign,
    SingleBitProjection,
    /// Adaptive delta modulation of one coordinate per iteration ([`crate::frontier`]).
    AdaptiveSingleBit,
    /// `bits` per coordinate, dithered, of `phi_k - a_k`.
    QuantizedDifferential {
        bits: usize,
    },
    /// `coords` of the `m` coordinates of `phi_k` per iteration, rotating.
    PartialDiffusion {
        coords: usize,
    },
    /// `adaptive-single-bit`, its bits sent `batch` at a time.
    BatchedSingleBit {
        batch: usize,
    },
}

/// The compression level of a scheme, by the name of its parameter (scenario files, the
/// control API): `r` of `reduced-dim`, `bits` of `quantized-differential`, `coords` of
/// `partial-diffusion`, `batch` of `batched-single-bit`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SchemeLevel {
    pub r: Option<usize>,
    pub bits: Option<usize>,
    pub coords: Option<usize>,
    pub batch: Option<usize>,
}

impl SchemeLevel {
    /// The level of `kind` (the one parameter it takes, if any).
    pub fn of(kind: SchemeKind) -> Self {
        let mut level = Self::default();
        match kind {
            SchemeKind::ReducedDim { r } => level.r = Some(r),
            SchemeKind::QuantizedDifferential { bits } => level.bits = Some(bits),
            SchemeKind::PartialDiffusion { coords } => level.coords = Some(coords),
            SchemeKind::BatchedSingleBit { batch } => level.batch = Some(batch),
            _ => {}
        }
        level
    }
}

impl SchemeKind {
    /// The scheme's name without parameters (`reduced-dim`).
    pub fn name(self) -> &'static str {
        match self {
            Self::NoCooperation => "no-cooperation",
            Self::Full => "full",
            Self::ReducedDim { .. } => "reduced-dim",
            Self::SingleBitSign => "single-bit-sign",
            Self::SingleBitProjection => "single-bit-projection",
            Self::AdaptiveSingleBit => "adaptive-single-bit",
            Self::QuantizedDifferential { .. } => "quantized-differential",
            Self::PartialDiffusion { .. } => "partial-diffusion",
            Self::BatchedSingleBit { .. } => "batched-single-bit",
        }
    }

    /// Every scheme name.
    pub const NAMES: [&'static str; 9] = [
        "no-cooperation",
        "full",
        "reduced-dim",
        "single-bit-sign",
        "single-bit-projection",
        "adaptive-single-bit",
        "quantized-differential",
        "partial-diffusion",
        "batched-single-bit",
    ];

    /// Parses a scheme name; `r` is required for (and only used by) `reduced-dim`.
    pub fn parse(name: &str, r: Option<usize>) -> Result<Self, ConfigError> {
        Self::parse_level(
            name,
            SchemeLevel {
                r,
                ..SchemeLevel::default()
            },
        )
    }

    /// Parses a scheme name with its level: the scheme's own parameter is required, any other
    /// is an error (a `bits` given to `reduced-dim` is a mistake, not something to ignore).
    pub fn parse_level(name: &str, level: SchemeLevel) -> Result<Self, ConfigError> {
        let need = |value: Option<usize>, key: &str| {
            value.ok_or_else(|| {
                ConfigError::out_of_range(format!("{name} {key}"), "given", "nothing")
            })
        };
        let kind = match name {
            "no-cooperation" => Self::NoCooperation,
            "full" => Self::Full,
            "reduced-dim" => Self::ReducedDim {
                r: need(level.r, "r")?,
            },
            "single-bit-sign" => Self::SingleBitSign,
            "single-bit-projection" => Self::SingleBitProjection,
            "adaptive-single-bit" => Self::AdaptiveSingleBit,
            "quantized-differential" => Self::QuantizedDifferential {
                bits: need(level.bits, "bits")?,
            },
            "partial-diffusion" => Self::PartialDiffusion {
                coords: need(level.coords, "coords")?,
            },
            "batched-single-bit" => Self::BatchedSingleBit {
                batch: need(level.batch, "batch")?,
            },
            other => return Err(ConfigError::UnknownScheme(other.to_string())),
        };
        let own = SchemeLevel::of(kind);
        for (key, given, wanted, expected) in [
            ("r", level.r, own.r, "absent (only reduced-dim takes r)"),
            (
                "bits",
                level.bits,
                own.bits,
                "absent (only quantized-differential takes bits)",
            ),
            (
                "coords",
                level.coords,
                own.coords,
                "absent (only partial-diffusion takes coords)",
            ),
            (
                "batch",
                level.batch,
                own.batch,
                "absent (only batched-single-bit takes batch)",
            ),
        ] {
            if let (Some(v), None) = (given, wanted) {
                return Err(ConfigError::out_of_range(
                    format!("{key} of scheme {name}"),
                    expected,
                    v,
                ));
            }
        }
        Ok(kind)
    }

    /// Checks the level against the dimension `m`: `r` and `coords` in `1..=m`, `bits` in
    /// `2..=16`, `batch` in `1..=1024`.
    pub fn check(self, m: usize) -> Result<(), ConfigError> {
        use crate::frontier::{MAX_BATCH, MAX_QUANT_BITS, MIN_QUANT_BITS};
        const _: () = assert!(MIN_QUANT_BITS == 2 && MAX_QUANT_BITS == 16 && MAX_BATCH == 1024);
        match self {
            Self::ReducedDim { r } if !(1..=m).contains(&r) => {
                Err(ConfigError::RankOutOfRange { r, m })
            }
            Self::PartialDiffusion { coords } if !(1..=m).contains(&coords) => {
                Err(ConfigError::out_of_range(
                    "partial-diffusion coords",
                    "in 1..=m (the dimension)",
                    coords,
                ))
            }
            Self::QuantizedDifferential { bits }
                if !(MIN_QUANT_BITS..=MAX_QUANT_BITS).contains(&bits) =>
            {
                Err(ConfigError::out_of_range(
                    "quantized-differential bits",
                    "in 2..=16",
                    bits,
                ))
            }
            Self::BatchedSingleBit { batch } if !(1..=MAX_BATCH).contains(&batch) => Err(
                ConfigError::out_of_range("batched-single-bit batch", "in 1..=1024", batch),
            ),
            _ => Ok(()),
        }
    }

    /// Numbers in a replica's state ([`Decoder::state`]): `a` (`m`), plus a step per
    /// coordinate for the adaptive schemes, plus the last bit per coordinate for the
    /// delta-modulation ones.
    pub fn state_len(self, m: usize) -> usize {
        match self {
            Self::AdaptiveSingleBit | Self::BatchedSingleBit { .. } => 3 * m,
            Self::QuantizedDifferential { .. } => 2 * m,
            _ => m,
        }
    }

    /// Whether the sender keeps its own copy of the receivers' state (its encoder depends on it).
    pub fn sender_keeps_replica(self) -> bool {
        matches!(
            self,
            Self::SingleBitSign
                | Self::AdaptiveSingleBit
                | Self::QuantizedDifferential { .. }
                | Self::BatchedSingleBit { .. }
        )
    }

    /// Information bits a node sends per iteration (payload, not wire framing; for
    /// `batched-single-bit` the average: `B` bits every `B` iterations).
    pub fn payload_bits(self, m: usize) -> u64 {
        match self {
            Self::NoCooperation => 0,
            Self::Full => m as u64 * BITS_PER_REAL,
            Self::ReducedDim { r } => r as u64 * BITS_PER_REAL,
            Self::PartialDiffusion { coords } => coords as u64 * BITS_PER_REAL,
            Self::QuantizedDifferential { bits } => (m * bits) as u64,
            Self::SingleBitSign
            | Self::SingleBitProjection
            | Self::AdaptiveSingleBit
            | Self::BatchedSingleBit { .. } => 1,
        }
    }

    /// Messages a node sends per iteration carrying a payload (`1/B` when batched).
    pub fn messages_per_iteration(self) -> f64 {
        match self {
            Self::NoCooperation => 0.0,
            Self::BatchedSingleBit { batch } => 1.0 / batch as f64,
            _ => 1.0,
        }
    }

    /// `(sigma, projection_std)` when a scenario or a change does not give them: the paper's
    /// for its schemes (0.5 / 0.5 for reduced-dim, 0.01 / 0.1 for the single-bit ones). For
    /// the adaptive schemes `sigma` is only the initial step, and it starts at 1, the scale of
    /// the entries of `w_o ~ N(0, I)`: a step that starts too small ramps up ×1.5 per iteration
    /// of its coordinate (slope overload, the first tens of iterations lost), one too large
    /// halves at each overshoot (measured, iterations to `full`'s steady state + 1 dB: 150
    /// from 1 against 210 from 0.01 on `frontier`, 199 against 411 on `frontier-rgg`; the
    /// docs/frontier.md). Their projection std is unused.
    pub fn default_reconstruction(self) -> (f64, f64) {
        match self {
            Self::ReducedDim { .. } => (0.5, 0.5),
            Self::SingleBitSign | Self::SingleBitProjection => (0.01, 0.1),
            Self::NoCooperation
            | Self::Full
            | Self::PartialDiffusion { .. }
            | Self::AdaptiveSingleBit
            | Self::QuantizedDifferential { .. }
            | Self::BatchedSingleBit { .. } => (1.0, 1.0),
        }
    }

    /// Whether a node of this scheme sends an update at its iteration `t`:
    /// `batched-single-bit` only at the multiples of `B` (it holds its bits in between, and
    /// nothing goes on the wire), every other scheme at every iteration (`no-cooperation` a
    /// heartbeat).
    pub fn sends_at(self, t: u64) -> bool {
        t.is_multiple_of(self.send_period())
    }

    /// Iterations from one update on the wire to the next: `B` for `batched-single-bit`, 1
    /// for every other scheme.
    pub fn send_period(self) -> u64 {
        match self {
            Self::BatchedSingleBit { batch } => batch.max(1) as u64,
            _ => 1,
        }
    }

    /// Whether a node of this scheme skips iterations on the wire (`batched-single-bit` with
    /// `B > 1`): its neighbours cannot take silence for absence.
    pub fn holds_updates(self) -> bool {
        self.send_period() > 1
    }

    /// How many of the iterations `from..=to` a node of this scheme sends an update at
    /// ([`sends_at`](Self::sends_at)); 0 for an empty range. A receiver that skipped those
    /// iterations lost that many updates.
    pub fn sends_in(self, from: u64, to: u64) -> u64 {
        if to < from {
            return 0;
        }
        match self {
            Self::BatchedSingleBit { batch } => {
                let b = batch.max(1) as u64;
                to / b - from.saturating_sub(1) / b
            }
            _ => to - from + 1,
        }
    }

    /// Rows of the projection the scheme needs each iteration (0: none).
    pub fn projection_rows(self) -> usize {
        match self {
            Self::ReducedDim { r } => r,
            Self::SingleBitSign | Self::SingleBitProjection => 1,
            _ => 0,
        }
    }

    /// Whether neighbours exchange anything at all.
    pub fn cooperates(self) -> bool {
        self != Self::NoCooperation
    }

    /// Initial replica of a neighbour's `phi`: the first basis vector for the projection
    /// scheme (its replicas are unit vectors), zero otherwise.
    pub fn initial_replica(self, m: usize) -> Vec<f64> {
        let mut a = vec![0.0; m];
        if self == Self::SingleBitProjection && m > 0 {
            a[0] = 1.0;
        }
        a
    }
}

impl fmt::Display for SchemeKind {
    /// The column name used in outputs: `reduced-dim-r<r>` for reduced dimension.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::ReducedDim { r } => write!(f, "reduced-dim-r{r}"),
            Self::QuantizedDifferential { bits } => write!(f, "quantized-differential-b{bits}"),
            Self::PartialDiffusion { coords } => write!(f, "partial-diffusion-c{coords}"),
            Self::BatchedSingleBit { batch } => write!(f, "batched-single-bit-x{batch}"),
            other => f.write_str(other.name()),
        }
    }
}

/// What one node sends at one iteration.
#[derive(Debug, Clone, PartialEq)]
pub enum Payload {
    /// `no-cooperation`: nothing is sent.
    Nothing,
    /// `full`: the whole `phi_k`.
    Estimate(Vec<f64>),
    /// `reduced-dim`: `z_k = C(t) phi_k`.
    Projected(Vec<f64>),
    /// `single-bit-sign`: `sign(c^T (phi_k - a_k)) >= 0`.
    SignBit(bool),
    /// `single-bit-projection`: `sign(c^T phi_k) >= 0`.
    ProjectionBit(bool),
    /// `adaptive-single-bit`: `phi_k[j] >= a_k[j]` for this iteration's coordinate `j`.
    AdaptiveBit(bool),
    /// `quantized-differential`: one level in `0..2^bits` per coordinate.
    Quantized { bits: u8, levels: Vec<u16> },
    /// `partial-diffusion`: this iteration's coordinates of `phi_k`.
    Partial(Vec<f64>),
    /// `batched-single-bit`: the adaptive bits of the iterations ending with this one since the
    /// last batch (empty between batches).
    Batch(Vec<bool>),
}

impl Payload {
    /// The scheme name this payload belongs to.
    pub fn scheme_name(&self) -> &'static str {
        match self {
            Self::Nothing => "no-cooperation",
            Self::Estimate(_) => "full",
            Self::Projected(_) => "reduced-dim",
            Self::SignBit(_) => "single-bit-sign",
            Self::ProjectionBit(_) => "single-bit-projection",
            Self::AdaptiveBit(_) => "adaptive-single-bit",
            Self::Quantized { .. } => "quantized-differential",
            Self::Partial(_) => "partial-diffusion",
            Self::Batch(_) => "batched-single-bit",
        }
    }

    /// How many numbers (values, levels or bits) the payload carries.
    pub fn values_len(&self) -> usize {
        match self {
            Self::Nothing => 0,
            Self::SignBit(_) | Self::ProjectionBit(_) | Self::AdaptiveBit(_) => 1,
            Self::Estimate(v) | Self::Projected(v) | Self::Partial(v) => v.len(),
            Self::Quantized { levels, .. } => levels.len(),
            // a batch is one bit per iteration, not per coordinate
            Self::Batch(_) => 0,
        }
    }

    /// `batched-single-bit` between batches: its bits are held, nothing is sent.
    pub fn is_held(&self) -> bool {
        matches!(self, Self::Batch(bits) if bits.is_empty())
    }

    /// The sender's iterations this payload carries, ending with its own: the batch's bits for
    /// `batched-single-bit`, one for every other payload.
    pub fn iterations(&self) -> u64 {
        match self {
            Self::Batch(bits) => bits.len() as u64,
            _ => 1,
        }
    }

    /// Information bits carried.
    pub fn bits(&self) -> u64 {
        match self {
            Self::Nothing => 0,
            Self::Estimate(v) | Self::Projected(v) | Self::Partial(v) => {
                v.len() as u64 * BITS_PER_REAL
            }
            Self::SignBit(_) | Self::ProjectionBit(_) | Self::AdaptiveBit(_) => 1,
            Self::Quantized { bits, levels } => levels.len() as u64 * u64::from(*bits),
            Self::Batch(b) => b.len() as u64,
        }
    }

    /// A reusable buffer for a vector payload, reusing this payload's allocation if it has one.
    fn take_buffer(&mut self) -> Vec<f64> {
        match std::mem::replace(self, Self::Nothing) {
            Self::Estimate(v) | Self::Projected(v) | Self::Partial(v) => v,
            _ => Vec::new(),
        }
    }
}

/// `a^T b`.
#[inline(always)]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    kernel::dot::<0, f64>(a, b)
}

/// `||a - b||^2`.
#[inline(always)]
pub fn squared_distance(a: &[f64], b: &[f64]) -> f64 {
    kernel::squared_distance::<0, f64>(a, b)
}

/// The per-scheme arithmetic on plain slices. [`Encoder`], [`Decoder`] and the simulator's
/// [`SchemeNetwork`](crate::network::SchemeNetwork) all call these, so every path computes the
/// same numbers.
///
/// Every function is generic over the number type `R` ([`Real`]: `f64` for one trial, or
/// [`Lanes`](crate::lanes::Lanes) for several trials in lockstep) and takes the dimension as a
/// const parameter `M`: `0` means "the length of the slices"; the simulator instantiates the
/// common small dimensions, for which the vector loops unroll completely. The operations and
/// their order are the same for every `R` and `M`, so all instantiations agree bit for bit.
pub mod kernel {
    use crate::lanes::{ProjectionView, Real};

    /// `x` with its length fixed to `M` at compile time (`M = 0`: unchanged).
    #[inline(always)]
    pub fn fixed<const M: usize, R>(x: &[R]) -> &[R] {
        if M > 0 { &x[..M] } else { x }
    }

    /// Mutable [`fixed`].
    #[inline(always)]
    pub fn fixed_mut<const M: usize, R>(x: &mut [R]) -> &mut [R] {
        if M > 0 { &mut x[..M] } else { x }
    }

    /// `a^T b`, summed in two interleaved halves (shorter dependency chains than a serial sum).
    #[inline(always)]
    pub fn dot<const M: usize, R: Real>(a: &[R], b: &[R]) -> R {
        let (a, b) = (fixed::<M, R>(a), fixed::<M, R>(b));
        let (mut even, mut odd) = (R::splat(0.0), R::splat(0.0));
        let mut pairs_a = a.chunks_exact(2);
        let mut pairs_b = b.chunks_exact(2);
        for (x, y) in (&mut pairs_a).zip(&mut pairs_b) {
            even = even + x[0] * y[0];
            odd = odd + x[1] * y[1];
        }
        if let ([x], [y]) = (pairs_a.remainder(), pairs_b.remainder()) {
            even = even + *x * *y;
        }
        even + odd
    }

    /// `||a - b||^2`, summed like [`dot`].
    #[inline(always)]
    pub fn squared_distance<const M: usize, R: Real>(a: &[R], b: &[R]) -> R {
        let (a, b) = (fixed::<M, R>(a), fixed::<M, R>(b));
        let (mut even, mut odd) = (R::splat(0.0), R::splat(0.0));
        let mut pairs_a = a.chunks_exact(2);
        let mut pairs_b = b.chunks_exact(2);
        for (x, y) in (&mut pairs_a).zip(&mut pairs_b) {
            even = even + (x[0] - y[0]) * (x[0] - y[0]);
            odd = odd + (x[1] - y[1]) * (x[1] - y[1]);
        }
        if let ([x], [y]) = (pairs_a.remainder(), pairs_b.remainder()) {
            even = even + (*x - *y) * (*x - *y);
        }
        even + odd
    }

    /// `x += alpha y`.
    #[inline(always)]
    pub fn axpy<const M: usize, R: Real>(alpha: R, y: &[R], x: &mut [R]) {
        for (xj, yj) in fixed_mut::<M, R>(x).iter_mut().zip(fixed::<M, R>(y)) {
            *xj = *xj + alpha * *yj;
        }
    }

    /// `out = C x`, one dot product per row of `C`.
    #[inline(always)]
    pub fn project<const M: usize, R: Real>(
        projection: &ProjectionView<R>,
        x: &[R],
        out: &mut [R],
    ) {
        for (l, o) in out.iter_mut().enumerate() {
            *o = dot::<M, R>(projection.row(l), x);
        }
    }

    /// LMS adaptation `phi = w + mu u (d - u^T w)`; returns the a-priori error `e = d - u^T w`.
    #[inline(always)]
    pub fn adapt<const M: usize, R: Real>(w: &[R], u: &[R], d: R, mu: f64, phi: &mut [R]) -> R {
        let e = d - dot::<M, R>(u, w);
        let g = R::splat(mu) * e;
        let (w, u) = (fixed::<M, R>(w), fixed::<M, R>(u));
        for ((p, wj), uj) in fixed_mut::<M, R>(phi).iter_mut().zip(w).zip(u) {
            *p = *wj + g * *uj;
        }
        e
    }

    /// ATC combination, see [`super::combine`].
    #[inline(always)]
    pub fn combine<'a, const M: usize, R: Real>(
        kind: super::SchemeKind,
        self_weight: f64,
        phi: &[R],
        neighbours: impl IntoIterator<Item = (f64, &'a [R])>,
        w: &mut [R],
    ) {
        combine_weighted::<M, R>(
            kind,
            R::splat(self_weight),
            phi,
            neighbours.into_iter().map(|(l, a)| (R::splat(l), a)),
            w,
        );
    }

    /// [`combine`] with weights that may differ between lanes (the resilient combination,
    /// where each trial leaves out its own worst neighbours: weight 0).
    #[inline(always)]
    pub fn combine_weighted<'a, const M: usize, R: Real>(
        kind: super::SchemeKind,
        self_weight: R,
        phi: &[R],
        neighbours: impl IntoIterator<Item = (R, &'a [R])>,
        w: &mut [R],
    ) {
        let (phi, w) = (fixed::<M, R>(phi), fixed_mut::<M, R>(w));
        if kind == super::SchemeKind::NoCooperation {
            w.copy_from_slice(phi);
            return;
        }
        let scale = combine_scale::<M, R>(kind, phi);
        w.iter_mut()
            .zip(phi)
            .for_each(|(wj, pj)| *wj = self_weight * *pj);
        for (lambda, a) in neighbours {
            axpy::<M, R>(scale * lambda, a, w);
        }
    }

    /// What a neighbour's replica is multiplied by in the combination: `||phi||` for
    /// `single-bit-projection` (its replicas are unit directions), 1 otherwise.
    #[inline(always)]
    pub fn combine_scale<const M: usize, R: Real>(kind: super::SchemeKind, phi: &[R]) -> R {
        if kind == super::SchemeKind::SingleBitProjection {
            let phi = fixed::<M, R>(phi);
            dot::<M, R>(phi, phi).sqrt()
        } else {
            R::splat(1.0)
        }
    }

    /// `sign` as a number: `+1` where the mask is set, `-1` elsewhere.
    #[inline(always)]
    fn bit_value<R: Real>(bit: R::Mask) -> R {
        R::select(bit, R::splat(1.0), R::splat(-1.0))
    }

    /// `reduced-dim` sender: `z = C phi`.
    #[inline(always)]
    pub fn reduced_encode<const M: usize, R: Real>(
        projection: &ProjectionView<R>,
        phi: &[R],
        z: &mut [R],
    ) {
        project::<M, R>(projection, phi, z);
    }

    /// `reduced-dim` receiver (NLMS): `a += sigma C^T (C C^T)^-1 (z - C a)`; `scratch` holds
    /// `r` values.
    #[inline(always)]
    pub fn reduced_decode<const M: usize, R: Real>(
        projection: &ProjectionView<R>,
        sigma: f64,
        z: &[R],
        a: &mut [R],
        scratch: &mut [R],
    ) {
        let a = fixed_mut::<M, R>(a);
        let m = a.len();
        project::<M, R>(projection, a, scratch);
        for (l, (s, zl)) in scratch.iter().zip(z).enumerate() {
            axpy::<M, R>(
                R::splat(sigma) * (*zl - *s),
                &projection.gain[l * m..(l + 1) * m],
                a,
            );
        }
    }

    /// `single-bit-sign` sender: the bit `sign(c^T (phi - a)) >= 0`, and the sender's replica
    /// `a` takes the same sign-LMS step as every receiver's.
    #[inline(always)]
    pub fn sign_encode<const M: usize, R: Real>(
        projection: &ProjectionView<R>,
        sigma: f64,
        phi: &[R],
        a: &mut [R],
    ) -> R::Mask {
        let c = projection.first_row();
        let bit = (dot::<M, R>(c, phi) - dot::<M, R>(c, a)).non_negative();
        sign_decode::<M, R>(projection, sigma, bit, a);
        bit
    }

    /// `single-bit-sign` receiver: `a += sigma sign c`.
    #[inline(always)]
    pub fn sign_decode<const M: usize, R: Real>(
        projection: &ProjectionView<R>,
        sigma: f64,
        bit: R::Mask,
        a: &mut [R],
    ) {
        axpy::<M, R>(
            R::splat(sigma) * bit_value::<R>(bit),
            projection.first_row(),
            a,
        );
    }

    /// `single-bit-projection` sender: the bit `sign(c^T phi) >= 0`.
    #[inline(always)]
    pub fn projection_encode<const M: usize, R: Real>(
        projection: &ProjectionView<R>,
        phi: &[R],
    ) -> R::Mask {
        dot::<M, R>(projection.first_row(), phi).non_negative()
    }

    /// `single-bit-projection` receiver: if `a` is on the wrong side of `c`, project it onto the
    /// hyperplane `c^T a = 0` (the paper's `gamma = 2` case) and renormalize.
    #[inline(always)]
    pub fn projection_decode<const M: usize, R: Real>(
        projection: &ProjectionView<R>,
        bit: R::Mask,
        a: &mut [R],
    ) {
        let c = projection.first_row();
        let ca = dot::<M, R>(c, a);
        // ||a - alpha c||^2 = ||a||^2 - (c^T a)^2 / ||c||^2 with alpha = c^T a / ||c||^2.
        let alpha = ca / projection.first_row_norm_sq;
        let norm_sq = dot::<M, R>(a, a) - ca * alpha;
        // a parallel to c (probability zero) leaves nothing to normalize: keep a.
        let update = R::mask_and(
            R::mask_ne(ca.non_negative(), bit),
            norm_sq.finite_above(1e-300),
        );
        if !R::any(update) {
            return;
        }
        // In place: lanes that do not update keep `a` exactly (select) and are scaled by 1.
        let a = fixed_mut::<M, R>(a);
        let minus_alpha = R::splat(0.0) - alpha;
        for (aj, cj) in a.iter_mut().zip(fixed::<M, R>(c)) {
            *aj = R::select(update, *aj + minus_alpha * *cj, *aj);
        }
        let inv = R::select(
            update,
            R::splat(1.0) / dot::<M, R>(a, a).sqrt(),
            R::splat(1.0),
        );
        for aj in a.iter_mut() {
            *aj = *aj * inv;
        }
    }
}

/// The sending side of a scheme at node `k`.
#[derive(Debug, Clone, PartialEq)]
pub struct Encoder {
    kind: SchemeKind,
    sigma: f64,
    /// The schemes whose encoding depends on the receivers' state (`single-bit-sign` and the
    /// adaptive ones, [`SchemeKind::sender_keeps_replica`]): the sender's copy of that whole
    /// state (for `batched-single-bit`, as of this iteration, ahead of the receivers by the
    /// bits not sent yet).
    mirror: Option<Decoder>,
    /// `quantized-differential`: the levels as numbers, before they go into the payload.
    levels: Vec<f64>,
    /// `batched-single-bit`: the bits coded since the last batch.
    pending: Vec<bool>,
}

impl Encoder {
    /// An encoder for a node whose reconstruction step size is `sigma` (the `sigma_k` its
    /// neighbours use for it; the initial step of the adaptive schemes).
    pub fn new(kind: SchemeKind, m: usize, sigma: f64) -> Self {
        let mirror = kind
            .sender_keeps_replica()
            .then(|| Decoder::new(kind, m, sigma));
        Self {
            kind,
            sigma,
            mirror,
            pending: Vec::new(),
            levels: Vec::new(),
        }
    }

    pub fn kind(&self) -> SchemeKind {
        self.kind
    }

    /// Encodes `phi` with the projection of this iteration into `out` (reusing its buffer).
    pub fn encode(&mut self, phi: &[f64], projection: &Projection, out: &mut Payload) {
        let t = projection.iteration();
        *out = match self.kind {
            SchemeKind::NoCooperation => Payload::Nothing,
            SchemeKind::Full => {
                let mut v = out.take_buffer();
                v.clear();
                v.extend_from_slice(phi);
                Payload::Estimate(v)
            }
            SchemeKind::ReducedDim { r } => {
                let mut v = out.take_buffer();
                v.clear();
                v.resize(r, 0.0);
                kernel::reduced_encode::<0, f64>(&projection.view(), phi, &mut v);
                Payload::Projected(v)
            }
            SchemeKind::SingleBitSign => {
                let d = self
                    .mirror
                    .as_mut()
                    .expect("single-bit-sign keeps a mirror");
                Payload::SignBit(kernel::sign_encode::<0, f64>(
                    &projection.view(),
                    self.sigma,
                    phi,
                    &mut d.a,
                ))
            }
            SchemeKind::SingleBitProjection => {
                Payload::ProjectionBit(kernel::projection_encode::<0, f64>(&projection.view(), phi))
            }
            SchemeKind::PartialDiffusion { coords } => {
                let mut v = out.take_buffer();
                v.clear();
                v.resize(coords, 0.0);
                frontier::partial_encode::<f64>(t, phi, &mut v);
                Payload::Partial(v)
            }
            SchemeKind::AdaptiveSingleBit => {
                let d = self
                    .mirror
                    .as_mut()
                    .expect("adaptive schemes keep a mirror");
                let (a, step, last) = d.adm_parts();
                Payload::AdaptiveBit(frontier::adm_encode::<f64>(t, phi, a, step, last))
            }
            SchemeKind::BatchedSingleBit { batch } => {
                let d = self
                    .mirror
                    .as_mut()
                    .expect("adaptive schemes keep a mirror");
                let (a, step, last) = d.adm_parts();
                self.pending
                    .push(frontier::adm_encode::<f64>(t, phi, a, step, last));
                if t.is_multiple_of(batch as u64) {
                    Payload::Batch(std::mem::take(&mut self.pending))
                } else {
                    Payload::Batch(Vec::new())
                }
            }
            SchemeKind::QuantizedDifferential { bits } => {
                let d = self
                    .mirror
                    .as_mut()
                    .expect("adaptive schemes keep a mirror");
                // both buffers reused from one iteration to the next
                let mut sent = match std::mem::replace(out, Payload::Nothing) {
                    Payload::Quantized { levels, .. } => levels,
                    _ => Vec::new(),
                };
                let m = phi.len();
                self.levels.clear();
                self.levels.resize(m, 0.0);
                let (a, step) = d.a_and_aux();
                frontier::quant_encode::<f64>(t, bits, phi, a, &mut step[..m], &mut self.levels);
                sent.clear();
                sent.extend(self.levels.iter().map(|&l| l as u16));
                Payload::Quantized {
                    bits: bits as u8,
                    levels: sent,
                }
            }
        };
    }

    /// The sender-side replica (`single-bit-sign` and the adaptive schemes), equal to every
    /// neighbour's replica (`batched-single-bit`: equal to it after each batch, ahead between).
    pub fn replica(&self) -> Option<&[f64]> {
        self.mirror.as_ref().map(Decoder::estimate)
    }

    /// Replaces the sender-side replica (switch, resync, restart; adaptive steps restart from
    /// `sigma`, as at the receivers); ignored by stateless schemes.
    pub fn set_replica(&mut self, replica: &[f64]) {
        if let Some(d) = &mut self.mirror {
            *d = Decoder::new(self.kind, replica.len(), self.sigma);
            d.set_estimate(replica);
        }
        self.pending.clear();
    }
}

/// The receiving side: a neighbour's replica `a_k` of `phi_k`.
#[derive(Debug, Clone, PartialEq)]
pub struct Decoder {
    kind: SchemeKind,
    sigma: f64,
    a: Vec<f64>,
    /// The adaptive schemes' state besides `a` ([`SchemeKind::state_len`]): the steps, then
    /// (delta modulation) the last bit per coordinate (`+1`, `-1`, `0`: none yet).
    aux: Vec<f64>,
    scratch: Vec<f64>,
}

impl Decoder {
    /// A replica of a node whose reconstruction step size is `sigma`, in its initial state.
    pub fn new(kind: SchemeKind, m: usize, sigma: f64) -> Self {
        let step = sigma.clamp(frontier::MIN_STEP, frontier::MAX_STEP);
        let mut aux = vec![step; kind.state_len(m) - m];
        if aux.len() == 2 * m {
            aux[m..].fill(0.0);
        }
        Self {
            kind,
            sigma,
            a: kind.initial_replica(m),
            aux,
            scratch: Vec::with_capacity(kind.projection_rows()),
        }
    }

    pub fn kind(&self) -> SchemeKind {
        self.kind
    }

    /// The current reconstruction `a_k`.
    pub fn estimate(&self) -> &[f64] {
        &self.a
    }

    /// Replaces the replica (resync from the sender's state); the adaptive state is kept.
    pub fn set_estimate(&mut self, a: &[f64]) {
        self.a.clear();
        self.a.extend_from_slice(a);
    }

    /// Back to the initial state (a restarted sender).
    pub fn reset(&mut self) {
        *self = Self::new(self.kind, self.a.len(), self.sigma);
    }

    /// The whole state: `a`, then the adaptive steps and last bits
    /// ([`SchemeKind::state_len`] numbers): what a resync snapshot carries.
    pub fn state(&self) -> Vec<f64> {
        let mut s = self.a.clone();
        s.extend_from_slice(&self.aux);
        s
    }

    /// Replaces the whole state by a [`state`](Self::state) of the same scheme. Refuses a wrong
    /// length, a value that is not finite, a step outside the bounds or a last bit that is not
    /// `-1`, `0` or `1`, and changes nothing then.
    pub fn set_state(&mut self, state: &[f64]) -> Result<(), DecodeError> {
        let m = self.a.len();
        check_values(state, self.kind.state_len(m))?;
        let (a, aux) = state.split_at(m);
        let steps_ok = aux[..aux.len().min(m)]
            .iter()
            .all(|s| (frontier::MIN_STEP..=frontier::MAX_STEP).contains(s));
        let bits_ok = aux.len() <= m || aux[m..].iter().all(|b| [-1.0, 0.0, 1.0].contains(b));
        if !(steps_ok && bits_ok) {
            return Err(DecodeError::BadState);
        }
        self.a.copy_from_slice(a);
        self.aux.copy_from_slice(aux);
        Ok(())
    }

    fn a_and_aux(&mut self) -> (&mut [f64], &mut [f64]) {
        (&mut self.a, &mut self.aux)
    }

    /// `a`, the steps and the last bits of a delta-modulation state.
    fn adm_parts(&mut self) -> (&mut [f64], &mut [f64], &mut [f64]) {
        let m = self.a.len();
        let (step, last) = self.aux.split_at_mut(m);
        (&mut self.a, step, last)
    }

    /// Applies one update. On error the replica is unchanged.
    pub fn apply(&mut self, payload: &Payload, projection: &Projection) -> Result<(), DecodeError> {
        let m = self.a.len();
        let t = projection.iteration();
        let wrong = || DecodeError::WrongScheme {
            expected: self.kind.name(),
            got: payload.scheme_name(),
        };
        match (self.kind, payload) {
            (SchemeKind::NoCooperation, Payload::Nothing) => Ok(()),
            (SchemeKind::Full, Payload::Estimate(phi)) => {
                check_values(phi, m)?;
                self.a.copy_from_slice(phi);
                Ok(())
            }
            (SchemeKind::ReducedDim { r }, Payload::Projected(z)) => {
                check_values(z, r)?;
                self.scratch.clear();
                self.scratch.resize(r, 0.0);
                kernel::reduced_decode::<0, f64>(
                    &projection.view(),
                    self.sigma,
                    z,
                    &mut self.a,
                    &mut self.scratch,
                );
                Ok(())
            }
            (SchemeKind::SingleBitSign, Payload::SignBit(bit)) => {
                kernel::sign_decode::<0, f64>(&projection.view(), self.sigma, *bit, &mut self.a);
                Ok(())
            }
            (SchemeKind::SingleBitProjection, Payload::ProjectionBit(bit)) => {
                kernel::projection_decode::<0, f64>(&projection.view(), *bit, &mut self.a);
                Ok(())
            }
            (SchemeKind::PartialDiffusion { coords }, Payload::Partial(values)) => {
                check_values(values, coords)?;
                frontier::partial_apply::<f64>(t, values, &mut self.a);
                Ok(())
            }
            (SchemeKind::AdaptiveSingleBit, Payload::AdaptiveBit(bit)) => {
                let (a, step, last) = self.adm_parts();
                frontier::adm_apply::<f64>(frontier::coordinate(t, m), *bit, a, step, last);
                Ok(())
            }
            (SchemeKind::BatchedSingleBit { batch }, Payload::Batch(bits)) => {
                let n = bits.len();
                if n > batch || n as u64 > t {
                    return Err(DecodeError::WrongDimension {
                        expected: batch.min(t as usize),
                        got: n,
                    });
                }
                let (a, step, last) = self.adm_parts();
                for (i, &bit) in bits.iter().enumerate() {
                    let tau = t + 1 + i as u64 - n as u64;
                    frontier::adm_apply::<f64>(frontier::coordinate(tau, m), bit, a, step, last);
                }
                Ok(())
            }
            (
                SchemeKind::QuantizedDifferential { bits },
                Payload::Quantized { bits: b, levels },
            ) => {
                if usize::from(*b) != bits {
                    return Err(DecodeError::WrongLevel {
                        expected: bits,
                        got: usize::from(*b),
                    });
                }
                if levels.len() != m {
                    return Err(DecodeError::WrongDimension {
                        expected: m,
                        got: levels.len(),
                    });
                }
                if let Some(&l) = levels.iter().find(|&&l| u64::from(l) >> bits != 0) {
                    return Err(DecodeError::LevelOutOfRange { level: l, bits });
                }
                self.scratch.clear();
                self.scratch.extend(levels.iter().map(|&l| f64::from(l)));
                let levels = std::mem::take(&mut self.scratch);
                let (a, step) = self.a_and_aux();
                frontier::quant_apply::<f64>(t, bits, &levels, a, &mut step[..m]);
                self.scratch = levels;
                Ok(())
            }
            _ => Err(wrong()),
        }
    }
}

fn check_values(v: &[f64], expected: usize) -> Result<(), DecodeError> {
    if v.len() != expected {
        return Err(DecodeError::WrongDimension {
            expected,
            got: v.len(),
        });
    }
    if v.iter().any(|x| !x.is_finite()) {
        return Err(DecodeError::NotFinite);
    }
    Ok(())
}

/// ATC combination at node `i`:
/// `w_i = lambda_ii phi_i + s_i sum_{k != i} lambda_ik a_k`, with `s_i = ||phi_i||` for
/// `single-bit-projection` (its replicas are unit vectors) and `1` otherwise;
/// `no-cooperation` gives `w_i = phi_i`. `neighbours` yields `(lambda_ik, a_k)`.
#[inline(always)]
pub fn combine<'a>(
    kind: SchemeKind,
    self_weight: f64,
    phi: &[f64],
    neighbours: impl IntoIterator<Item = (f64, &'a [f64])>,
    w: &mut [f64],
) {
    kernel::combine::<0, f64>(kind, self_weight, phi, neighbours, w);
}

/// LMS adaptation `phi = w + mu u (d - u^T w)`; returns the a-priori error `e = d - u^T w`.
#[inline(always)]
pub fn adapt(w: &[f64], u: &[f64], d: f64, mu: f64, phi: &mut [f64]) -> f64 {
    kernel::adapt::<0, f64>(w, u, d, mu, phi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::projection::ProjectionSource;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn projection(t: u64, rows: usize, m: usize, std: f64, gain: bool) -> Projection {
        let mut g = Vec::new();
        ProjectionSource::new(17).fill_standard(t, rows, m, &mut g);
        let mut p = Projection::from_standard(&g, rows, m, std, gain);
        p.set_iteration(t);
        p
    }

    #[test]
    fn names_and_bits() {
        assert_eq!(
            SchemeKind::ReducedDim { r: 3 }.to_string(),
            "reduced-dim-r3"
        );
        assert_eq!(SchemeKind::Full.payload_bits(6), 384);
        assert_eq!(SchemeKind::SingleBitSign.payload_bits(6), 1);
        assert_eq!(
            SchemeKind::parse("reduced-dim", Some(2)).unwrap(),
            SchemeKind::ReducedDim { r: 2 }
        );
        assert!(SchemeKind::parse("quantum", None).is_err());
    }

    #[test]
    fn full_rank_reduced_dim_with_unit_sigma_reconstructs_in_one_step() {
        let m = 6;
        let kind = SchemeKind::ReducedDim { r: m };
        let phi = [0.3, -1.2, 2.5, 0.0, 4.0, -0.7];
        let p = projection(1, m, m, 0.5, true);
        let mut enc = Encoder::new(kind, m, 1.0);
        let mut dec = Decoder::new(kind, m, 1.0);
        let mut msg = Payload::Nothing;
        enc.encode(&phi, &p, &mut msg);
        dec.apply(&msg, &p).unwrap();
        for (a, b) in dec.estimate().iter().zip(&phi) {
            assert_relative_eq!(a, b, epsilon = 1e-9);
        }
    }

    #[test]
    fn decoder_rejects_bad_payloads_without_changing() {
        let m = 4;
        let p = projection(1, 2, m, 0.5, true);
        let mut dec = Decoder::new(SchemeKind::ReducedDim { r: 2 }, m, 0.5);
        let before = dec.clone();
        assert_eq!(
            dec.apply(&Payload::Projected(vec![1.0]), &p),
            Err(DecodeError::WrongDimension {
                expected: 2,
                got: 1
            })
        );
        assert_eq!(
            dec.apply(&Payload::Projected(vec![1.0, f64::NAN]), &p),
            Err(DecodeError::NotFinite)
        );
        assert!(matches!(
            dec.apply(&Payload::SignBit(true), &p),
            Err(DecodeError::WrongScheme { .. })
        ));
        assert_eq!(dec, before);
    }

    #[test]
    fn new_schemes_parse_check_and_refuse_bad_payloads() {
        let level = |bits, coords, batch| SchemeLevel {
            bits,
            coords,
            batch,
            ..SchemeLevel::default()
        };
        assert_eq!(
            SchemeKind::parse_level("quantized-differential", level(Some(3), None, None)).unwrap(),
            SchemeKind::QuantizedDifferential { bits: 3 }
        );
        assert!(
            SchemeKind::parse_level("quantized-differential", level(None, None, None)).is_err()
        );
        assert!(SchemeKind::parse_level("full", level(Some(3), None, None)).is_err());
        assert!(SchemeKind::parse("partial-diffusion", Some(2)).is_err());
        assert!(
            SchemeKind::QuantizedDifferential { bits: 1 }
                .check(6)
                .is_err()
        );
        assert!(
            SchemeKind::QuantizedDifferential { bits: 17 }
                .check(6)
                .is_err()
        );
        assert!(SchemeKind::PartialDiffusion { coords: 7 }.check(6).is_err());
        assert!(SchemeKind::PartialDiffusion { coords: 0 }.check(6).is_err());
        assert!(SchemeKind::BatchedSingleBit { batch: 0 }.check(6).is_err());
        assert!(SchemeKind::BatchedSingleBit { batch: 16 }.check(6).is_ok());
        for name in SchemeKind::NAMES {
            let kind = SchemeKind::parse_level(
                name,
                SchemeLevel {
                    r: (name == "reduced-dim").then_some(2),
                    bits: (name == "quantized-differential").then_some(2),
                    coords: (name == "partial-diffusion").then_some(1),
                    batch: (name == "batched-single-bit").then_some(4),
                },
            )
            .unwrap();
            assert_eq!(kind.name(), name);
            assert_eq!(
                SchemeLevel::of(kind).bits.is_some(),
                name == "quantized-differential"
            );
        }
        assert_eq!(
            SchemeKind::QuantizedDifferential { bits: 2 }.payload_bits(6),
            12
        );
        assert_eq!(
            SchemeKind::PartialDiffusion { coords: 1 }.payload_bits(6),
            64
        );
        assert_eq!(
            SchemeKind::BatchedSingleBit { batch: 8 }.messages_per_iteration(),
            0.125
        );

        let p = projection(3, 1, 4, 0.1, false);
        let kind = SchemeKind::QuantizedDifferential { bits: 2 };
        let mut dec = Decoder::new(kind, 4, 0.1);
        let before = dec.clone();
        let q = |bits: u8, levels: Vec<u16>| Payload::Quantized { bits, levels };
        assert!(matches!(
            dec.apply(&q(3, vec![0; 4]), &p),
            Err(DecodeError::WrongLevel { .. })
        ));
        assert!(matches!(
            dec.apply(&q(2, vec![0; 3]), &p),
            Err(DecodeError::WrongDimension { .. })
        ));
        assert!(matches!(
            dec.apply(&q(2, vec![0, 4, 0, 0]), &p),
            Err(DecodeError::LevelOutOfRange { level: 4, bits: 2 })
        ));
        assert!(dec.set_state(&[0.0; 7]).is_err());
        assert_eq!(
            dec.set_state(&[0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.1, 0.1]),
            Err(DecodeError::BadState)
        );
        assert_eq!(dec, before);
        // a batch holds at most `batch` bits, and no more than the iterations so far
        let mut batched = Decoder::new(SchemeKind::BatchedSingleBit { batch: 4 }, 4, 0.1);
        let mut batch = |bits: usize, t: u64| {
            batched
                .apply(
                    &Payload::Batch(vec![true; bits]),
                    &projection(t, 1, 4, 0.1, false),
                )
                .is_ok()
        };
        assert!(!batch(5, 8));
        assert!(!batch(4, 3));
        assert!(batch(4, 8));
        let mut partial = Decoder::new(SchemeKind::PartialDiffusion { coords: 2 }, 4, 1.0);
        assert!(
            partial
                .apply(&Payload::Partial(vec![1.0, f64::NAN]), &p)
                .is_err()
        );
        assert!(partial.apply(&Payload::Partial(vec![1.0]), &p).is_err());
    }

    #[test]
    fn combine_rules() {
        let phi = [3.0, 4.0];
        let a = [1.0, 0.0];
        let mut w = [0.0; 2];
        combine(SchemeKind::Full, 0.5, &phi, [(0.5, &a[..])], &mut w);
        assert_eq!(w, [2.0, 2.0]);
        combine(
            SchemeKind::SingleBitProjection,
            0.5,
            &phi,
            [(0.5, &a[..])],
            &mut w,
        );
        assert_eq!(w, [1.5 + 2.5, 2.0]);
        combine(
            SchemeKind::NoCooperation,
            0.5,
            &phi,
            [(0.5, &a[..])],
            &mut w,
        );
        assert_eq!(w, phi);
    }

    fn vector(m: usize) -> impl Strategy<Value = Vec<f64>> {
        prop::collection::vec(-10.0f64..10.0, m)
    }

    proptest! {
        /// `sends_in` counts exactly the iterations `sends_at` names, and a batched sender's
        /// held payloads are exactly the iterations it does not send at.
        #[test]
        fn send_schedule_counts_what_is_sent(
            from in 1u64..200,
            len in 0u64..100,
            batch in 1usize..20,
        ) {
            let to = from + len;
            for kind in [SchemeKind::BatchedSingleBit { batch }, SchemeKind::AdaptiveSingleBit] {
                let counted = (from..=to).filter(|&t| kind.sends_at(t)).count() as u64;
                prop_assert_eq!(kind.sends_in(from, to), counted);
                prop_assert_eq!(kind.sends_in(to + 1, to), 0);
            }
            let kind = SchemeKind::BatchedSingleBit { batch };
            let mut enc = Encoder::new(kind, 4, 0.1);
            let mut msg = Payload::Nothing;
            for t in 1..=to {
                let mut p = Projection::none();
                p.set_iteration(t);
                enc.encode(&[t as f64, 1.0, -1.0, 0.5], &p, &mut msg);
                prop_assert_eq!(msg.is_held(), !kind.sends_at(t));
                if !msg.is_held() {
                    prop_assert_eq!(msg.iterations(), batch as u64);
                }
            }
        }

        /// single-bit-projection replicas stay unit-norm and land on the bit's side of c.
        #[test]
        fn projection_replica_is_unit_and_respects_the_bit(
            phis in prop::collection::vec(vector(6), 1..40),
            t0 in 1u64..10_000,
        ) {
            let kind = SchemeKind::SingleBitProjection;
            let mut enc = Encoder::new(kind, 6, 0.0);
            let mut dec = Decoder::new(kind, 6, 0.0);
            let mut msg = Payload::Nothing;
            for (i, phi) in phis.iter().enumerate() {
                let p = projection(t0 + i as u64, 1, 6, 0.1, false);
                enc.encode(phi, &p, &mut msg);
                dec.apply(&msg, &p).unwrap();
                let a = dec.estimate();
                prop_assert!((dot(a, a).sqrt() - 1.0).abs() < 1e-12);
                let Payload::ProjectionBit(bit) = msg else { unreachable!() };
                // after an update the replica is on the bit's closed half-space:
                // c^T a >= 0 for a `+` bit, c^T a <= 0 (the boundary, as in the paper) for `-`.
                let ca = p.first_row_dot(a) / p.first_row_norm_sq().sqrt();
                if bit { prop_assert!(ca >= -1e-12) } else { prop_assert!(ca <= 1e-12) }
            }
        }

        /// reduced-dim: after an update with sigma = 1 the replica satisfies C a = z exactly.
        #[test]
        fn reduced_dim_meets_the_constraint(phi in vector(6), r in 1usize..=6, t in 1u64..1000) {
            let kind = SchemeKind::ReducedDim { r };
            let p = projection(t, r, 6, 0.5, true);
            let mut enc = Encoder::new(kind, 6, 1.0);
            let mut dec = Decoder::new(kind, 6, 1.0);
            dec.set_estimate(&[1.0, -2.0, 0.5, 0.0, 3.0, 1.0]);
            let mut msg = Payload::Nothing;
            enc.encode(&phi, &p, &mut msg);
            dec.apply(&msg, &p).unwrap();
            let Payload::Projected(z) = &msg else { unreachable!() };
            let mut ca = vec![0.0; r];
            kernel::project::<0, f64>(&p.view(), dec.estimate(), &mut ca);
            for (x, y) in ca.iter().zip(z) {
                prop_assert!((x - y).abs() < 1e-8 * (1.0 + y.abs()));
            }
        }

        /// The schemes whose sender keeps the receivers' state (single-bit-sign, the adaptive
        /// ones): the sender's state equals every receiver's whatever it sends (`a`, and the
        /// steps and last bits: the whole state a resync carries), and a receiver built from
        /// that state by `set_state` is the same decoder.
        #[test]
        fn stateful_senders_and_receivers_agree(
            phis in prop::collection::vec(vector(5), 1..60),
            sigma in 0.001f64..1.0,
            bits in 2usize..=8,
            t0 in 0u64..10_000,
        ) {
            for kind in [
                SchemeKind::SingleBitSign,
                SchemeKind::AdaptiveSingleBit,
                SchemeKind::QuantizedDifferential { bits },
            ] {
                prop_assert!(kind.sender_keeps_replica());
                let mut enc = Encoder::new(kind, 5, sigma);
                let mut receivers = vec![Decoder::new(kind, 5, sigma); 3];
                let mut msg = Payload::Nothing;
                for (i, phi) in phis.iter().enumerate() {
                    let p = projection(t0 + i as u64, 1, 5, 0.1, false);
                    enc.encode(phi, &p, &mut msg);
                    prop_assert_eq!(msg.bits(), kind.payload_bits(5));
                    for r in &mut receivers {
                        r.apply(&msg, &p).unwrap();
                    }
                }
                let mirror = enc.mirror.as_ref().unwrap();
                for r in &receivers {
                    prop_assert_eq!(r.state(), mirror.state());
                }
                let mut copy = Decoder::new(kind, 5, sigma);
                copy.set_state(&receivers[0].state()).unwrap();
                prop_assert_eq!(copy.state(), receivers[0].state());
                // and it decodes the next update to the same state
                let p = projection(t0 + phis.len() as u64, 1, 5, 0.1, false);
                enc.encode(&phis[0], &p, &mut msg);
                copy.apply(&msg, &p).unwrap();
                receivers[0].apply(&msg, &p).unwrap();
                prop_assert_eq!(copy.state(), receivers[0].state());
            }
        }

        /// batched-single-bit: after every batch the receivers hold exactly the sender's
        /// state, and that is the state `adaptive-single-bit` reaches on the same phis; a
        /// batch carries the bits of the iterations since the last one.
        #[test]
        fn batches_deliver_the_adaptive_bits(
            phis in prop::collection::vec(vector(4), 1..60),
            batch in 1usize..=9,
            sigma in 0.001f64..1.0,
        ) {
            let kind = SchemeKind::BatchedSingleBit { batch };
            let mut enc = Encoder::new(kind, 4, sigma);
            let mut adaptive = Encoder::new(SchemeKind::AdaptiveSingleBit, 4, sigma);
            let mut dec = Decoder::new(kind, 4, sigma);
            let (mut msg, mut other) = (Payload::Nothing, Payload::Nothing);
            let mut sent = 0;
            for (i, phi) in phis.iter().enumerate() {
                let t = i as u64 + 1;
                let p = projection(t, 1, 4, 0.1, false);
                enc.encode(phi, &p, &mut msg);
                adaptive.encode(phi, &p, &mut other);
                // a held payload does not go on the wire
                if !msg.is_held() {
                    dec.apply(&msg, &p).unwrap();
                }
                sent += msg.bits();
                if t.is_multiple_of(batch as u64) {
                    prop_assert_eq!(sent, t);
                    prop_assert_eq!(dec.estimate(), enc.replica().unwrap());
                    prop_assert_eq!(dec.estimate(), adaptive.replica().unwrap());
                } else {
                    prop_assert_eq!(msg.bits(), 0);
                }
            }
        }

        /// partial-diffusion: with every coordinate sent it is lossless; with fewer, the
        /// replica equals phi after m / gcd rotations of a constant phi.
        #[test]
        fn partial_diffusion_round_trips(phi in vector(6), coords in 1usize..=6, t in 0u64..1000) {
            let kind = SchemeKind::PartialDiffusion { coords };
            let mut enc = Encoder::new(kind, 6, 1.0);
            let mut dec = Decoder::new(kind, 6, 1.0);
            let mut msg = Payload::Nothing;
            for i in 0..6 {
                let p = projection(t + i, 1, 6, 0.1, false);
                enc.encode(&phi, &p, &mut msg);
                dec.apply(&msg, &p).unwrap();
                prop_assert_eq!(msg.bits(), 64 * coords as u64);
                if i == 0 && coords == 6 {
                    prop_assert_eq!(dec.estimate(), &phi[..]);
                }
            }
            prop_assert_eq!(dec.estimate(), &phi[..]);
        }

        /// Full reconstruction is lossless.
        #[test]
        fn full_round_trips(phi in vector(7)) {
            let p = Projection::none();
            let mut enc = Encoder::new(SchemeKind::Full, 7, 1.0);
            let mut dec = Decoder::new(SchemeKind::Full, 7, 1.0);
            let mut msg = Payload::Nothing;
            enc.encode(&phi, &p, &mut msg);
            dec.apply(&msg, &p).unwrap();
            prop_assert_eq!(dec.estimate(), &phi[..]);
            prop_assert_eq!(msg.bits(), 7 * 64);
        }
    }
}
