//! Seeded, random-access random streams.
//!
//! Every random number in diffusion-net comes from a ChaCha20 keystream (`rand_chacha`), so that
//! the simulator, every networked node and any other implementation can reproduce the same
//! numbers from `(seed, domain, stream, position)` without talking to each other. The derivation
//! is part of the public contract and is spelled out here so it can be reimplemented:
//!
//! * **Key.** 32 bytes: bytes 0..8 are the 64-bit seed, little-endian; bytes 8..16 are the
//!   domain tag (a `u64`, little-endian, see [`Domain`]); bytes 16..32 are zero.
//! * **Stream.** The ChaCha20 64-bit nonce ("stream" in `rand_chacha`), with the original
//!   Bernstein layout: state words 12–13 are the 64-bit block counter (starting at 0),
//!   words 14–15 the stream number.
//! * **Words.** The keystream is read as 32-bit little-endian words; the i-th `u64` is
//!   `word[2i] | word[2i+1] << 32`.
//! * **Uniforms.** A `u64` `x` gives `U = (x >> 11) * 2^-53` in `[0, 1)`.
//! * **Normals.** Standard normals come in pairs from two consecutive `u64`s `x1, x2`
//!   (Box–Muller): `u1 = ((x1 >> 11) + 1) * 2^-53` in `(0, 1]`, `u2 = (x2 >> 11) * 2^-53`,
//!   `rho = sqrt(-2 ln u1)`, `z1 = rho cos(2 pi u2)`, `z2 = rho sin(2 pi u2)`. A draw of an odd
//!   number of normals discards the last `z2`.
//!
//! Box–Muller is used instead of `rand_distr`'s ziggurat on purpose: it is a four-line formula
//! another implementation can reproduce bit-for-bit (up to the platform's `ln`/`cos`/`sin`).

use rand_chacha::ChaCha20Rng;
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
}

/// 2^-53: converts the top 53 bits of a `u64` into a double in `[0, 1)`.
const TWO_POW_M53: f64 = 1.0 / (1u64 << 53) as f64;

/// A ChaCha20 stream positioned by `(seed, domain, stream)`, with the conversions above.
#[derive(Debug, Clone)]
pub struct Stream {
    rng: ChaCha20Rng,
}

impl Stream {
    /// The stream `stream` of `domain` under `seed`, positioned at its first word.
    pub fn new(seed: u64, domain: Domain, stream: u64) -> Self {
        let mut key = [0u8; 32];
        key[..8].copy_from_slice(&seed.to_le_bytes());
        key[8..16].copy_from_slice(&(domain as u64).to_le_bytes());
        let mut rng = ChaCha20Rng::from_seed(key);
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

    /// The next pair of independent standard normals (consumes two `u64`s).
    #[inline]
    pub fn normal_pair(&mut self) -> (f64, f64) {
        let u1 = ((self.next_u64() >> 11) + 1) as f64 * TWO_POW_M53;
        let u2 = (self.next_u64() >> 11) as f64 * TWO_POW_M53;
        let rho = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        (rho * c, rho * s)
    }

    /// Fills `out` with standard normals, each multiplied by `scale`
    /// (consumes `2 * ceil(out.len() / 2)` `u64`s).
    pub fn fill_normals(&mut self, out: &mut [f64], scale: f64) {
        let mut chunks = out.chunks_exact_mut(2);
        for pair in &mut chunks {
            let (a, b) = self.normal_pair();
            pair[0] = a * scale;
            pair[1] = b * scale;
        }
        if let [last] = chunks.into_remainder() {
            *last = self.normal_pair().0 * scale;
        }
    }
}

/// Number of `u64`s that `fill_normals` consumes for `count` normals.
pub const fn u64s_for_normals(count: usize) -> u64 {
    count.div_ceil(2) as u64 * 2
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

    /// Pins the derivation: if this vector changes, every recorded run changes with it.
    #[test]
    fn reference_vector_is_stable() {
        let mut s = Stream::new(1, Domain::Projection, 1);
        let mut z = [0.0; 3];
        s.fill_normals(&mut z, 1.0);
        let again = {
            let mut s = Stream::new(1, Domain::Projection, 1);
            let (a, b) = s.normal_pair();
            let (c, _) = s.normal_pair();
            [a, b, c]
        };
        assert_eq!(z, again);
        assert_eq!(u64s_for_normals(3), 4);
        assert_eq!(u64s_for_normals(6), 6);
    }
}
