//! Typed errors of the estimation core.
//!
//! Every message is one line and names the offending value with user-facing (1-based) node ids,
//! so the command line and the control API can show it as it is.

use thiserror::Error;

/// A configuration that cannot be run: rejected before anything starts.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ConfigError {
    #[error("unknown scenario `{0}` (built-in: paper-fig3, paper-fig4; or a path to a .toml file)")]
    UnknownScenario(String),
    #[error("cannot read scenario file {path}: {reason}")]
    Io { path: String, reason: String },
    #[error("{location}: {message}")]
    Parse { location: String, message: String },
    #[error("{what} must be {expected}, got {value}")]
    OutOfRange {
        what: String,
        expected: &'static str,
        value: String,
    },
    #[error("{what} has {got} entries, expected {expected}")]
    WrongLength {
        what: String,
        expected: usize,
        got: usize,
    },
    #[error("edge {a}-{b} names a node outside 1..={nodes}")]
    EdgeOutOfRange { a: usize, b: usize, nodes: usize },
    #[error("edge {0}-{0} is a self-loop (self-weights are implied)")]
    SelfLoop(usize),
    #[error(
        "the graph is disconnected: {components} components (node {first_unreached} cannot be reached from node 1)"
    )]
    Disconnected {
        components: usize,
        first_unreached: usize,
    },
    #[error("combination matrix row {row} sums to {sum}, not 1")]
    NotStochastic { row: usize, sum: f64 },
    #[error("combination weight ({row},{col}) = {value} is negative or not finite")]
    BadWeight { row: usize, col: usize, value: f64 },
    #[error("combination weight ({row},{col}) = {value} links nodes that are not neighbours")]
    WeightOutsideGraph { row: usize, col: usize, value: f64 },
    #[error("reduced-dim r = {r} must be in 1..={m} (the dimension m)")]
    RankOutOfRange { r: usize, m: usize },
    #[error("two schemes are both named `{0}` (set `label` on one of them)")]
    DuplicateLabel(String),
    #[error("a scenario needs at least one scheme")]
    NoSchemes,
    #[error(
        "unknown scheme `{0}` (known: no-cooperation, full, reduced-dim, single-bit-sign, single-bit-projection, adaptive-single-bit, quantized-differential, partial-diffusion, batched-single-bit)"
    )]
    UnknownScheme(String),
    #[error("resilience of {label}: {reason}")]
    Resilience { label: String, reason: String },
}

impl ConfigError {
    /// A value outside its allowed range.
    pub fn out_of_range(
        what: impl Into<String>,
        expected: &'static str,
        value: impl ToString,
    ) -> Self {
        Self::OutOfRange {
            what: what.into(),
            expected,
            value: value.to_string(),
        }
    }

    /// `values` holds one value per node (`n`), each positive and finite (step sizes).
    pub fn check_per_node(what: &str, values: &[f64], n: usize) -> Result<(), Self> {
        if values.len() != n {
            return Err(Self::WrongLength {
                what: what.to_string(),
                expected: n,
                got: values.len(),
            });
        }
        match values
            .iter()
            .enumerate()
            .find(|(_, x)| !(x.is_finite() && **x > 0.0))
        {
            Some((k, x)) => Err(Self::out_of_range(
                format!("{what} of node {}", k + 1),
                "positive and finite",
                x,
            )),
            None => Ok(()),
        }
    }
}

/// A compressed update that a decoder refuses; the replica is left unchanged.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum DecodeError {
    #[error("payload is for scheme {got}, the decoder runs {expected}")]
    WrongScheme {
        expected: &'static str,
        got: &'static str,
    },
    #[error("payload has {got} values, expected {expected}")]
    WrongDimension { expected: usize, got: usize },
    #[error("payload holds a NaN or infinite value")]
    NotFinite,
    #[error("payload is of compression level {got}, the decoder runs {expected}")]
    WrongLevel { expected: usize, got: usize },
    #[error("quantization level {level} does not fit in {bits} bits")]
    LevelOutOfRange { level: u16, bits: usize },
    #[error("replica state has a step outside its bounds or a last bit other than -1, 0, 1")]
    BadState,
    #[error("payload holds a value beyond the network's bound (limits.max_abs_value)")]
    BeyondBound,
}
