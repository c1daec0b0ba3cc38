//! Scenarios: what to simulate, as a TOML file or a built-in.
//!
//! A file is parsed into the raw serde types of `raw` (`deny_unknown_fields` everywhere, so a
//! typo is an error, not a silent default) and then checked into a [`Scenario`]: a connected
//! graph, stochastic weights inside it, positive finite step sizes, `r` in `1..=m`. Only a
//! checked scenario reaches the simulator. `scenarios/paper.toml` in the repository is the
//! commented reference of the format (a test parses it and compares it with `paper-fig3`).

// One idea per file:
// * `raw`: the serde types a file parses into, unchecked;
// * `validate`: the checks from raw input to a `Scenario`, and the defaults of a file;
// * `builtin`: the built-in scenarios and their constants;
// * `tests`: parsing and checking files, the shipped files against the built-ins.

mod builtin;
mod raw;
#[cfg(test)]
mod tests;
mod validate;

pub use builtin::{
    BUILT_IN, FRONTIER_DRIFT, FRONTIER_ITERATIONS, FRONTIER_RGG_ITERATIONS, FRONTIER_RGG_TRIALS,
    PAPER_FIG3_ITERATIONS, PAPER_FIG4_ITERATIONS, RESILIENCE_ITERATIONS, RESILIENCE_SCHEMES,
};
pub use validate::{DEFAULT_ITERATIONS, DEFAULT_SEED, DEFAULT_TRIALS};

use std::path::Path;

use crate::attack::Attack;
use crate::data::DataSpec;
use crate::error::ConfigError;
use crate::network::SchemeSpec;
use crate::topology::Topology;
use crate::weights::CombinationWeights;
use raw::RawScenario;

/// A checked scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    pub name: String,
    pub iterations: u64,
    pub trials: u64,
    /// Trial `r` (0-based) runs with seed `seed + r`.
    pub seed: u64,
    pub topology: Topology,
    pub weights: CombinationWeights,
    pub data: DataSpec,
    pub schemes: Vec<SchemeSpec>,
    /// Compromised nodes (red-team runs; `None`: every node honest).
    pub attack: Option<Attack>,
}

impl Scenario {
    /// A built-in name or a path to a TOML file.
    pub fn load(name_or_path: &str) -> Result<Self, ConfigError> {
        match name_or_path {
            "paper-fig3" => Ok(Self::paper_fig3()),
            "paper-fig4" => Ok(Self::paper_fig4()),
            "frontier" => Ok(Self::frontier()),
            "frontier-tracking" => Ok(Self::frontier_tracking()),
            "frontier-rgg" => Ok(Self::frontier_rgg()),
            "resilience" => Ok(Self::resilience()),
            other if other.ends_with(".toml") || Path::new(other).exists() => {
                let text = std::fs::read_to_string(other).map_err(|e| ConfigError::Io {
                    path: other.to_string(),
                    reason: e.to_string(),
                })?;
                let stem = Path::new(other)
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "scenario".into());
                Self::from_toml(&text, other, &stem)
            }
            other => Err(ConfigError::UnknownScenario(other.to_string())),
        }
    }

    /// Parses and checks TOML text; `origin` names it in errors, `default_name` is used when
    /// the file has no `name`.
    pub fn from_toml(text: &str, origin: &str, default_name: &str) -> Result<Self, ConfigError> {
        let raw: RawScenario = toml::from_str(text).map_err(|e| parse_error(text, origin, &e))?;
        raw.validate(default_name)
    }

    pub fn nodes(&self) -> usize {
        self.topology.len()
    }

    pub fn dimension(&self) -> usize {
        self.data.dimension
    }

    /// The scheme labels, in order (the CSV columns).
    pub fn labels(&self) -> Vec<String> {
        self.schemes.iter().map(|s| s.label.clone()).collect()
    }
}

/// Converts a TOML error into a one-line message with its line and column.
fn parse_error(text: &str, origin: &str, e: &toml::de::Error) -> ConfigError {
    let location = match e.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let col = before.rsplit('\n').next().map_or(0, str::len) + 1;
            format!("{origin}, line {line}, column {col}")
        }
        None => origin.to_string(),
    };
    ConfigError::Parse {
        location,
        message: e.message().replace('\n', " ").trim().to_string(),
    }
}
