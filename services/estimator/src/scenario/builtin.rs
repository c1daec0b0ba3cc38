//! The built-in scenarios (`paper-fig3`, `paper-fig4`, the frontier ones, `resilience`) and
//! their constants: raw input in code, checked like a file's, apart from reading files.

use crate::scheme::{SchemeKind, SchemeLevel};

use crate::per_node::PerNode;
use crate::resilience::ResilienceBody;
use crate::weights::Combination;

use super::raw::{RawAttack, RawData, RawScenario, RawScheme, RawTopology};
use super::{DEFAULT_SEED, DEFAULT_TRIALS, Scenario};

/// Names of the built-in scenarios.
pub const BUILT_IN: [&str; 6] = [
    "paper-fig3",
    "paper-fig4",
    "frontier",
    "frontier-tracking",
    "frontier-rgg",
    "resilience",
];

impl Scenario {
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
            Combination::ScaledMetropolis { alpha: 0.1 },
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
            Combination::ScaledMetropolis { alpha: 0.1 },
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
            Combination::ScaledMetropolis { alpha: 0.1 },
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
                    resilience: resilient.then_some(ResilienceBody {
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
        combination: Combination::ScaledMetropolis { alpha: 0.1 },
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
    combination: Combination,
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
