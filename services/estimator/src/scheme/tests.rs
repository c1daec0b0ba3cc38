//! Tests of the schemes that span several of its files (parsing and checking a scheme together
//! with its decoder's refusals; encoder/decoder round trips), and the fixtures every test
//! module of the schemes shares ([`projection`], [`vector`]).

use super::*;
use crate::error::DecodeError;
use crate::projection::{Projection, ProjectionSource};
use proptest::prelude::*;

pub(super) fn projection(t: u64, rows: usize, m: usize, std: f64, gain: bool) -> Projection {
    let mut g = Vec::new();
    ProjectionSource::new(17).fill_standard(t, rows, m, &mut g);
    let mut p = Projection::from_standard(&g, rows, m, std, gain);
    p.set_iteration(t);
    p
}

pub(super) fn vector(m: usize) -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-10.0f64..10.0, m)
}

#[test]
fn new_schemes_parse_check_and_refuse_bad_payloads() {
    let level = |bits, coords, batch| SchemeLevel {
        bits,
        coords,
        batch,
        ..SchemeLevel::default()
    };
    assert_eq!(
        SchemeKind::parse_level("quantized-differential", level(Some(3), None, None)).unwrap(),
        SchemeKind::QuantizedDifferential { bits: 3 }
    );
    assert!(SchemeKind::parse_level("quantized-differential", level(None, None, None)).is_err());
    assert!(SchemeKind::parse_level("full", level(Some(3), None, None)).is_err());
    assert!(SchemeKind::parse("partial-diffusion", Some(2)).is_err());
    assert!(
        SchemeKind::QuantizedDifferential { bits: 1 }
            .check(6)
            .is_err()
    );
    assert!(
        SchemeKind::QuantizedDifferential { bits: 17 }
            .check(6)
            .is_err()
    );
    assert!(SchemeKind::PartialDiffusion { coords: 7 }.check(6).is_err());
    assert!(SchemeKind::PartialDiffusion { coords: 0 }.check(6).is_err());
    assert!(SchemeKind::BatchedSingleBit { batch: 0 }.check(6).is_err());
    assert!(SchemeKind::BatchedSingleBit { batch: 16 }.check(6).is_ok());
    for name in SchemeKind::NAMES {
        let kind = SchemeKind::parse_level(
            name,
            SchemeLevel {
                r: (name == "reduced-dim").then_some(2),
                bits: (name == "quantized-differential").then_some(2),
                coords: (name == "partial-diffusion").then_some(1),
                batch: (name == "batched-single-bit").then_some(4),
            },
        )
        .unwrap();
        assert_eq!(kind.name(), name);
        assert_eq!(
            SchemeLevel::of(kind).bits.is_some(),
            name == "quantized-differential"
        );
    }
    assert_eq!(
        SchemeKind::QuantizedDifferential { bits: 2 }.payload_bits(6),
        12
    );
    assert_eq!(
        SchemeKind::PartialDiffusion { coords: 1 }.payload_bits(6),
        64
    );
    assert_eq!(
        SchemeKind::BatchedSingleBit { batch: 8 }.messages_per_iteration(),
        0.125
    );

    let p = projection(3, 1, 4, 0.1, false);
    let kind = SchemeKind::QuantizedDifferential { bits: 2 };
    let mut dec = Decoder::new(kind, 4, 0.1);
    let before = dec.clone();
    let q = |bits: u8, levels: Vec<u16>| Payload::Quantized { bits, levels };
    assert!(matches!(
        dec.apply(&q(3, vec![0; 4]), &p),
        Err(DecodeError::WrongLevel { .. })
    ));
    assert!(matches!(
        dec.apply(&q(2, vec![0; 3]), &p),
        Err(DecodeError::WrongDimension { .. })
    ));
    assert!(matches!(
        dec.apply(&q(2, vec![0, 4, 0, 0]), &p),
        Err(DecodeError::LevelOutOfRange { level: 4, bits: 2 })
    ));
    assert!(dec.set_state(&[0.0; 7]).is_err());
    assert_eq!(
        dec.set_state(&[0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.1, 0.1]),
        Err(DecodeError::BadState)
    );
    assert_eq!(dec, before);
    // a batch holds at most `batch` bits, and no more than the iterations so far
    let mut batched = Decoder::new(SchemeKind::BatchedSingleBit { batch: 4 }, 4, 0.1);
    let mut batch = |bits: usize, t: u64| {
        batched
            .apply(
                &Payload::Batch(vec![true; bits]),
                &projection(t, 1, 4, 0.1, false),
            )
            .is_ok()
    };
    assert!(!batch(5, 8));
    assert!(!batch(4, 3));
    assert!(batch(4, 8));
    let mut partial = Decoder::new(SchemeKind::PartialDiffusion { coords: 2 }, 4, 1.0);
    assert!(
        partial
            .apply(&Payload::Partial(vec![1.0, f64::NAN]), &p)
            .is_err()
    );
    assert!(partial.apply(&Payload::Partial(vec![1.0]), &p).is_err());
}

proptest! {
    /// partial-diffusion: with every coordinate sent it is lossless; with fewer, the
    /// replica equals phi after m / gcd rotations of a constant phi.
    #[test]
    fn partial_diffusion_round_trips(phi in vector(6), coords in 1usize..=6, t in 0u64..1000) {
        let kind = SchemeKind::PartialDiffusion { coords };
        let mut enc = Encoder::new(kind, 6, 1.0);
        let mut dec = Decoder::new(kind, 6, 1.0);
        let mut msg = Payload::Nothing;
        for i in 0..6 {
            let p = projection(t + i, 1, 6, 0.1, false);
            enc.encode(&phi, &p, &mut msg);
            dec.apply(&msg, &p).unwrap();
            prop_assert_eq!(msg.bits(), 64 * coords as u64);
            if i == 0 && coords == 6 {
                prop_assert_eq!(dec.estimate(), &phi[..]);
            }
        }
        prop_assert_eq!(dec.estimate(), &phi[..]);
    }

    /// Full reconstruction is lossless.
    #[test]
    fn full_round_trips(phi in vector(7)) {
        let p = Projection::none();
        let mut enc = Encoder::new(SchemeKind::Full, 7, 1.0);
        let mut dec = Decoder::new(SchemeKind::Full, 7, 1.0);
        let mut msg = Payload::Nothing;
        enc.encode(&phi, &p, &mut msg);
        dec.apply(&msg, &p).unwrap();
        prop_assert_eq!(dec.estimate(), &phi[..]);
        prop_assert_eq!(msg.bits(), 7 * 64);
    }
}
