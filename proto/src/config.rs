//! The versioned network configuration on the wire (`NetworkConfig`), as a checked domain type.
//!
//! A `NetworkConfig` carries the combination weights on the graph's links only
//! ([`LinkWeights`]: `N + E` values for a symmetric matrix, `N + 2E` otherwise, where the
//! dense matrix took `N^2`: 8 MB at 1000 nodes, about 90 kB as links), since every receiver
//! knows the graph. It is still the one message that grows with the network: it has its own
//! size limit, [`MAX_CONFIG_BYTES`] (a network of up to [`MAX_CONFIG_NODES`] nodes), instead of
//! [`MAX_MESSAGE_BYTES`](crate::MAX_MESSAGE_BYTES). [`WireConfig`] checks shapes and
//! finiteness; whether the weights fit a node's graph (their count, stochastic rows) is
//! checked when it becomes [`NodeParams`] ([`WireConfig::params`]).

use diffusion_estimator::node::NodeParams;
use diffusion_estimator::resilience::Resilience;
use diffusion_estimator::revocation;
use diffusion_estimator::scheme::SchemeKind;
use diffusion_estimator::topology::Topology;
use diffusion_estimator::weights::CombinationWeights;
use nalgebra::DMatrix;
use prost::Message;

use crate::{WireError, pb};

/// Largest network a configuration message describes.
pub const MAX_CONFIG_NODES: usize = 1024;

/// Largest resilience window a configuration asks for (the estimator's bound on a node's
/// memory, [`MAX_WINDOW`](diffusion_estimator::resilience::MAX_WINDOW)).
pub const MAX_RESILIENCE_WINDOW: usize = diffusion_estimator::resilience::MAX_WINDOW;

/// Most identities a configuration revokes: every node and as many other identities.
pub const MAX_REVOKED: usize = 2 * MAX_CONFIG_NODES;

/// Longest identity name a revoked set carries.
const MAX_IDENTITY_NAME: usize = 64;

/// Whether `name` has the form of an identity's common name (`node-3`, `sensor-2`,
/// `dashboard`): 1 to 64 characters of `a-z`, `0-9` and `-`, starting with a letter. Which
/// identities a deployment has is checked by the control service.
pub fn is_identity_name(name: &str) -> bool {
    (1..=MAX_IDENTITY_NAME).contains(&name.len())
        && name.starts_with(|c: char| c.is_ascii_lowercase())
        && name
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-')
}

/// The node (0-based) an identity name is, when it is `node-<k>` with `k` in `1..=nodes`.
fn node_of(name: &str, nodes: usize) -> Option<usize> {
    let k: usize = name.strip_prefix("node-")?.parse().ok()?;
    (1..=nodes).contains(&k).then(|| k - 1)
}

/// Largest encoded `NetworkConfig` accepted, in bytes: the weights of every link of a
/// complete graph of [`MAX_CONFIG_NODES`] nodes (its worst case), their `mu` and `sigma`, and
/// room for the framing.
pub const MAX_CONFIG_BYTES: usize = (MAX_CONFIG_NODES * MAX_CONFIG_NODES + 2 * MAX_CONFIG_NODES)
    * 8
    + MAX_REVOKED * (MAX_IDENTITY_NAME + 2)
    + 4096;

/// The combination weights as the wire carries them: on the graph's links only.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkWeights {
    /// `lambda_ii`, by node.
    pub self_weights: Vec<f64>,
    /// For each node `i` in order, `lambda_ij` for its graph neighbours `j` in increasing
    /// order; when `symmetric`, only the `j > i`.
    pub links: Vec<f64>,
    pub symmetric: bool,
}

impl LinkWeights {
    /// The links of `matrix` on `topology` (weights off the graph are left out: a matrix from
    /// [`CombinationWeights`] has none); symmetric when the matrix is, exactly.
    pub fn of(matrix: &DMatrix<f64>, topology: &Topology) -> Self {
        let n = topology.len();
        let symmetric = (0..n).all(|i| {
            topology
                .neighbours(i)
                .iter()
                .all(|&j| matrix[(i, j)] == matrix[(j, i)])
        });
        let links = (0..n)
            .flat_map(|i| {
                topology
                    .neighbours(i)
                    .iter()
                    .filter(move |&&j| !symmetric || j > i)
                    .map(move |&j| matrix[(i, j)])
            })
            .collect();
        Self {
            self_weights: (0..n).map(|i| matrix[(i, i)]).collect(),
            links,
            symmetric,
        }
    }

    /// How many link values `topology` calls for.
    pub fn expected_links(topology: &Topology, symmetric: bool) -> usize {
        let directed: usize = (0..topology.len())
            .map(|i| topology.neighbours(i).len())
            .sum();
        if symmetric { directed / 2 } else { directed }
    }

    /// The dense matrix on `topology` (zero off the graph), or a shape error.
    pub fn matrix(&self, topology: &Topology) -> Result<DMatrix<f64>, WireError> {
        let n = topology.len();
        shape("self_weights", n, self.self_weights.len())?;
        shape(
            "link_weights",
            Self::expected_links(topology, self.symmetric),
            self.links.len(),
        )?;
        let mut dense =
            DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&self.self_weights));
        let mut values = self.links.iter();
        for i in 0..n {
            for &j in topology.neighbours(i) {
                if self.symmetric && j < i {
                    continue;
                }
                // the count was checked above
                let w = values.next().copied().unwrap_or(f64::NAN);
                dense[(i, j)] = w;
                if self.symmetric {
                    dense[(j, i)] = w;
                }
            }
        }
        Ok(dense)
    }
}

/// A checked configuration version: every field present, lengths consistent with `nodes`,
/// values finite.
#[derive(Debug, Clone, PartialEq)]
pub struct WireConfig {
    pub version: u64,
    pub nodes: usize,
    pub kind: SchemeKind,
    pub mu: Vec<f64>,
    pub sigma: Vec<f64>,
    pub projection_std: f64,
    pub weights: LinkWeights,
    /// Telemetry reports per second per node (`None`: the network file's rate).
    pub telemetry_hz: Option<f64>,
    /// The resilient combination (off by default; `F` is checked against the graph in
    /// [`params`](Self::params)).
    pub resilience: Resilience,
    /// The revoked identities, sorted, without repeats (checked against the graph in
    /// [`params`](Self::params): no honest node left without a neighbour).
    pub revoked: Vec<String>,
}

fn shape(what: &'static str, expected: usize, got: usize) -> Result<(), WireError> {
    if expected == got {
        Ok(())
    } else {
        Err(WireError::Shape {
            what,
            expected,
            got,
        })
    }
}

/// The domain form of a wire scheme.
pub fn scheme_kind(msg: &pb::SchemeConfig) -> Result<SchemeKind, WireError> {
    use pb::scheme_config::Kind;
    Ok(match msg.kind.ok_or(WireError::MissingScheme)? {
        Kind::NoCooperation(_) => SchemeKind::NoCooperation,
        Kind::Full(_) => SchemeKind::Full,
        Kind::ReducedDim(0) => return Err(WireError::RankZero),
        Kind::ReducedDim(r) => SchemeKind::ReducedDim { r: r as usize },
        Kind::SingleBitSign(_) => SchemeKind::SingleBitSign,
        Kind::SingleBitProjection(_) => SchemeKind::SingleBitProjection,
        Kind::AdaptiveSingleBit(_) => SchemeKind::AdaptiveSingleBit,
        Kind::QuantizedDifferential(bits) => SchemeKind::QuantizedDifferential {
            bits: level(bits, "quantized-differential bits")?,
        },
        Kind::PartialDiffusion(coords) => SchemeKind::PartialDiffusion {
            coords: level(coords, "partial-diffusion coords")?,
        },
        Kind::BatchedSingleBit(batch) => SchemeKind::BatchedSingleBit {
            batch: level(batch, "batched-single-bit batch")?,
        },
    })
}

/// A compression level: at least 1 (the range against `m` is checked with the network).
fn level(value: u32, what: &'static str) -> Result<usize, WireError> {
    match usize::try_from(value) {
        Ok(v) if v >= 1 => Ok(v),
        _ => Err(WireError::Level { what, got: value }),
    }
}

/// The wire form of a scheme (`reduced-dim` carries its rank `r`).
pub fn scheme_to_proto(kind: SchemeKind) -> pb::SchemeConfig {
    use pb::scheme_config::Kind;
    let kind = match kind {
        SchemeKind::NoCooperation => Kind::NoCooperation(pb::Empty {}),
        SchemeKind::Full => Kind::Full(pb::Empty {}),
        SchemeKind::ReducedDim { r } => Kind::ReducedDim(u32::try_from(r).unwrap_or(u32::MAX)),
        SchemeKind::SingleBitSign => Kind::SingleBitSign(pb::Empty {}),
        SchemeKind::SingleBitProjection => Kind::SingleBitProjection(pb::Empty {}),
        SchemeKind::AdaptiveSingleBit => Kind::AdaptiveSingleBit(pb::Empty {}),
        SchemeKind::QuantizedDifferential { bits } => {
            Kind::QuantizedDifferential(u32::try_from(bits).unwrap_or(u32::MAX))
        }
        SchemeKind::PartialDiffusion { coords } => {
            Kind::PartialDiffusion(u32::try_from(coords).unwrap_or(u32::MAX))
        }
        SchemeKind::BatchedSingleBit { batch } => {
            Kind::BatchedSingleBit(u32::try_from(batch).unwrap_or(u32::MAX))
        }
    };
    pb::SchemeConfig { kind: Some(kind) }
}

impl TryFrom<pb::NetworkConfig> for WireConfig {
    type Error = WireError;

    fn try_from(msg: pb::NetworkConfig) -> Result<Self, WireError> {
        let nodes = msg.nodes as usize;
        if nodes == 0 {
            return Err(WireError::NoNodes);
        }
        if nodes > MAX_CONFIG_NODES {
            return Err(WireError::TooManyNodes {
                got: nodes,
                max: MAX_CONFIG_NODES,
            });
        }
        let kind = scheme_kind(msg.scheme.as_ref().ok_or(WireError::MissingScheme)?)?;
        shape("mu", nodes, msg.mu.len())?;
        shape("sigma", nodes, msg.sigma.len())?;
        shape("self_weights", nodes, msg.self_weights.len())?;
        // at most every other node a neighbour (the graph's own count is checked in `params`)
        let most = nodes.saturating_mul(nodes - 1);
        if msg.link_weights.len() > most {
            return Err(WireError::Shape {
                what: "link_weights",
                expected: most,
                got: msg.link_weights.len(),
            });
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !(finite(&msg.mu)
            && finite(&msg.sigma)
            && finite(&msg.self_weights)
            && finite(&msg.link_weights)
            && msg.projection_std.is_finite())
        {
            return Err(WireError::NotFinite);
        }
        // 0 (absent): the rate of the network file
        let telemetry_hz = if msg.telemetry_hz == 0.0 {
            None
        } else {
            Some(crate::telemetry::check_telemetry_hz(msg.telemetry_hz)?)
        };
        let resilience = match msg.resilience {
            None => Resilience::default(),
            Some(r) => {
                let exclude = r.exclude as usize;
                if exclude >= nodes {
                    return Err(WireError::Resilience(format!(
                        "exclude = {exclude} is not below the node count {nodes}"
                    )));
                }
                let window = r.window as usize;
                if !(1..=MAX_RESILIENCE_WINDOW).contains(&window) {
                    return Err(WireError::Resilience(format!(
                        "window = {window} is not in 1..={MAX_RESILIENCE_WINDOW}"
                    )));
                }
                Resilience { exclude, window }
            }
        };
        if msg.revoked.len() > MAX_REVOKED {
            return Err(WireError::Revoked(format!(
                "{} identities, more than the limit of {MAX_REVOKED}",
                msg.revoked.len()
            )));
        }
        let mut revoked = msg.revoked;
        if let Some(bad) = revoked.iter().find(|r| !is_identity_name(r)) {
            return Err(WireError::Revoked(format!(
                "`{}` is not an identity name",
                bad.escape_debug().take(80).collect::<String>()
            )));
        }
        if let Some(bad) = revoked
            .iter()
            .find(|r| r.starts_with("node-") && node_of(r, nodes).is_none())
        {
            return Err(WireError::Revoked(format!(
                "`{bad}` is not a node of a network of {nodes}"
            )));
        }
        revoked.sort_unstable();
        revoked.dedup();
        Ok(Self {
            version: msg.version,
            nodes,
            kind,
            mu: msg.mu,
            sigma: msg.sigma,
            projection_std: msg.projection_std,
            weights: LinkWeights {
                self_weights: msg.self_weights,
                links: msg.link_weights,
                symmetric: msg.symmetric,
            },
            telemetry_hz,
            resilience,
            revoked,
        })
    }
}

impl From<&WireConfig> for pb::NetworkConfig {
    fn from(c: &WireConfig) -> Self {
        Self {
            version: c.version,
            nodes: u32::try_from(c.nodes).unwrap_or(u32::MAX),
            scheme: Some(scheme_to_proto(c.kind)),
            mu: c.mu.clone(),
            sigma: c.sigma.clone(),
            projection_std: c.projection_std,
            self_weights: c.weights.self_weights.clone(),
            link_weights: c.weights.links.clone(),
            symmetric: c.weights.symmetric,
            telemetry_hz: c.telemetry_hz.unwrap_or(0.0),
            resilience: c.resilience.is_on().then(|| pb::Resilience {
                exclude: u32::try_from(c.resilience.exclude).unwrap_or(u32::MAX),
                window: u32::try_from(c.resilience.window).unwrap_or(u32::MAX),
            }),
            revoked: c.revoked.clone(),
        }
    }
}

impl WireConfig {
    /// The protobuf encoding.
    pub fn encode_to_vec(&self) -> Vec<u8> {
        pb::NetworkConfig::from(self).encode_to_vec()
    }

    /// Decodes and checks received bytes (up to [`MAX_CONFIG_BYTES`]).
    pub fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        if bytes.len() > MAX_CONFIG_BYTES {
            return Err(WireError::Oversize {
                got: bytes.len(),
                max: MAX_CONFIG_BYTES,
            });
        }
        pb::NetworkConfig::decode(bytes)
            .map_err(|e| WireError::Malformed(e.to_string().replace('\n', " ")))?
            .try_into()
    }

    /// The revoked nodes (0-based, increasing): the `node-<k>` names of [`Self::revoked`].
    pub fn revoked_nodes(&self) -> Vec<usize> {
        self.revoked
            .iter()
            .filter_map(|r| node_of(r, self.nodes))
            .collect::<std::collections::BTreeSet<_>>()
            .into_iter()
            .collect()
    }

    /// What a node of graph `topology` runs under this version: the weights are checked
    /// against the graph (stochastic rows, non-negative, no weight on a missing link), `mu`,
    /// `sigma` and `projection_std` positive, the resilience's `F` below every node's
    /// neighbour count.
    pub fn params(&self, topology: &Topology) -> Result<NodeParams, WireError> {
        shape("nodes", topology.len(), self.nodes)?;
        revocation::check(topology, &self.revoked_nodes())
            .map_err(|e| WireError::Revoked(e.to_string()))?;
        self.resilience
            .check((0..topology.len()).map(|k| (k, topology.neighbours(k).len())))
            .map_err(|e| WireError::Resilience(e.to_string()))?;
        let dense = self.weights.matrix(topology)?;
        let weights = CombinationWeights::from_dense(dense, topology)
            .map_err(|e| WireError::Config(e.to_string()))?;
        NodeParams::new(
            self.version,
            self.kind,
            self.mu.clone(),
            self.sigma.clone(),
            self.projection_std,
            weights,
        )
        .map(|p| p.with_resilience(self.resilience))
        .map_err(|e| WireError::Config(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use diffusion_estimator::Scenario;

    fn paper(version: u64, kind: SchemeKind) -> WireConfig {
        let s = Scenario::paper_fig3();
        let n = s.nodes();
        let m = s.weights.matrix();
        WireConfig {
            version,
            nodes: n,
            kind,
            mu: vec![0.05; n],
            sigma: vec![0.5; n],
            projection_std: 1.0,
            weights: LinkWeights::of(m, &s.topology),
            telemetry_hz: Some(5.0),
            resilience: Resilience::default(),
            revoked: Vec::new(),
        }
    }

    #[test]
    fn configs_round_trip_and_become_node_params() {
        let s = Scenario::paper_fig3();
        for kind in [
            SchemeKind::NoCooperation,
            SchemeKind::Full,
            SchemeKind::ReducedDim { r: 2 },
            SchemeKind::SingleBitSign,
            SchemeKind::SingleBitProjection,
        ] {
            let c = paper(4, kind);
            let back = WireConfig::decode(&c.encode_to_vec()).unwrap();
            assert_eq!(back, c);
            let p = back.params(&s.topology).unwrap();
            assert_eq!(p.version(), 4);
            assert_eq!(p.kind(), kind);
            assert_eq!(p.weights().matrix(), s.weights.matrix());
        }
    }

    #[test]
    fn malformed_configs_are_typed_errors() {
        let s = Scenario::paper_fig3();
        let bad = |f: &dyn Fn(&mut pb::NetworkConfig)| {
            let mut msg = pb::NetworkConfig::from(&paper(1, SchemeKind::Full));
            f(&mut msg);
            WireConfig::decode(&msg.encode_to_vec())
        };
        assert_eq!(bad(&|m| m.nodes = 0), Err(WireError::NoNodes));
        assert!(matches!(
            bad(&|m| m.nodes = 5000),
            Err(WireError::TooManyNodes { .. })
        ));
        assert_eq!(bad(&|m| m.scheme = None), Err(WireError::MissingScheme));
        assert_eq!(
            bad(&|m| m.scheme = Some(pb::SchemeConfig { kind: None })),
            Err(WireError::MissingScheme)
        );
        assert_eq!(
            bad(&|m| m.scheme = Some(scheme_to_proto(SchemeKind::ReducedDim { r: 0 }))),
            Err(WireError::RankZero)
        );
        assert!(matches!(
            bad(&|m| {
                m.mu.pop();
            }),
            Err(WireError::Shape { what: "mu", .. })
        ));
        assert!(matches!(
            bad(&|m| {
                m.self_weights.push(0.0);
            }),
            Err(WireError::Shape {
                what: "self_weights",
                ..
            })
        ));
        assert!(matches!(
            bad(&|m| m.link_weights = vec![0.0; 43]),
            Err(WireError::Shape {
                what: "link_weights",
                ..
            })
        ));
        assert_eq!(bad(&|m| m.sigma[2] = f64::NAN), Err(WireError::NotFinite));
        assert_eq!(
            bad(&|m| m.projection_std = f64::INFINITY),
            Err(WireError::NotFinite)
        );
        assert!(matches!(
            WireConfig::decode(&[0xff, 0xff]),
            Err(WireError::Malformed(_))
        ));
        assert!(matches!(
            WireConfig::decode(&vec![0u8; MAX_CONFIG_BYTES + 1]),
            Err(WireError::Oversize { .. })
        ));
        // well-formed, but not for this graph or not positive
        let mut c = paper(1, SchemeKind::Full);
        c.weights.links[0] += 0.5; // rows 1 and its neighbour's no longer stochastic
        assert!(matches!(c.params(&s.topology), Err(WireError::Config(_))));
        let mut c = paper(1, SchemeKind::Full);
        c.weights.links.push(0.0); // one link more than the graph has
        assert!(matches!(
            c.params(&s.topology),
            Err(WireError::Shape {
                what: "link_weights",
                ..
            })
        ));
        let other = diffusion_estimator::topology::Topology::random_geometric(9, 0.6, 1).unwrap();
        assert!(matches!(
            paper(1, SchemeKind::Full).params(&other),
            Err(WireError::Shape { what: "nodes", .. })
        ));
        let mut c = paper(1, SchemeKind::Full);
        c.mu[0] = -1.0;
        assert!(matches!(c.params(&s.topology), Err(WireError::Config(_))));
    }

    /// The revoked set travels sorted and without repeats; names that are not identities, a
    /// node the network does not have, too many names, and a set that leaves an honest node
    /// alone are typed errors.
    #[test]
    fn revoked_sets_are_checked() {
        let s = Scenario::paper_fig3();
        let with = |names: &[&str]| {
            let mut c = paper(2, SchemeKind::Full);
            c.revoked = names.iter().map(|n| n.to_string()).collect();
            WireConfig::decode(&c.encode_to_vec())
        };
        let c = with(&["sensor-2", "node-3", "node-3"]).unwrap();
        assert_eq!(c.revoked, ["node-3", "sensor-2"]);
        assert_eq!(c.revoked_nodes(), [2]);
        assert!(c.params(&s.topology).is_ok());
        for bad in ["", "Node-3", "node 3", "-x", "node-3\n", &"a".repeat(65)] {
            assert!(
                matches!(with(&[bad]), Err(WireError::Revoked(_))),
                "{bad:?} was taken"
            );
        }
        assert!(matches!(with(&["node-8"]), Err(WireError::Revoked(_))));
        assert!(matches!(with(&["node-0"]), Err(WireError::Revoked(_))));
        let mut msg = pb::NetworkConfig::from(&paper(1, SchemeKind::Full));
        msg.revoked = vec!["observer".into(); MAX_REVOKED + 1];
        assert!(matches!(
            WireConfig::decode(&msg.encode_to_vec()),
            Err(WireError::Revoked(_))
        ));
        // well-formed, but nodes 2 and 3 are all of node 1's neighbours
        let c = with(&["node-2", "node-3"]).unwrap();
        match c.params(&s.topology) {
            Err(WireError::Revoked(e)) => assert!(e.contains("node 1"), "{e}"),
            other => panic!("{other:?}"),
        }
    }

    /// The links of a non-symmetric matrix travel both ways; a symmetric one once: the paper
    /// network's 7 + 10 values (of 49), and the matrix comes back exactly.
    #[test]
    fn link_weights_round_trip_exactly() {
        let s = Scenario::paper_fig3();
        let w = LinkWeights::of(s.weights.matrix(), &s.topology);
        assert!(w.symmetric);
        assert_eq!(
            w.self_weights.len() + w.links.len(),
            7 + s.topology.edges().len()
        );
        assert_eq!(&w.matrix(&s.topology).unwrap(), s.weights.matrix());
        let uniform = CombinationWeights::new(
            &diffusion_estimator::weights::CombinationRule::Uniform,
            &s.topology,
        )
        .unwrap();
        let w = LinkWeights::of(uniform.matrix(), &s.topology);
        assert!(!w.symmetric);
        assert_eq!(w.links.len(), 2 * s.topology.edges().len());
        assert_eq!(&w.matrix(&s.topology).unwrap(), uniform.matrix());
    }

    /// A 1024-node complete graph's configuration fits the limit (it would not fit the 64 KiB
    /// of the others).
    #[test]
    fn large_networks_fit() {
        let n = MAX_CONFIG_NODES;
        let c = WireConfig {
            version: 1,
            nodes: n,
            kind: SchemeKind::Full,
            mu: vec![0.01; n],
            sigma: vec![1.0; n],
            projection_std: 1.0,
            weights: LinkWeights {
                self_weights: vec![1.0 / n as f64; n],
                links: vec![1.0 / n as f64; n * (n - 1)],
                symmetric: false,
            },
            telemetry_hz: None,
            resilience: Resilience {
                exclude: n - 1,
                window: MAX_RESILIENCE_WINDOW,
            },
            // the longest names there are, as many as there may be
            revoked: (0..MAX_REVOKED).map(|k| format!("s{k:0>63}")).collect(),
        };
        let bytes = c.encode_to_vec();
        assert!(bytes.len() > crate::MAX_MESSAGE_BYTES);
        assert!(bytes.len() <= MAX_CONFIG_BYTES, "{}", bytes.len());
        assert_eq!(WireConfig::decode(&bytes).unwrap(), c);
    }
}
