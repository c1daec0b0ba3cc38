//! A scheme as configuration writes it: its name ([`SchemeName`], the one list of the names)
//! and `{name, r | bits | coords | batch}` ([`SchemeBody`]), the form the control API's JSON
//! takes and shows. Scenario files spell the same fields; both parse through
//! [`SchemeKind::parse_level`], so a name or a level means the same everywhere.
//!
//! With the `openapi` feature the types also describe themselves to utoipa (the control API's
//! schema), which is why they live here and not in the control service: one definition.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use super::{SchemeKind, SchemeLevel};
use crate::error::ConfigError;

/// A scheme's name without its level, exactly as files, the API and outputs spell it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "kebab-case")]
pub enum SchemeName {
    NoCooperation,
    Full,
    ReducedDim,
    SingleBitSign,
    SingleBitProjection,
    AdaptiveSingleBit,
    QuantizedDifferential,
    PartialDiffusion,
    BatchedSingleBit,
}

impl SchemeName {
    /// Every scheme, in the order the docs list them.
    pub const ALL: [SchemeName; 9] = [
        Self::NoCooperation,
        Self::Full,
        Self::ReducedDim,
        Self::SingleBitSign,
        Self::SingleBitProjection,
        Self::AdaptiveSingleBit,
        Self::QuantizedDifferential,
        Self::PartialDiffusion,
        Self::BatchedSingleBit,
    ];

    pub const fn as_str(self) -> &'static str {
        match self {
            Self::NoCooperation => "no-cooperation",
            Self::Full => "full",
            Self::ReducedDim => "reduced-dim",
            Self::SingleBitSign => "single-bit-sign",
            Self::SingleBitProjection => "single-bit-projection",
            Self::AdaptiveSingleBit => "adaptive-single-bit",
            Self::QuantizedDifferential => "quantized-differential",
            Self::PartialDiffusion => "partial-diffusion",
            Self::BatchedSingleBit => "batched-single-bit",
        }
    }

    pub const fn of(kind: SchemeKind) -> Self {
        match kind {
            SchemeKind::NoCooperation => Self::NoCooperation,
            SchemeKind::Full => Self::Full,
            SchemeKind::ReducedDim { .. } => Self::ReducedDim,
            SchemeKind::SingleBitSign => Self::SingleBitSign,
            SchemeKind::SingleBitProjection => Self::SingleBitProjection,
            SchemeKind::AdaptiveSingleBit => Self::AdaptiveSingleBit,
            SchemeKind::QuantizedDifferential { .. } => Self::QuantizedDifferential,
            SchemeKind::PartialDiffusion { .. } => Self::PartialDiffusion,
            SchemeKind::BatchedSingleBit { .. } => Self::BatchedSingleBit,
        }
    }
}

impl fmt::Display for SchemeName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for SchemeName {
    type Err = ConfigError;

    fn from_str(name: &str) -> Result<Self, ConfigError> {
        Self::ALL
            .into_iter()
            .find(|n| n.as_str() == name)
            .ok_or_else(|| ConfigError::UnknownScheme(name.to_string()))
    }
}

/// A scheme in JSON: `{"name": "reduced-dim", "r": 2}`. Each scheme with a compression
/// level takes exactly its own parameter: `r` for `reduced-dim`, `bits` for
/// `quantized-differential`, `coords` for `partial-diffusion`, `batch` for
/// `batched-single-bit`; any other parameter is refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct SchemeBody {
    pub name: SchemeName,
    /// Rank of the projection, `1..=m`: required for `reduced-dim`, refused for the others.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(minimum = 1))]
    pub r: Option<usize>,
    /// Bits per coordinate, `2..=16`: required for `quantized-differential`, refused for the
    /// others.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(minimum = 2, maximum = 16))]
    pub bits: Option<usize>,
    /// Coordinates sent per iteration, `1..=m`: required for `partial-diffusion`, refused for
    /// the others.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(minimum = 1))]
    pub coords: Option<usize>,
    /// Bits sent per message (one per iteration, sent every `batch` iterations), `1..=1024`:
    /// required for `batched-single-bit`, refused for the others.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(minimum = 1, maximum = 1024))]
    pub batch: Option<usize>,
}

impl SchemeBody {
    pub fn of(kind: SchemeKind) -> Self {
        let SchemeLevel {
            r,
            bits,
            coords,
            batch,
        } = SchemeLevel::of(kind);
        Self {
            name: SchemeName::of(kind),
            r,
            bits,
            coords,
            batch,
        }
    }

    /// The level as the estimator takes it.
    pub fn level(&self) -> SchemeLevel {
        SchemeLevel {
            r: self.r,
            bits: self.bits,
            coords: self.coords,
            batch: self.batch,
        }
    }

    /// The estimator's scheme (parsed by [`SchemeKind::parse_level`], so the names agree): the
    /// scheme's own parameter is required, any other refused. The range of the level needs
    /// `m` and is checked by [`SchemeKind::check`].
    pub fn kind(&self) -> Result<SchemeKind, ConfigError> {
        SchemeKind::from_level(self.name, self.level())
    }
}
