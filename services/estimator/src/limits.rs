//! What a node accepts from the network: bounds on values, sequence numbers and versions.
//!
//! Every message a node receives is hostile until checked. The wire layer refuses what is
//! malformed (NaN, oversize, id 0); these bounds refuse what is well formed but implausible,
//! whatever the transport (so they hold on a plaintext network, and against a neighbour that
//! holds a valid certificate but lies):
//!
//! * **values**: a payload, keyframe or snapshot value beyond [`InputLimits::max_abs_value`]
//!   is refused like NaN. The default (`1e4`) is far above any estimate the data model gives
//!   (`w_o ~ N(0, I)`) and above the adaptive schemes' step bound (`1e3`), so one forged update
//!   cannot throw a neighbour's estimate to `1e6` (a *plausible* lie is the resilient
//!   combination's to catch).
//! * **sequence numbers**: a neighbour's update or snapshot more than
//!   [`InputLimits::max_seq_jump`] iterations past the last one applied, or above
//!   [`MAX_SEQ`] at all, is refused and counted; it never moves the replica.
//! * **versions**: a configuration more than [`InputLimits::max_version_jump`] versions past
//!   the newest one a node knows is refused (a forged `u64::MAX` cannot take a network over).
//!
//! One bad message never freezes a replica: a replica that has refused
//! [`RECOVER_AFTER`] updates or snapshots in a row as stale or implausible (nothing accepted in
//! between) is behind something it cannot trust (a lie that moved it ahead, a neighbour that
//! restarted unseen, a long partition) and starts over from its sender's next snapshot, as
//! after a restart.
//!
//! Every check uses checked or saturating arithmetic: nothing from the input can overflow.

use serde::Deserialize;

use crate::error::ConfigError;
use crate::scheme::Payload;

/// No sequence number (iteration) above this is accepted: `2^48`, about 8900 years at 1 kHz,
/// so `seq + 1` and sums of counts can never overflow.
pub const MAX_SEQ: u64 = 1 << 48;

/// The default of [`InputLimits::max_version_jump`] (the control service numbers its versions
/// within it too).
pub const DEFAULT_MAX_VERSION_JUMP: u64 = 1_000_000;

/// Refusals in a row (stale or implausible, nothing accepted in between) after which a replica starts
/// over from its sender's next snapshot.
pub const RECOVER_AFTER: u32 = 16;

/// The bounds of the module docs (network file `[limits]`; defaults in [`Default`]).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InputLimits {
    /// Largest magnitude of a received value (payload, keyframe, snapshot).
    pub max_abs_value: f64,
    /// Largest step of a neighbour's sequence number past the last one applied.
    pub max_seq_jump: u64,
    /// Largest step of a configuration version past the newest known.
    pub max_version_jump: u64,
}

impl Default for InputLimits {
    fn default() -> Self {
        Self {
            max_abs_value: 1e4,
            max_seq_jump: 1_000_000,
            max_version_jump: DEFAULT_MAX_VERSION_JUMP,
        }
    }
}

impl InputLimits {
    /// Checks the bounds themselves: a positive finite value bound, non-zero jumps.
    pub fn check(&self) -> Result<(), ConfigError> {
        if !(self.max_abs_value.is_finite() && self.max_abs_value > 0.0) {
            return Err(ConfigError::out_of_range(
                "limits.max_abs_value",
                "positive and finite",
                self.max_abs_value,
            ));
        }
        if self.max_seq_jump == 0 {
            return Err(ConfigError::out_of_range(
                "limits.max_seq_jump",
                "at least 1",
                0,
            ));
        }
        if self.max_version_jump == 0 {
            return Err(ConfigError::out_of_range(
                "limits.max_version_jump",
                "at least 1",
                0,
            ));
        }
        Ok(())
    }

    /// Whether every value is within [`max_abs_value`](Self::max_abs_value) (NaN is not).
    pub fn values_ok(&self, values: &[f64]) -> bool {
        values.iter().all(|x| x.abs() <= self.max_abs_value)
    }

    /// Whether the real values a payload carries are within bounds.
    pub fn payload_ok(&self, payload: &Payload) -> bool {
        match payload {
            Payload::Estimate(v) | Payload::Projected(v) | Payload::Partial(v) => self.values_ok(v),
            _ => true,
        }
    }

    /// Whether `seq` is a plausible next sequence number of a sender whose last one applied
    /// is `applied` (`None`: nothing applied yet, any seq up to [`MAX_SEQ`]).
    pub fn seq_ok(&self, applied: Option<u64>, seq: u64) -> bool {
        seq <= MAX_SEQ && applied.is_none_or(|a| seq <= a.saturating_add(self.max_seq_jump))
    }

    /// Whether configuration `version` is plausible for a node whose newest known version is
    /// `newest`.
    pub fn version_ok(&self, newest: u64, version: u64) -> bool {
        version <= newest.saturating_add(self.max_version_jump)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds() {
        let l = InputLimits::default();
        assert!(l.values_ok(&[1e4, -1e4, 0.0]));
        assert!(!l.values_ok(&[1e4 + 1.0]));
        assert!(!l.values_ok(&[f64::NAN]));
        assert!(!l.payload_ok(&Payload::Estimate(vec![0.0, 1e6])));
        assert!(l.payload_ok(&Payload::SignBit(true)));
        assert!(l.seq_ok(None, MAX_SEQ));
        assert!(!l.seq_ok(None, MAX_SEQ + 1));
        assert!(!l.seq_ok(None, u64::MAX));
        assert!(l.seq_ok(Some(10), 10 + 1_000_000));
        assert!(!l.seq_ok(Some(10), 11 + 1_000_000));
        assert!(!l.seq_ok(Some(u64::MAX), u64::MAX));
        assert!(l.version_ok(u64::MAX, u64::MAX));
        assert!(l.version_ok(3, 1_000_003));
        assert!(!l.version_ok(3, 1_000_004));
        assert!(!l.version_ok(0, u64::MAX));
        l.check().unwrap();
        for bad in [
            InputLimits {
                max_abs_value: f64::INFINITY,
                ..l
            },
            InputLimits {
                max_abs_value: 0.0,
                ..l
            },
            InputLimits {
                max_seq_jump: 0,
                ..l
            },
            InputLimits {
                max_version_jump: 0,
                ..l
            },
        ] {
            assert!(bad.check().is_err(), "{bad:?}");
        }
    }
}
