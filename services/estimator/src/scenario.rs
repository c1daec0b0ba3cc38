//! Scenarios: what to simulate, as a TOML file or a built-in.
//!
//! A file is parsed into the raw serde types below (`deny_unknown_fields` everywhere, so a
//! typo is an error, not a silent default) and then checked into a [`Scenario`]: a connected
//! graph, stochastic weights inside it, positive finite step sizes, `r` in `1..=m`. Only a
//! checked scenario reaches the simulator. `scenarios/paper.toml` in the repository is the
//! commented reference of the format (a test parses it and compares it with `paper-fig3`).

use std::path::Path;

use serde::Deserialize;

use crate::attack::{Attack, AttackModel};
use crate::data::{DataSpec, NoiseSpec, TargetSpec};
use crate::error::ConfigError;
use crate::network::SchemeSpec;
use crate::resilience::{DEFAULT_WINDOW, Resilience};
use crate::scheme::{SchemeKind, SchemeLevel};
use crate::topology::Topology;
use crate::weights::{CombinationRule, CombinationWeights};

/// Names of the built-in scenarios.
pub const BUILT_IN: [&str; 6] = [
    "paper-fig3",
    "paper-fig4",
    "frontier",
    "frontier-tracking",
    "frontier-rgg",
    "resilience",
];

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

    /// The paper's Fig. 3: the five schemes with the paper's settings.
    pub fn paper_fig3() -> Self {
        paper(
            "paper-fig3",
            PAPER_FIG3_ITERATIONS,
            vec![
                RawScheme::paper("no-cooperation", None),
                RawScheme::paper("full", None),
                RawScheme::paper("reduced-dim", Some(1)),
                RawScheme::paper("single-bit-sign", None),
                RawScheme::paper("single-bit-projection", None),
            ],
            None,
        )
    }

    /// The paper's Fig. 4: reduced dimension with r = 1..=6 against full diffusion.
    pub fn paper_fig4() -> Self {
        let mut schemes = vec![RawScheme::paper("full", None)];
        schemes.extend((1..=6).map(|r| RawScheme::paper("reduced-dim", Some(r))));
        paper("paper-fig4", PAPER_FIG4_ITERATIONS, schemes, None)
    }

    /// The bits/quality frontier on the paper's network and data: `full` and the paper's
    /// compressed schemes against the schemes beyond the paper, all with the paper's `mu`.
    pub fn frontier() -> Self {
        frontier(
            "frontier",
            FRONTIER_ITERATIONS,
            DEFAULT_TRIALS,
            RawTopology::Paper {},
            RawCombination::ScaledMetropolis { alpha: 0.1 },
            RawData::default(),
        )
    }

    /// [`frontier`](Self::frontier) tracking a random-walk `w_o` (drift 0.002 per entry and
    /// iteration): a steady state set by how fast each scheme follows.
    pub fn frontier_tracking() -> Self {
        frontier(
            "frontier-tracking",
            FRONTIER_ITERATIONS,
            DEFAULT_TRIALS,
            RawTopology::Paper {},
            RawCombination::ScaledMetropolis { alpha: 0.1 },
            RawData {
                drift: FRONTIER_DRIFT,
                ..RawData::default()
            },
        )
    }

    /// The frontier on a 100-node random geometric network (radius 0.2 in the unit square)
    /// with `m = 10` and the paper's weights (`0.1 / max(n_i, n_k)`).
    pub fn frontier_rgg() -> Self {
        frontier(
            "frontier-rgg",
            FRONTIER_RGG_ITERATIONS,
            FRONTIER_RGG_TRIALS,
            RawTopology::RandomGeometric {
                nodes: 100,
                radius: 0.2,
                seed: 0,
            },
            RawCombination::ScaledMetropolis { alpha: 0.1 },
            RawData {
                dimension: 10,
                ..RawData::default()
            },
        )
    }

    /// Resilient diffusion on the paper network: `full`, `reduced-dim-r1`,
    /// `adaptive-single-bit` and `quantized-differential-b2`, each without and with
    /// resilience (`F = 1`, `W = 100`), under a `falsify` attacker (node 3, toward `-w_o`
    /// from iteration 500 on).
    pub fn resilience() -> Self {
        let mut schemes = Vec::new();
        for (name, level) in RESILIENCE_SCHEMES {
            for resilient in [false, true] {
                let kind = SchemeKind::parse_level(name, level).expect("a known scheme");
                schemes.push(RawScheme {
                    r: level.r,
                    bits: level.bits,
                    label: resilient.then(|| format!("{kind}+resilient")),
                    resilience: resilient.then_some(RawResilience {
                        exclude: 1,
                        window: None,
                    }),
                    ..RawScheme::paper(name, None)
                });
            }
        }
        paper(
            "resilience",
            RESILIENCE_ITERATIONS,
            schemes,
            Some(RawAttack {
                nodes: vec![3],
                model: "falsify".into(),
                start: Some(500),
                strength: None,
                target: None,
            }),
        )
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

/// A built-in scenario on the paper's network and data (and `attack`, if any).
fn paper(
    name: &str,
    iterations: u64,
    schemes: Vec<RawScheme>,
    attack: Option<RawAttack>,
) -> Scenario {
    RawScenario {
        name: Some(name.to_string()),
        iterations: Some(iterations),
        trials: Some(DEFAULT_TRIALS),
        seed: Some(DEFAULT_SEED),
        topology: RawTopology::Paper {},
        combination: RawCombination::ScaledMetropolis { alpha: 0.1 },
        data: RawData::default(),
        scheme: schemes,
        attack,
    }
    .validate(name)
    .expect("the paper scenarios are valid")
}

fn frontier(
    name: &str,
    iterations: u64,
    trials: u64,
    topology: RawTopology,
    combination: RawCombination,
    data: RawData,
) -> Scenario {
    let scheme = |name: &str, level: SchemeLevel| RawScheme {
        r: level.r,
        bits: level.bits,
        coords: level.coords,
        batch: level.batch,
        ..RawScheme::paper(name, None)
    };
    let none = SchemeLevel::default();
    RawScenario {
        name: Some(name.to_string()),
        iterations: Some(iterations),
        trials: Some(trials),
        seed: Some(DEFAULT_SEED),
        topology,
        combination,
        data,
        scheme: vec![
            scheme("full", none),
            scheme("reduced-dim", SchemeLevel { r: Some(1), ..none }),
            scheme("single-bit-sign", none),
            scheme("single-bit-projection", none),
            scheme(
                "partial-diffusion",
                SchemeLevel {
                    coords: Some(1),
                    ..none
                },
            ),
            scheme(
                "quantized-differential",
                SchemeLevel {
                    bits: Some(2),
                    ..none
                },
            ),
            scheme("adaptive-single-bit", none),
            scheme(
                "batched-single-bit",
                SchemeLevel {
                    batch: Some(4),
                    ..none
                },
            ),
            scheme(
                "batched-single-bit",
                SchemeLevel {
                    batch: Some(16),
                    ..none
                },
            ),
        ],
        attack: None,
    }
    .validate(name)
    .expect("the frontier scenarios are valid")
}

/// The schemes of the built-in `resilience` scenario.
pub const RESILIENCE_SCHEMES: [(&str, SchemeLevel); 4] = [
    (
        "full",
        SchemeLevel {
            r: None,
            bits: None,
            coords: None,
            batch: None,
        },
    ),
    (
        "reduced-dim",
        SchemeLevel {
            r: Some(1),
            bits: None,
            coords: None,
            batch: None,
        },
    ),
    (
        "adaptive-single-bit",
        SchemeLevel {
            r: None,
            bits: None,
            coords: None,
            batch: None,
        },
    ),
    (
        "quantized-differential",
        SchemeLevel {
            r: None,
            bits: Some(2),
            coords: None,
            batch: None,
        },
    ),
];
/// Iterations of the `resilience` scenario (the single-bit schemes settle within them).
pub const RESILIENCE_ITERATIONS: u64 = 8_000;

/// Iterations of the frontier scenarios on the paper network (the paper's single-bit schemes
/// settle within them).
pub const FRONTIER_ITERATIONS: u64 = 10_000;
/// Random-walk drift of `frontier-tracking`.
pub const FRONTIER_DRIFT: f64 = 0.002;
/// Iterations and trials of `frontier-rgg` (100 nodes: fewer trials, the network averages).
pub const FRONTIER_RGG_ITERATIONS: u64 = 3000;
pub const FRONTIER_RGG_TRIALS: u64 = 20;

/// Iterations of `paper-fig3`: enough for the slowest scheme (single-bit-sign) to settle.
pub const PAPER_FIG3_ITERATIONS: u64 = 10_000;
/// Iterations of `paper-fig4`: every reduced-dim rank settles within a few hundred.
pub const PAPER_FIG4_ITERATIONS: u64 = 2_000;
/// Defaults of files that leave them out.
pub const DEFAULT_ITERATIONS: u64 = 3000;
pub const DEFAULT_TRIALS: u64 = 100;
pub const DEFAULT_SEED: u64 = 1;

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

/// A value for every node, or one value per node.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
enum PerNode {
    All(f64),
    Each(Vec<f64>),
}

impl PerNode {
    fn expand(&self, what: &str, n: usize) -> Result<Vec<f64>, ConfigError> {
        let v = match self {
            Self::All(x) => vec![*x; n],
            Self::Each(v) if v.len() == n => v.clone(),
            Self::Each(v) => {
                return Err(ConfigError::WrongLength {
                    what: what.to_string(),
                    expected: n,
                    got: v.len(),
                });
            }
        };
        for (k, x) in v.iter().enumerate() {
            if !(x.is_finite() && *x > 0.0) {
                let what = if matches!(self, Self::All(_)) {
                    what.to_string()
                } else {
                    format!("{what} of node {}", k + 1)
                };
                return Err(ConfigError::out_of_range(what, "positive and finite", x));
            }
        }
        Ok(v)
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    name: Option<String>,
    iterations: Option<u64>,
    trials: Option<u64>,
    seed: Option<u64>,
    topology: RawTopology,
    combination: RawCombination,
    #[serde(default)]
    data: RawData,
    scheme: Vec<RawScheme>,
    attack: Option<RawAttack>,
}

/// `[attack]`: the compromised nodes of a red-team run.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAttack {
    nodes: Vec<usize>,
    model: String,
    start: Option<u64>,
    strength: Option<f64>,
    target: Option<Vec<f64>>,
}

/// A scheme's `resilience = { exclude = F, window = W }`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawResilience {
    exclude: usize,
    window: Option<usize>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
enum RawTopology {
    /// The paper's 7-node graph. (Empty struct variants, not unit variants: serde ignores
    /// unknown fields next to the tag of a unit variant.)
    Paper {},
    Edges {
        nodes: usize,
        edges: Vec<[usize; 2]>,
    },
    Ring {
        nodes: usize,
    },
    Grid {
        rows: usize,
        cols: usize,
    },
    RandomGeometric {
        nodes: usize,
        radius: f64,
        #[serde(default)]
        seed: u64,
    },
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "rule", rename_all = "kebab-case", deny_unknown_fields)]
enum RawCombination {
    ScaledMetropolis { alpha: f64 },
    Metropolis {},
    Uniform {},
    RelativeDegree {},
    Matrix { rows: Vec<Vec<f64>> },
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RawData {
    dimension: usize,
    regressor_variance: f64,
    noise_scale: f64,
    beta: RawDraw,
    target: RawDraw,
    drift: f64,
}

impl Default for RawData {
    fn default() -> Self {
        Self {
            dimension: 6,
            regressor_variance: 0.1,
            noise_scale: 0.1,
            beta: RawDraw::Named("uniform".into()),
            target: RawDraw::Named("gaussian".into()),
            drift: 0.0,
        }
    }
}

/// A named distribution (`"uniform"`, `"gaussian"`) or fixed values.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
enum RawDraw {
    Named(String),
    Values(Vec<f64>),
}

impl RawDraw {
    /// `None` for the distribution called `name` (`named` describes the accepted forms); the
    /// values otherwise, checked to have `len` entries that are finite and pass `ok`
    /// (described by `expected`).
    fn resolve(
        self,
        what: &str,
        (name, named): (&str, &'static str),
        len: usize,
        expected: &'static str,
        ok: impl Fn(f64) -> bool,
    ) -> Result<Option<Vec<f64>>, ConfigError> {
        match self {
            Self::Named(s) if s == name => Ok(None),
            Self::Named(s) => Err(ConfigError::out_of_range(what, named, s)),
            Self::Values(v) if v.len() != len => Err(ConfigError::WrongLength {
                what: what.to_string(),
                expected: len,
                got: v.len(),
            }),
            Self::Values(v) => match v.iter().find(|&&x| !(x.is_finite() && ok(x))) {
                Some(bad) => Err(ConfigError::out_of_range(what, expected, bad)),
                None => Ok(Some(v)),
            },
        }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScheme {
    name: String,
    label: Option<String>,
    r: Option<usize>,
    bits: Option<usize>,
    coords: Option<usize>,
    batch: Option<usize>,
    mu: PerNode,
    sigma: Option<PerNode>,
    projection_std: Option<f64>,
    resilience: Option<RawResilience>,
}

impl RawScheme {
    /// A scheme with the paper's settings.
    fn paper(name: &str, r: Option<usize>) -> Self {
        Self {
            name: name.to_string(),
            label: None,
            r,
            bits: None,
            coords: None,
            batch: None,
            mu: PerNode::All(if name == "no-cooperation" { 0.03 } else { 0.3 }),
            sigma: None,
            projection_std: None,
            resilience: None,
        }
    }
}

impl RawScenario {
    fn validate(self, default_name: &str) -> Result<Scenario, ConfigError> {
        let topology = match self.topology {
            RawTopology::Paper {} => Topology::paper(),
            RawTopology::Edges { nodes, edges } => Topology::from_edges(nodes, &edges)?,
            RawTopology::Ring { nodes } => Topology::ring(nodes)?,
            RawTopology::Grid { rows, cols } => Topology::grid(rows, cols)?,
            RawTopology::RandomGeometric {
                nodes,
                radius,
                seed,
            } => Topology::random_geometric(nodes, radius, seed)?,
        };
        let n = topology.len();
        let rule = match self.combination {
            RawCombination::ScaledMetropolis { alpha } => {
                CombinationRule::ScaledMetropolis { alpha }
            }
            RawCombination::Metropolis {} => CombinationRule::Metropolis,
            RawCombination::Uniform {} => CombinationRule::Uniform,
            RawCombination::RelativeDegree {} => CombinationRule::RelativeDegree,
            RawCombination::Matrix { rows } => CombinationRule::Matrix(rows),
        };
        let weights = CombinationWeights::new(&rule, &topology)?;
        let data = self.data.validate(n)?;
        let m = data.dimension;
        if self.scheme.is_empty() {
            return Err(ConfigError::NoSchemes);
        }
        let attack = match self.attack {
            Some(raw) => Some(Attack::new(
                &raw.nodes,
                AttackModel::parse(&raw.model)?,
                raw.start.unwrap_or(1),
                raw.strength.unwrap_or(1.0),
                raw.target,
                n,
                m,
            )?),
            None => None,
        };
        // the nodes a resilience setting protects: the honest ones
        let honest_degrees: Vec<(usize, usize)> = (0..n)
            .filter(|&k| attack.as_ref().is_none_or(|a| !a.attacks(k)))
            .map(|k| (k, weights.neighbour_weights(k).len()))
            .collect();
        let mut schemes: Vec<SchemeSpec> = Vec::new();
        for raw in self.scheme {
            let kind = SchemeKind::parse_level(
                &raw.name,
                SchemeLevel {
                    r: raw.r,
                    bits: raw.bits,
                    coords: raw.coords,
                    batch: raw.batch,
                },
            )?;
            kind.check(m)?;
            let (paper_sigma, paper_std) = kind.default_reconstruction();
            let label = raw.label.unwrap_or_else(|| kind.to_string());
            let mu = raw.mu.expand(&format!("mu of {label}"), n)?;
            let sigma = raw
                .sigma
                .unwrap_or(PerNode::All(paper_sigma))
                .expand(&format!("sigma of {label}"), n)?;
            let projection_std = raw.projection_std.unwrap_or(paper_std);
            if !(projection_std.is_finite() && projection_std > 0.0) {
                return Err(ConfigError::out_of_range(
                    format!("projection_std of {label}"),
                    "positive and finite",
                    projection_std,
                ));
            }
            if schemes.iter().any(|s| s.label == label) {
                return Err(ConfigError::DuplicateLabel(label));
            }
            let resilience = match raw.resilience {
                Some(r) => Resilience {
                    exclude: r.exclude,
                    window: r.window.unwrap_or(DEFAULT_WINDOW),
                },
                None => Resilience::default(),
            };
            resilience
                .check(honest_degrees.iter().copied())
                .map_err(|e| ConfigError::Resilience {
                    label: label.clone(),
                    reason: e.to_string(),
                })?;
            schemes.push(SchemeSpec {
                label,
                kind,
                mu,
                sigma,
                projection_std,
                resilience,
            });
        }
        let iterations = self.iterations.unwrap_or(DEFAULT_ITERATIONS);
        let trials = self.trials.unwrap_or(DEFAULT_TRIALS);
        if iterations == 0 {
            return Err(ConfigError::out_of_range("iterations", "at least 1", 0));
        }
        if trials == 0 {
            return Err(ConfigError::out_of_range("trials", "at least 1", 0));
        }
        Ok(Scenario {
            name: self.name.unwrap_or_else(|| default_name.to_string()),
            iterations,
            trials,
            seed: self.seed.unwrap_or(DEFAULT_SEED),
            topology,
            weights,
            data,
            schemes,
            attack,
        })
    }
}

impl RawData {
    fn validate(self, n: usize) -> Result<DataSpec, ConfigError> {
        let m = self.dimension;
        if m == 0 {
            return Err(ConfigError::out_of_range("data.dimension", "at least 1", 0));
        }
        if !(self.regressor_variance.is_finite() && self.regressor_variance > 0.0) {
            return Err(ConfigError::out_of_range(
                "data.regressor_variance",
                "positive and finite",
                self.regressor_variance,
            ));
        }
        if !(self.noise_scale.is_finite() && self.noise_scale >= 0.0) {
            return Err(ConfigError::out_of_range(
                "data.noise_scale",
                "non-negative and finite",
                self.noise_scale,
            ));
        }
        let beta = match self.beta.resolve(
            "data.beta",
            ("uniform", "\"uniform\" or a list"),
            n,
            "non-negative and finite",
            |b| b >= 0.0,
        )? {
            None => NoiseSpec::Uniform,
            Some(v) => NoiseSpec::Fixed(v),
        };
        let target = match self.target.resolve(
            "data.target",
            ("gaussian", "\"gaussian\" or a list"),
            m,
            "finite",
            |_| true,
        )? {
            None => TargetSpec::Gaussian,
            Some(v) => TargetSpec::Fixed(v),
        };
        if !(self.drift.is_finite() && self.drift >= 0.0) {
            return Err(ConfigError::out_of_range(
                "data.drift",
                "non-negative and finite",
                self.drift,
            ));
        }
        Ok(DataSpec {
            dimension: m,
            regressor_variance: self.regressor_variance,
            noise_scale: self.noise_scale,
            beta,
            target,
            drift: self.drift,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PAPER_TOML: &str = include_str!("../../../scenarios/paper.toml");

    #[test]
    fn shipped_paper_file_is_fig3() {
        let s = Scenario::from_toml(PAPER_TOML, "scenarios/paper.toml", "paper").unwrap();
        assert_eq!(s, Scenario::paper_fig3());
    }

    #[test]
    fn shipped_resilience_file_is_the_built_in() {
        let text = include_str!("../../../scenarios/resilience.toml");
        let s = Scenario::from_toml(text, "scenarios/resilience.toml", "resilience").unwrap();
        assert_eq!(s, Scenario::resilience());
        let a = s.attack.as_ref().unwrap();
        assert_eq!((a.nodes.as_slice(), a.start), (&[2][..], 500));
        assert_eq!(s.schemes[1].resilience.exclude, 1);
        assert!(!s.schemes[0].resilience.is_on());
    }

    #[test]
    fn bad_attacks_and_resilience_are_refused() {
        let scheme = "[[scheme]]\nname = \"full\"\nmu = 0.1\n";
        let cases = [
            (
                format!("{BASE}[attack]\nnodes = [9]\nmodel = \"falsify\"\n{scheme}"),
                "attack.nodes must be node ids in 1..=N",
            ),
            (
                format!("{BASE}[attack]\nnodes = [1]\nmodel = \"lie\"\n{scheme}"),
                "attack.model must be one of",
            ),
            (
                format!(
                    "{BASE}[attack]\nnodes = [1]\nmodel = \"falsify\"\nstrength = 2.0\n{scheme}"
                ),
                "(0, 1]",
            ),
            (
                format!("{BASE}[attack]\nnodes = [1]\nmodel = \"falsify\"\nbogus = 1\n{scheme}"),
                "unknown field",
            ),
            (
                format!(
                    "{BASE}[[scheme]]\nname = \"full\"\nmu = 0.1\nresilience = {{ exclude = 2 }}\n"
                ),
                "resilience of full: resilience exclude = 2 leaves node 1 no neighbour",
            ),
            (
                format!(
                    "{BASE}[[scheme]]\nname = \"full\"\nmu = 0.1\nresilience = {{ exclude = 1, window = 0 }}\n"
                ),
                "window must be at least 1",
            ),
        ];
        for (text, want) in cases {
            let e = err(&text);
            assert!(e.contains(want), "{e:?} should contain {want:?}");
            assert!(!e.contains('\n'), "{e:?} is not one line");
        }
        // F is checked against the honest nodes only: on a ring every node has 2 neighbours
        let ok = format!(
            "{BASE}[attack]\nnodes = [2]\nmodel = \"offset\"\n[[scheme]]\nname = \"full\"\nmu = 0.1\nresilience = {{ exclude = 1 }}\n"
        );
        let s = Scenario::from_toml(&ok, "x.toml", "x").unwrap();
        assert_eq!(s.schemes[0].resilience.window, 100);
    }

    #[test]
    fn fig4_has_all_ranks() {
        let s = Scenario::paper_fig4();
        let labels = s.labels();
        assert_eq!(labels[0], "full");
        assert_eq!(labels[6], "reduced-dim-r6");
    }

    fn err(text: &str) -> String {
        Scenario::from_toml(text, "x.toml", "x")
            .unwrap_err()
            .to_string()
    }

    const BASE: &str =
        "[topology]\nkind = \"ring\"\nnodes = 4\n[combination]\nrule = \"metropolis\"\n";

    #[test]
    fn bad_files_give_one_line_errors() {
        let cases = [
            (format!("{BASE}bogus = 1\n[[scheme]]\nname = \"full\"\nmu = 0.1\n"), "unknown field"),
            (format!("{BASE}[[scheme]]\nname = \"full\"\nmu = -0.1\n"), "mu of full must be positive"),
            (format!("{BASE}[[scheme]]\nname = \"reduced-dim\"\nr = 7\nmu = 0.1\n"), "r = 7 must be in 1..=6"),
            (format!("{BASE}[[scheme]]\nname = \"warp\"\nmu = 0.1\n"), "unknown scheme `warp`"),
            (
                format!("{BASE}[[scheme]]\nname = \"full\"\nmu = 0.1\n[[scheme]]\nname = \"full\"\nmu = 0.2\n"),
                "both named `full`",
            ),
            (
                "[topology]\nkind = \"edges\"\nnodes = 4\nedges = [[1, 2], [3, 4]]\n[combination]\nrule = \"uniform\"\n[[scheme]]\nname = \"full\"\nmu = 0.1\n".to_string(),
                "disconnected",
            ),
            (
                "[topology]\nkind = \"edges\"\nnodes = 2\nedges = [[1, 2]]\n[combination]\nrule = \"matrix\"\nrows = [[0.5, 0.6], [0.5, 0.5]]\n[[scheme]]\nname = \"full\"\nmu = 0.1\n".to_string(),
                "row 1 sums to 1.1",
            ),
            (format!("{BASE}[[scheme]]\nname = \"full\"\nmu = [0.1, 0.2]\n"), "mu of full has 2 entries, expected 4"),
            ("not toml at all".to_string(), "x.toml, line 1"),
        ];
        for (text, want) in cases {
            let e = err(&text);
            assert!(e.contains(want), "{e:?} should contain {want:?}");
            assert!(!e.contains('\n'), "{e:?} is not one line");
        }
    }

    #[test]
    fn unknown_names_are_rejected() {
        assert!(matches!(
            Scenario::load("no-such-thing"),
            Err(ConfigError::UnknownScenario(_))
        ));
        assert!(matches!(
            Scenario::load("/nonexistent/x.toml"),
            Err(ConfigError::Io { .. })
        ));
    }
}
