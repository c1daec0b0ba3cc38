//! Unit tests of the pieces without a session: acknowledgements, distrust, the wire form and
//! network names (the zenoh behaviour is tested against simulated nodes in `tests/service/zenoh_nodes.rs`).

use std::sync::Arc;

use diffusion_estimator::Scenario;
use diffusion_estimator::scheme::SchemeKind;
use diffusion_proto::pb;
use prost::Message;

use super::declare::check_network;
use super::seen::{Seen, distrust};
use super::{scheme_to_proto, to_proto};
use crate::config::Versioned;
use crate::validate;

proptest::proptest! {
    /// Whatever versions a node (or a forger on its key) reports, only one this service
    /// issued counts as applied, and a version never issued never does.
    #[test]
    fn only_issued_versions_count_as_applied(
        reports in proptest::collection::vec(proptest::prelude::any::<u64>(), 0..20),
        issued in 0u64..100,
    ) {
        let mut seen = Seen::default();
        for &v in &reports {
            seen.acknowledge(v, issued);
            proptest::prop_assert!(seen.acked.is_none_or(|a| a <= issued));
        }
        let honest = reports.iter().filter(|&&v| v <= issued).max();
        proptest::prop_assert_eq!(seen.acked, honest.copied());
        proptest::prop_assert!(!seen.has_applied(issued.saturating_add(1)));
    }
}

#[test]
fn telemetry_that_cannot_be_trusted_is_named() {
    let ok = pb::Telemetry {
        sender: 1,
        seq: 10,
        estimate: vec![0.5, -2.0],
        msd: Some(0.1),
        ..Default::default()
    };
    assert_eq!(distrust(&ok), None);
    for (t, says) in [
        (
            pb::Telemetry {
                estimate: vec![f64::NAN, 0.0],
                ..ok.clone()
            },
            "non-finite",
        ),
        (
            pb::Telemetry {
                msd: Some(-1.0),
                ..ok.clone()
            },
            "impossible MSD",
        ),
        (
            pb::Telemetry {
                msd: Some(f64::INFINITY),
                ..ok.clone()
            },
            "impossible MSD",
        ),
        (
            pb::Telemetry {
                estimate: vec![1e9, 0.0],
                ..ok.clone()
            },
            "diverged or lying",
        ),
    ] {
        let why = distrust(&t).expect("distrusted");
        assert!(why.contains(says), "{why}");
    }
}

#[test]
fn the_wire_form_carries_every_field() {
    let scenario = Arc::new(Scenario::paper_fig3());
    for (i, spec) in scenario.schemes.iter().enumerate() {
        let config = validate::initial(&scenario, i).unwrap();
        let v = Versioned { version: 7, config };
        let pb = to_proto(&v);
        assert_eq!(pb.version, 7);
        assert_eq!(pb.nodes, 7);
        assert_eq!(pb.mu, spec.mu);
        assert_eq!(pb.sigma, spec.sigma);
        assert_eq!(pb.projection_std, spec.projection_std);
        // the paper's matrix is symmetric: its 7 self weights and 9 links, of 49 entries
        assert!(pb.symmetric);
        assert_eq!(pb.self_weights.len() + pb.link_weights.len(), 16);
        let wire = diffusion_proto::WireConfig::try_from(pb.clone()).unwrap();
        let params = wire.params(&scenario.topology).unwrap();
        assert_eq!(params.weights().matrix(), v.config.weights().matrix());
        let decoded = pb::NetworkConfig::decode(&*pb.encode_to_vec()).unwrap();
        assert_eq!(decoded, pb);
    }
    use pb::scheme_config::Kind;
    let kind = |k| scheme_to_proto(k).kind.unwrap();
    assert_eq!(kind(SchemeKind::ReducedDim { r: 2 }), Kind::ReducedDim(2));
    assert_eq!(kind(SchemeKind::Full), Kind::Full(pb::Empty {}));
    assert_eq!(
        kind(SchemeKind::NoCooperation),
        Kind::NoCooperation(pb::Empty {})
    );
    assert_eq!(
        kind(SchemeKind::SingleBitSign),
        Kind::SingleBitSign(pb::Empty {})
    );
    assert_eq!(
        kind(SchemeKind::SingleBitProjection),
        Kind::SingleBitProjection(pb::Empty {})
    );
    assert_eq!(
        kind(SchemeKind::AdaptiveSingleBit),
        Kind::AdaptiveSingleBit(pb::Empty {})
    );
    assert_eq!(
        kind(SchemeKind::QuantizedDifferential { bits: 2 }),
        Kind::QuantizedDifferential(2)
    );
    assert_eq!(
        kind(SchemeKind::PartialDiffusion { coords: 1 }),
        Kind::PartialDiffusion(1)
    );
    assert_eq!(
        kind(SchemeKind::BatchedSingleBit { batch: 4 }),
        Kind::BatchedSingleBit(4)
    );
    for k in [
        SchemeKind::AdaptiveSingleBit,
        SchemeKind::QuantizedDifferential { bits: 16 },
        SchemeKind::PartialDiffusion { coords: 6 },
        SchemeKind::BatchedSingleBit { batch: 1024 },
    ] {
        assert_eq!(
            diffusion_proto::scheme_kind(&scheme_to_proto(k)).unwrap(),
            k
        );
    }
}

#[test]
fn network_names_must_fit_in_a_key_expression() {
    assert!(check_network("paper").is_ok());
    assert!(check_network("paper-fig3_v1.2").is_ok());
    for bad in ["", "a/b", "a*", "x$y", "q?", "h#"] {
        let e = check_network(bad).unwrap_err().to_string();
        assert!(e.contains("cannot be used"), "{bad}: {e}");
    }
}
