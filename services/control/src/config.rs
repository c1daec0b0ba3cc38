//! The network configuration the control API holds, and the changes a client can ask for.
//!
//! A [`NetworkConfig`] is everything about a running network that may change at runtime: the
//! exchange scheme (and its compression level: `r`, `bits`, `coords` or `batch`), every
//! node's step sizes `mu_k` and `sigma_k`, the projection std, the combination rule or
//! matrix, the resilience and the revoked identities. What may *not* change at runtime (the graph, the data model, `m`) stays in the
//! [`Scenario`] the network was started from. A config is only ever distributed as a
//! [`Versioned`] of a [`ValidConfig`](crate::ValidConfig): parsing here checks shapes,
//! [`crate::validate`] checks meaning.
//!
//! The JSON forms are the scenario TOML's, the same types ([`SchemeBody`], [`Combination`],
//! [`PerNode`], [`ResilienceBody`], defined once in the estimator): scheme names are
//! [`SchemeName`], the combination is tagged by `rule` with kebab-case rule names, and a
//! per-node value is either one number for every node or an array of `N`. Request types carry
//! `deny_unknown_fields`, so a typo is an error rather than a silent no-op.

use std::collections::BTreeSet;
use std::fmt;
use std::marker::PhantomData;

use diffusion_estimator::resilience::Resilience;
use diffusion_estimator::scheme::SchemeKind;
use diffusion_estimator::{ConfigError, Scenario};
use serde::de::value::MapAccessDeserializer;
use serde::de::{MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize};
use thiserror::Error;
use utoipa::ToSchema;

// The forms the API shares with scenario files are the estimator's own (with its `openapi`
// feature they describe themselves to the API's schema): one definition of each.
pub use diffusion_estimator::per_node::PerNode;
pub use diffusion_estimator::resilience::ResilienceBody;
pub use diffusion_estimator::scheme::{SchemeBody, SchemeName};
pub use diffusion_estimator::weights::{Combination, LinkWeight};

/// A value tagged with the configuration version it belongs to. Version 0 is the
/// configuration the network was started with; every accepted change adds 1.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Versioned<T> {
    pub version: u64,
    pub config: T,
}

/// The runtime-changeable configuration of a whole network (node `k` is index `k - 1`).
#[derive(Debug, Clone, PartialEq)]
pub struct NetworkConfig {
    pub scheme: SchemeKind,
    /// LMS step size `mu_k`, `N` values.
    pub mu: Vec<f64>,
    /// Reconstruction step size `sigma_k` of sender `k`, `N` values (used by `reduced-dim` and
    /// `single-bit-sign`; the initial step of the adaptive schemes `adaptive-single-bit`,
    /// `quantized-differential` and `batched-single-bit`; kept for the others).
    pub sigma: Vec<f64>,
    /// Standard deviation of the entries of the projections `C(t)`, `c(t)`.
    pub projection_std: f64,
    pub combination: Combination,
    /// Telemetry reports per second per node (the network's telemetry rate; 1..=1000).
    pub telemetry_hz: f64,
    /// The resilient combination (off: `exclude = 0`).
    pub resilience: Resilience,
    /// The revoked identities (`node-<k>`, `sensor-<k>`, `dashboard`, `observer`), sorted:
    /// the nodes drop what a revoked identity sends, the routers refuse its certificate.
    pub revoked: BTreeSet<String>,
}

impl NetworkConfig {
    /// The configuration of scheme `scheme` (an index into `scenario.schemes`) of a scenario:
    /// what the nodes start with.
    pub fn from_scenario(scenario: &Scenario, scheme: usize) -> Result<Self, ConfigError> {
        let spec = scenario.schemes.get(scheme).ok_or_else(|| {
            ConfigError::out_of_range(
                "scheme index",
                "an index into the scenario's schemes",
                scheme,
            )
        })?;
        Ok(Self {
            scheme: spec.kind,
            mu: spec.mu.clone(),
            sigma: spec.sigma.clone(),
            projection_std: spec.projection_std,
            combination: Combination::infer(&scenario.weights, &scenario.topology),
            telemetry_hz: diffusion_proto::telemetry::DEFAULT_TELEMETRY_HZ,
            resilience: spec.resilience,
            revoked: BTreeSet::new(),
        })
    }

    pub fn nodes(&self) -> usize {
        self.mu.len()
    }

    /// This configuration with `patch` applied (not yet validated).
    ///
    /// Changing the scheme *family* (its name) without giving `sigma` or `projection_std`
    /// resets them to the new scheme's defaults, the same ones a scenario file gets when it
    /// omits them (the reconstruction step of `reduced-dim` is not a good one for
    /// `single-bit-sign`). Changing only the level (`r`, `bits`, ...) keeps them.
    pub fn patched(&self, patch: &NetworkPatch) -> Result<Self, PatchError> {
        if patch.is_empty() {
            return Err(PatchError::Empty);
        }
        let n = self.nodes();
        let mut next = self.clone();
        if let Some(scheme) = &patch.scheme {
            next.scheme = scheme.kind()?;
            if SchemeName::of(next.scheme) != SchemeName::of(self.scheme) {
                let (sigma, std) = next.scheme.default_reconstruction();
                next.sigma = vec![sigma; n];
                next.projection_std = std;
            }
        }
        if let Some(mu) = &patch.mu {
            next.mu = mu.expand("mu", n)?;
        }
        if let Some(sigma) = &patch.sigma {
            next.sigma = sigma.expand("sigma", n)?;
        }
        if let Some(std) = patch.projection_std {
            next.projection_std = std;
        }
        if let Some(combination) = &patch.combination {
            next.combination = combination.clone();
        }
        if let Some(hz) = patch.telemetry_hz {
            next.telemetry_hz = hz;
        }
        if let Some(r) = &patch.resilience {
            next.resilience = r.resilience();
        }
        if let Some(revoked) = &patch.revoked {
            next.revoked = revoked.iter().cloned().collect();
        }
        Ok(next)
    }

    /// This configuration with node `index`'s (0-based) settings patched.
    ///
    /// The scheme is network-wide: node `k`'s neighbours decode its updates with the scheme it
    /// encodes them with, and the combination step depends on it, so one node cannot run
    /// another. A `scheme` equal to the current one is accepted (it changes nothing); any
    /// other is refused.
    pub fn patched_node(&self, index: usize, patch: &NodePatch) -> Result<Self, PatchError> {
        if patch.is_empty() {
            return Err(PatchError::Empty);
        }
        let mut next = self.clone();
        if let Some(scheme) = &patch.scheme {
            let kind = scheme.kind()?;
            if kind != self.scheme {
                return Err(PatchError::SchemeIsNetworkWide {
                    node: index + 1,
                    current: self.scheme,
                    requested: kind,
                });
            }
        }
        let slot = |v: &mut Vec<f64>, x: f64| {
            if let Some(s) = v.get_mut(index) {
                *s = x;
            }
        };
        if let Some(mu) = patch.mu {
            slot(&mut next.mu, mu);
        }
        if let Some(sigma) = patch.sigma {
            slot(&mut next.sigma, sigma);
        }
        Ok(next)
    }
}

/// `PATCH /v1/network`: every field optional; absent (or `null`) fields keep their value.
#[derive(Debug, Clone, Default, PartialEq, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NetworkPatch {
    /// A new scheme; switching the scheme family resets `sigma` and `projection_std` to the
    /// new scheme's defaults unless they are given too.
    #[serde(default, deserialize_with = "optional_object")]
    pub scheme: Option<SchemeBody>,
    /// `mu` for every node (a number) or per node (`N` numbers).
    #[serde(default)]
    pub mu: Option<PerNode>,
    /// `sigma` for every node (a number) or per node (`N` numbers).
    #[serde(default)]
    pub sigma: Option<PerNode>,
    #[serde(default)]
    pub projection_std: Option<f64>,
    #[serde(default, deserialize_with = "optional_object")]
    pub combination: Option<Combination>,
    /// Telemetry reports per second per node (1..=1000): how often each node tells its
    /// estimate, counters and the MSD of every iteration since its previous report.
    #[serde(default)]
    pub telemetry_hz: Option<f64>,
    /// The resilient combination: `{"exclude": F, "window": W}` (`exclude` 0 is off; `window`
    /// defaults to 100).
    #[serde(default, deserialize_with = "optional_object")]
    pub resilience: Option<ResilienceBody>,
    /// The revoked identities, the whole set (`["node-3"]`; `[]` takes every one back): each
    /// node drops what a revoked identity sends, and the routers refuse and close its links.
    /// Refused when it would leave a node that is not revoked with no neighbour that is not.
    #[serde(default)]
    #[schema(example = json!(["node-3"]))]
    pub revoked: Option<Vec<String>>,
}

impl NetworkPatch {
    pub fn is_empty(&self) -> bool {
        self == &Self::default()
    }
}

/// `PATCH /v1/nodes/{k}`: node `k`'s step sizes. `scheme` is accepted only if it equals the
/// network's (the scheme is network-wide; change it with `PATCH /v1/network`).
#[derive(Debug, Clone, Default, PartialEq, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NodePatch {
    #[serde(default)]
    pub mu: Option<f64>,
    #[serde(default)]
    pub sigma: Option<f64>,
    #[serde(default, deserialize_with = "optional_object")]
    pub scheme: Option<SchemeBody>,
}

impl NodePatch {
    pub fn is_empty(&self) -> bool {
        self == &Self::default()
    }
}

/// A JSON object, and only an object, deserialized as `T`.
///
/// serde's derived structs (and internally tagged enums) also accept a sequence of their
/// fields, so `[]` would be an empty patch and `["full"]` a scheme; an API should say "expected
/// an object" instead. Paths in errors are kept (the map is passed through).
#[derive(Debug, Clone, PartialEq)]
pub struct Object<T>(pub T);

impl<'de, T: Deserialize<'de>> Deserialize<'de> for Object<T> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct ObjectVisitor<T>(PhantomData<T>);
        impl<'de, T: Deserialize<'de>> Visitor<'de> for ObjectVisitor<T> {
            type Value = T;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a JSON object")
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<T, A::Error> {
                T::deserialize(MapAccessDeserializer::new(map))
            }
        }
        deserializer
            .deserialize_map(ObjectVisitor(PhantomData))
            .map(Object)
    }
}

fn optional_object<'de, D, T>(deserializer: D) -> Result<Option<T>, D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    Ok(Option::<Object<T>>::deserialize(deserializer)?.map(|o| o.0))
}

/// A patch that cannot be applied to the current configuration.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PatchError {
    #[error("the patch changes nothing: give at least one field")]
    Empty,
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(
        "node {node} cannot run {requested} while the network runs {current}: the scheme is network-wide (neighbours decode a node's updates with the scheme it encodes them with); change it for all nodes with PATCH /v1/network"
    )]
    SchemeIsNetworkWide {
        node: usize,
        current: SchemeKind,
        requested: SchemeKind,
    },
}

#[cfg(test)]
mod tests {
    use super::*;
    use diffusion_estimator::scheme::SchemeLevel;
    use diffusion_estimator::topology::Topology;
    use diffusion_estimator::weights::{CombinationRule, CombinationWeights};

    #[test]
    fn scheme_names_are_the_estimators() {
        for name in SchemeName::ALL {
            let json = serde_json::to_value(name).unwrap();
            assert_eq!(json, name.as_str());
            let level = SchemeLevel {
                r: (name == SchemeName::ReducedDim).then_some(2),
                bits: (name == SchemeName::QuantizedDifferential).then_some(4),
                coords: (name == SchemeName::PartialDiffusion).then_some(3),
                batch: (name == SchemeName::BatchedSingleBit).then_some(8),
            };
            let kind = SchemeKind::parse_level(name.as_str(), level).unwrap();
            assert_eq!(kind.name(), name.as_str());
            assert_eq!(SchemeName::of(kind), name);
            assert_eq!(SchemeBody::of(kind).kind().unwrap(), kind);
            assert_eq!(SchemeBody::of(kind).level(), level);
        }
        assert_eq!(
            SchemeName::ALL.map(SchemeName::as_str),
            SchemeKind::NAMES,
            "every estimator scheme, in the same order"
        );
    }

    #[test]
    fn scheme_bodies_carry_their_own_level_only() {
        for (json, kind) in [
            (
                r#"{"name": "quantized-differential", "bits": 2}"#,
                SchemeKind::QuantizedDifferential { bits: 2 },
            ),
            (
                r#"{"name": "partial-diffusion", "coords": 1}"#,
                SchemeKind::PartialDiffusion { coords: 1 },
            ),
            (
                r#"{"name": "batched-single-bit", "batch": 4}"#,
                SchemeKind::BatchedSingleBit { batch: 4 },
            ),
            (
                r#"{"name": "adaptive-single-bit"}"#,
                SchemeKind::AdaptiveSingleBit,
            ),
        ] {
            let body: SchemeBody = serde_json::from_str(json).unwrap();
            assert_eq!(body.kind().unwrap(), kind, "{json}");
            let back: serde_json::Value = serde_json::to_value(SchemeBody::of(kind)).unwrap();
            assert_eq!(
                back,
                serde_json::from_str::<serde_json::Value>(json).unwrap()
            );
        }
        for (json, says) in [
            (
                r#"{"name": "full", "bits": 2}"#,
                "only quantized-differential takes bits",
            ),
            (
                r#"{"name": "partial-diffusion", "coords": 1, "r": 1}"#,
                "only reduced-dim takes r",
            ),
            (
                r#"{"name": "reduced-dim", "r": 1, "batch": 2}"#,
                "only batched-single-bit takes batch",
            ),
            (
                r#"{"name": "adaptive-single-bit", "coords": 2}"#,
                "only partial-diffusion takes coords",
            ),
            (
                r#"{"name": "quantized-differential"}"#,
                "quantized-differential bits",
            ),
            (
                r#"{"name": "partial-diffusion"}"#,
                "partial-diffusion coords",
            ),
            (
                r#"{"name": "batched-single-bit"}"#,
                "batched-single-bit batch",
            ),
        ] {
            let body: SchemeBody = serde_json::from_str(json).unwrap();
            let e = body.kind().unwrap_err().to_string();
            assert!(e.contains(says), "{json}: {e}");
        }
    }

    #[test]
    fn a_new_level_keeps_sigma_a_new_family_resets_it() {
        let s = Scenario::paper_fig3();
        // single-bit-sign, sigma 0.01
        let c = NetworkConfig::from_scenario(&s, 3).unwrap();
        assert_eq!(c.sigma, vec![0.01; 7]);
        let patch = |json: &str| serde_json::from_str::<NetworkPatch>(json).unwrap();
        let q2 = c
            .patched(&patch(
                r#"{"scheme": {"name": "quantized-differential", "bits": 2}}"#,
            ))
            .unwrap();
        assert_eq!(q2.scheme, SchemeKind::QuantizedDifferential { bits: 2 });
        assert_eq!((q2.sigma[0], q2.projection_std), (1.0, 1.0));
        let q8 = q2
            .patched(&patch(
                r#"{"scheme": {"name": "quantized-differential", "bits": 8}, "sigma": 0.02}"#,
            ))
            .unwrap()
            .patched(&patch(
                r#"{"scheme": {"name": "quantized-differential", "bits": 3}}"#,
            ))
            .unwrap();
        assert_eq!(q8.sigma, vec![0.02; 7], "only the level changed");
        let p = q8
            .patched(&patch(
                r#"{"scheme": {"name": "partial-diffusion", "coords": 2}}"#,
            ))
            .unwrap();
        assert_eq!((p.sigma[0], p.projection_std), (1.0, 1.0));
    }

    #[test]
    fn defaults_match_the_scenario_parser() {
        for (name, r) in [
            ("full", ""),
            ("no-cooperation", ""),
            ("reduced-dim", "r = 2"),
            ("single-bit-sign", ""),
            ("single-bit-projection", ""),
            ("adaptive-single-bit", ""),
            ("quantized-differential", "bits = 4"),
            ("partial-diffusion", "coords = 2"),
            ("batched-single-bit", "batch = 8"),
        ] {
            let toml = format!(
                "topology = {{ kind = \"paper\" }}\ncombination = {{ rule = \"uniform\" }}\n\
                 [[scheme]]\nname = \"{name}\"\nmu = 0.3\n{r}\n"
            );
            let s = Scenario::from_toml(&toml, "test", "test").unwrap();
            let (sigma, std) = s.schemes[0].kind.default_reconstruction();
            assert_eq!(s.schemes[0].sigma, vec![sigma; 7], "{name}");
            assert_eq!(s.schemes[0].projection_std, std, "{name}");
        }
    }

    #[test]
    fn the_paper_rule_is_recovered() {
        let s = Scenario::paper_fig3();
        let c = NetworkConfig::from_scenario(&s, 1).unwrap();
        assert_eq!(c.combination, Combination::ScaledMetropolis { alpha: 0.1 });
        assert_eq!(c.scheme, SchemeKind::Full);
        for (rule, expected) in [
            (CombinationRule::Metropolis, Combination::Metropolis {}),
            (CombinationRule::Uniform, Combination::Uniform {}),
            (
                CombinationRule::RelativeDegree,
                Combination::RelativeDegree {},
            ),
        ] {
            let w = CombinationWeights::new(&rule, &s.topology).unwrap();
            assert_eq!(Combination::infer(&w, &s.topology), expected);
        }
        let rows = vec![
            vec![0.5, 0.5, 0.0],
            vec![0.25, 0.5, 0.25],
            vec![0.0, 0.5, 0.5],
        ];
        let t = Topology::from_edges(3, &[[1, 2], [2, 3]]).unwrap();
        let w = CombinationWeights::new(&CombinationRule::Matrix(rows), &t).unwrap();
        let links = Combination::infer(&w, &t);
        let link = |node, neighbour, weight| LinkWeight {
            node,
            neighbour,
            weight,
        };
        assert_eq!(
            links,
            Combination::Links {
                self_weights: vec![0.5, 0.5, 0.5],
                links: vec![
                    link(1, 2, 0.5),
                    link(2, 1, 0.25),
                    link(2, 3, 0.25),
                    link(3, 2, 0.5)
                ],
            }
        );
        // the links rebuild the matrix exactly; a link outside the graph or twice is refused
        let back = CombinationWeights::new(&links.rule(), &t).unwrap();
        assert_eq!(back.matrix(), w.matrix());
        let outside = Combination::Links {
            self_weights: vec![0.5, 0.5, 0.5],
            links: vec![link(1, 3, 0.5), link(2, 1, 0.5), link(3, 2, 0.5)],
        };
        assert!(CombinationWeights::new(&outside.rule(), &t).is_err());
        let zero = Combination::Links {
            self_weights: vec![1.0, 1.0, 1.0],
            links: vec![link(0, 1, 0.0)],
        };
        assert!(CombinationWeights::new(&zero.rule(), &t).is_err());
        let twice = Combination::Links {
            self_weights: vec![0.5, 0.5, 1.0],
            links: vec![link(1, 2, 0.25), link(1, 2, 0.25), link(2, 1, 0.5)],
        };
        let e = CombinationWeights::new(&twice.rule(), &t).unwrap_err();
        assert!(e.to_string().contains("(1, 2) twice"), "{e}");
        assert!(NetworkConfig::from_scenario(&s, 99).is_err());
    }

    #[test]
    fn patches() {
        let s = Scenario::paper_fig3();
        let c = NetworkConfig::from_scenario(&s, 1).unwrap();
        let p: NetworkPatch =
            serde_json::from_str(r#"{"scheme": {"name": "reduced-dim", "r": 2}, "mu": 0.2}"#)
                .unwrap();
        let next = c.patched(&p).unwrap();
        assert_eq!(next.scheme, SchemeKind::ReducedDim { r: 2 });
        assert_eq!(next.mu, vec![0.2; 7]);
        assert_eq!(next.sigma, vec![0.5; 7]);
        let p: NetworkPatch = serde_json::from_str(
            r#"{"scheme": {"name": "reduced-dim", "r": 3}, "sigma": [1,2,3,4,5,6,7]}"#,
        )
        .unwrap();
        let next = next.patched(&p).unwrap();
        assert_eq!(next.sigma, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
        assert!(matches!(
            c.patched(&NetworkPatch::default()),
            Err(PatchError::Empty)
        ));
        let p: NetworkPatch = serde_json::from_str(r#"{"mu": [0.1, 0.2]}"#).unwrap();
        assert!(matches!(
            c.patched(&p),
            Err(PatchError::Config(ConfigError::WrongLength { .. }))
        ));
        let p: NetworkPatch =
            serde_json::from_str(r#"{"scheme": {"name": "full", "r": 1}}"#).unwrap();
        assert!(c.patched(&p).is_err());
        let p: NetworkPatch =
            serde_json::from_str(r#"{"scheme": {"name": "reduced-dim"}}"#).unwrap();
        assert!(c.patched(&p).is_err());
        for body in [r#"{"scheme": ["full"]}"#, r#"{"combination": ["uniform"]}"#] {
            let e = serde_json::from_str::<NetworkPatch>(body).unwrap_err();
            assert!(e.to_string().contains("expected a JSON object"), "{e}");
        }
        let e = serde_json::from_str::<Object<NetworkPatch>>("[]").unwrap_err();
        assert!(e.to_string().contains("expected a JSON object"), "{e}");
        let e = serde_json::from_str::<Object<NetworkPatch>>(r#"{"speed": 1}"#).unwrap_err();
        assert!(e.to_string().contains("unknown field `speed`"), "{e}");
        let e = serde_json::from_str::<NetworkPatch>(r#"{"mu": "fast"}"#).unwrap_err();
        assert!(e.to_string().contains("a number (for every node)"), "{e}");

        let node = NodePatch {
            mu: Some(0.1),
            ..NodePatch::default()
        };
        let next = c.patched_node(2, &node).unwrap();
        assert_eq!(next.mu[2], 0.1);
        assert_eq!(next.mu[1], 0.3);
        let other = NodePatch {
            scheme: Some(SchemeBody::of(SchemeKind::SingleBitSign)),
            ..NodePatch::default()
        };
        assert!(matches!(
            c.patched_node(2, &other),
            Err(PatchError::SchemeIsNetworkWide { node: 3, .. })
        ));
        let same = NodePatch {
            scheme: Some(SchemeBody::of(SchemeKind::Full)),
            sigma: Some(0.7),
            ..NodePatch::default()
        };
        assert_eq!(c.patched_node(0, &same).unwrap().sigma[0], 0.7);
    }
}
