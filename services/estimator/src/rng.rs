//! Seeded, random-access random streams.
//!
//! Every random number in diffusion-net comes from a ChaCha8 keystream (`rand_chacha`), so that
//! the simulator, every networked node and any other implementation can reproduce the same
//! numbers from `(seed, domain, stream, position)` without talking to each other. The derivation
//! is part of the public contract and is spelled out here so it can be reimplemented:
//!
//! * **Key.** 32 bytes: bytes 0..8 are the 64-bit seed, little-endian; bytes 8..16 are the
//!   domain tag (a `u64`, little-endian, see [`Domain`]); bytes 16..32 are zero.
//! * **Cipher.** ChaCha with 8 rounds, original Bernstein layout: state words 12–13 are the
//!   64-bit block counter (starting at 0), words 14–15 the 64-bit stream number (nonce).
//! * **Words.** The keystream is read as 32-bit little-endian words; the i-th `u64` is
//!   `word[2i] | word[2i+1] << 32`.
//! * **Uniforms.** A `u64` `x` gives `U = (x >> 11) * 2^-53` in `[0, 1)`.
//! * **Normals.** One `u64` `x` per normal, by inversion: `p = ((x >> 11) + 0.5) * 2^-53` in
//!   `(0, 1)`, `z = Phi^-1(p)` with Wichura's algorithm AS 241 (PPND16, *Applied Statistics*
//!   37(3), 1988; the algorithm of R's `qnorm`), evaluated exactly as in [`std_normal_quantile`].
//!
//! Inversion is used for everything another implementation must reproduce (the projections):
//! it consumes a fixed number of words per normal (so any position can be sought directly) and
//! it is a published formula (exact up to the platform's `ln`/`sqrt` in the tails). The
//! per-node observation streams, which are only read in order and dominate the simulator's
//! cost, use `rand_distr`'s faster ziggurat instead ([`Stream::ziggurat_normal`]).

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{RngCore, SeedableRng};

/// What a stream is used for; the tag goes into the key, so streams of different domains are
/// independent even for equal seeds and stream numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u64)]
pub enum Domain {
    /// Per-trial draws of the scenario: `w_o`, then the noise factors `beta_i`. Stream 0.
    Scenario = 1,
    /// Per-node observations `u_i(t)`, `v_i(t)`. Stream = node id (1-based).
    Data = 2,
    /// The synchronized projections `C(t)`, `c(t)`. Stream = iteration `t` (1-based).
    Projection = 3,
    /// Node positions of random geometric graphs. Stream 0, under the topology's own seed.
    Topology = 4,
    /// The random-walk increments of a drifting `w_o`. Stream 0, `m` normals per iteration.
    Walk = 5,
    /// The draws of a `noise` attacker ([`crate::attack`]). Stream = node id (1-based), `m`
    /// normals per iteration at a fixed offset.
    Attack = 6,
}

/// 2^-53: converts the top 53 bits of a `u64` into a double in `[0, 1)`.
const TWO_POW_M53: f64 = 1.0 / (1u64 << 53) as f64;

/// A ChaCha8 stream positioned by `(seed, domain, stream)`, with the conversions above.
#[derive(Debug, Clone)]
pub struct Stream {
    rng: ChaCha8Rng,
}

impl Stream {
    /// The stream `stream` of `domain` under `seed`, positioned at its first word.
    pub fn new(seed: u64, domain: Domain, stream: u64) -> Self {
        let mut key = [0u8; 32];
        key[..8].copy_from_slice(&seed.to_le_bytes());
        key[8..16].copy_from_slice(&(domain as u64).to_le_bytes());
        let mut rng = ChaCha8Rng::from_seed(key);
        rng.set_stream(stream);
        Self { rng }
    }

    /// Moves to the `index`-th `u64` of the stream (random access, O(1)).
    pub fn seek_u64(&mut self, index: u64) {
        self.rng.set_word_pos(u128::from(index) * 2);
    }

    /// The next `u64` of the stream.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.rng.next_u64()
    }

    /// The next uniform in `[0, 1)`.
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * TWO_POW_M53
    }

    /// The next standard normal (consumes one `u64`).
    #[inline]
    pub fn normal(&mut self) -> f64 {
        let p = ((self.next_u64() >> 11) as f64 + 0.5) * TWO_POW_M53;
        std_normal_quantile(p)
    }

    /// The next standard normal by `rand_distr`'s ziggurat (`StandardNormal`, rand_distr 0.5):
    /// about three times faster than [`normal`](Self::normal) but consuming a variable number of
    /// words, so a position can only be reached by replaying the stream. Used for the
    /// per-node observation streams, which are read sequentially.
    #[inline]
    pub fn ziggurat_normal(&mut self) -> f64 {
        rand_distr::Distribution::<f64>::sample(&rand_distr::StandardNormal, &mut self.rng)
    }

    /// Fills `out` with standard normals, each multiplied by `scale` (one `u64` each).
    pub fn fill_normals(&mut self, out: &mut [f64], scale: f64) {
        for x in out {
            *x = self.normal() * scale;
        }
    }
}

/// Coefficients of AS 241 (PPND16), lowest order first, as published by Wichura (1988).
#[allow(clippy::excessive_precision)]
mod as241 {
    pub const A: [f64; 8] = [
        3.3871328727963666080e0,
        1.3314166789178437745e+2,
        1.9715909503065514427e+3,
        1.3731693765509461125e+4,
        4.5921953931549871457e+4,
        6.7265770927008700853e+4,
        3.3430575583588128105e+4,
        2.5090809287301226727e+3,
    ];
    pub const B: [f64; 8] = [
        1.0,
        4.2313330701600911252e+1,
        6.8718700749205790830e+2,
        5.3941960214247511077e+3,
        2.1213794301586595867e+4,
        3.9307895800092710610e+4,
        2.8729085735721942674e+4,
        5.2264952788528545610e+3,
    ];
    pub const C: [f64; 8] = [
        1.42343711074968357734e0,
        4.63033784615654529590e0,
        5.76949722146069140550e0,
        3.64784832476320460504e0,
        1.27045825245236838258e0,
        2.41780725177450611770e-1,
        2.27238449892691845833e-2,
        7.74545014278341407640e-4,
    ];
    pub const D: [f64; 8] = [
        1.0,
        2.05319162663775882187e0,
        1.67638483018380384940e0,
        6.89767334985100004550e-1,
        1.48103976427480074590e-1,
        1.51986665636164571966e-2,
        5.47593808499534494600e-4,
        1.05075007164441684324e-9,
    ];
    pub const E: [f64; 8] = [
        6.65790464350110377720e0,
        5.46378491116411436990e0,
        1.78482653991729133580e0,
        2.96560571828504891230e-1,
        2.65321895265761230930e-2,
        1.24266094738807843860e-3,
        2.71155556874348757815e-5,
        2.01033439929228813265e-7,
    ];
    pub const F: [f64; 8] = [
        1.0,
        5.99832206555887937690e-1,
        1.36929880922735805310e-1,
        1.48753612908506148525e-2,
        7.86869131145613259100e-4,
        1.84631831751005468180e-5,
        1.42151175831644588870e-7,
        2.04426310338993978564e-15,
    ];
}

/// `c[0] + c[1] x + ... + c[7] x^7` by Horner's rule.
#[inline]
fn horner(c: &[f64; 8], x: f64) -> f64 {
    c.iter().rev().fold(0.0, |acc, &ci| acc * x + ci)
}

/// `Phi^-1(p)` for `p` in `(0, 1)`: Wichura's AS 241 (PPND16), relative accuracy about 1e-16.
/// Central region `|p - 0.5| <= 0.425`: `q A(r) / B(r)` with `r = 0.180625 - q^2`; tails:
/// `r = sqrt(-ln(min(p, 1 - p)))`, then `C(r - 1.6) / D(r - 1.6)` for `r <= 5`, else
/// `E(r - 5) / F(r - 5)`, negated for `p < 0.5`. Polynomials by Horner's rule (no fused
/// multiply-add).
#[inline]
pub fn std_normal_quantile(p: f64) -> f64 {
    let q = p - 0.5;
    if q.abs() <= 0.425 {
        let r = 0.180625 - q * q;
        return q * horner(&as241::A, r) / horner(&as241::B, r);
    }
    let tail = if q < 0.0 { p } else { 1.0 - p };
    let r = (-tail.ln()).sqrt();
    let z = if r <= 5.0 {
        horner(&as241::C, r - 1.6) / horner(&as241::D, r - 1.6)
    } else {
        horner(&as241::E, r - 5.0) / horner(&as241::F, r - 5.0)
    };
    if q < 0.0 { -z } else { z }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seek_is_random_access() {
        let mut walk = Stream::new(7, Domain::Data, 3);
        let mut seen = Vec::new();
        for _ in 0..100 {
            seen.push(walk.next_u64());
        }
        let mut jump = Stream::new(7, Domain::Data, 3);
        jump.seek_u64(77);
        assert_eq!(jump.next_u64(), seen[77]);
        jump.seek_u64(3);
        assert_eq!(jump.next_u64(), seen[3]);
    }

    #[test]
    fn domains_and_streams_are_distinct() {
        let a = Stream::new(1, Domain::Data, 1).next_u64();
        let b = Stream::new(1, Domain::Projection, 1).next_u64();
        let c = Stream::new(1, Domain::Data, 2).next_u64();
        let d = Stream::new(2, Domain::Data, 1).next_u64();
        assert!(a != b && a != c && a != d && b != c);
    }

    #[test]
    fn normals_have_unit_moments() {
        let mut s = Stream::new(42, Domain::Scenario, 0);
        let mut buf = vec![0.0; 200_000];
        s.fill_normals(&mut buf, 1.0);
        let n = buf.len() as f64;
        let mean = buf.iter().sum::<f64>() / n;
        let var = buf.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        let kurt = buf.iter().map(|x| (x - mean).powi(4)).sum::<f64>() / n / var.powi(2);
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.01, "var {var}");
        assert!((kurt - 3.0).abs() < 0.05, "kurtosis {kurt}");
    }

    #[test]
    fn uniforms_are_in_unit_interval() {
        let mut s = Stream::new(0, Domain::Scenario, 0);
        let xs: Vec<f64> = (0..10_000).map(|_| s.uniform()).collect();
        assert!(xs.iter().all(|x| (0.0..1.0).contains(x)));
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        assert!((mean - 0.5).abs() < 0.01);
    }

    #[test]
    fn quantile_matches_known_values() {
        // Reference values from an independent AS 241 implementation (CPython's
        // `statistics.NormalDist().inv_cdf`), covering the three regions.
        let cases = [
            (0.5, 0.0),
            (0.975, 1.959_963_984_540_053_6),
            (0.025, -1.959_963_984_540_053_8),
            (0.841_344_746_068_542_9, 1.0),
            (1e-10, -6.361_340_902_404_056),
            (1e-300, -37.047_096_299_361_2),
        ];
        for (p, z) in cases {
            let got = std_normal_quantile(p);
            assert!(
                (got - z).abs() <= 1e-13 * z.abs().max(1.0),
                "Phi^-1({p}) = {got}, want {z}"
            );
        }
    }

    #[test]
    fn fixed_consumption_per_normal() {
        let mut a = Stream::new(1, Domain::Projection, 1);
        let mut z = [0.0; 5];
        a.fill_normals(&mut z, 1.0);
        let mut b = Stream::new(1, Domain::Projection, 1);
        b.seek_u64(3);
        assert_eq!(b.normal(), z[3]);
    }
}
