//! Which scheme a network runs: [`SchemeKind`] and its compression level [`SchemeLevel`], their
//! names and parsing, the level checks, and what each scheme costs and when it sends (payload
//! bits, messages per iteration, send period, projection rows, default steps).
//!
//! Separate from the payload and the coders: this is the scheme as configuration (scenario
//! files, the control API, the analysis and the stability check use only this), with none of
//! the arithmetic. It runs past 300 lines only because `SchemeKind` answers many questions,
//! one short method each.

use std::fmt;

use super::SchemeName;
use crate::error::ConfigError;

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
        SchemeName::of(self).as_str()
    }

    /// Every scheme name ([`SchemeName::ALL`] as text).
    pub const NAMES: [&'static str; 9] = {
        let mut names = [""; 9];
        let mut i = 0;
        while i < names.len() {
            names[i] = SchemeName::ALL[i].as_str();
            i += 1;
        }
        names
    };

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
        Self::from_level(name.parse()?, level)
    }

    /// The scheme `name` at `level`: its own parameter is required, any other is an error.
    pub fn from_level(name: SchemeName, level: SchemeLevel) -> Result<Self, ConfigError> {
        let need = |value: Option<usize>, key: &str| {
            value.ok_or_else(|| {
                ConfigError::out_of_range(format!("{name} {key}"), "given", "nothing")
            })
        };
        let kind = match name {
            SchemeName::NoCooperation => Self::NoCooperation,
            SchemeName::Full => Self::Full,
            SchemeName::ReducedDim => Self::ReducedDim {
                r: need(level.r, "r")?,
            },
            SchemeName::SingleBitSign => Self::SingleBitSign,
            SchemeName::SingleBitProjection => Self::SingleBitProjection,
            SchemeName::AdaptiveSingleBit => Self::AdaptiveSingleBit,
            SchemeName::QuantizedDifferential => Self::QuantizedDifferential {
                bits: need(level.bits, "bits")?,
            },
            SchemeName::PartialDiffusion => Self::PartialDiffusion {
                coords: need(level.coords, "coords")?,
            },
            SchemeName::BatchedSingleBit => Self::BatchedSingleBit {
                batch: need(level.batch, "batch")?,
            },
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

    /// Numbers in a replica's state ([`Decoder::state`](super::Decoder::state)): `a` (`m`),
    /// plus a step per coordinate for the adaptive schemes, plus the last bit per coordinate
    /// for the delta-modulation ones.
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::projection::Projection;
    use crate::scheme::{Encoder, Payload};
    use proptest::prelude::*;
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
    }
}
