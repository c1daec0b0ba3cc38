//! # diffusion-proto
//!
//! The wire protocol of diffusion-net (`proto/diffusion/v1/diffusion.proto`, package
//! `diffusion.v1`), compiled with prost at build time (no system `protoc`: `protox`).
//!
//! The generated types ([`pb`]) stay at the boundary: a received message is converted into a
//! domain type ([`WireUpdate`], [`Snapshot`]) with `TryFrom`, which rejects malformed input
//! with a typed [`WireError`] instead of panicking: oversize buffers, bytes that are not
//! protobuf, a missing payload, node id 0, iteration 0, NaN or infinite values, too many values.
//! Dimensions are checked against the receiver's configuration by the decoder
//! ([`Decoder::apply`](diffusion_estimator::scheme::Decoder::apply)).

mod config;
mod keys;
pub mod telemetry;

pub use keys::Keys;

use diffusion_estimator::frontier::{MAX_BATCH, MAX_QUANT_BITS, MIN_QUANT_BITS};
use diffusion_estimator::scheme::Payload;
use prost::Message;
use thiserror::Error;

pub use config::{
    LinkWeights, MAX_CONFIG_BYTES, MAX_CONFIG_NODES, MAX_RESILIENCE_WINDOW, MAX_REVOKED,
    WireConfig, is_identity_name, scheme_kind, scheme_to_proto,
};

/// The generated protobuf types.
#[allow(clippy::all, missing_docs)]
pub mod pb {
    include!(concat!(env!("OUT_DIR"), "/diffusion.v1.rs"));
}

/// Largest encoded message a receiver accepts, in bytes.
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024;
/// Largest number of values in one payload (the dimension `m` or rank `r`).
pub const MAX_VALUES: usize = 4096;

/// Why a received message was refused.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum WireError {
    #[error("message of {got} bytes exceeds the {max}-byte limit")]
    Oversize { got: usize, max: usize },
    #[error("not a valid protobuf message: {0}")]
    Malformed(String),
    #[error("update carries no payload")]
    MissingPayload,
    #[error("sender 0 is not a node id (ids are 1..=N)")]
    SenderZero,
    #[error("sequence number 0 (iterations are 1-based)")]
    SeqZero,
    #[error("payload holds a NaN or infinite value")]
    NotFinite,
    #[error("payload has {got} values, more than the limit of {max}")]
    TooManyValues { got: usize, max: usize },
    #[error("configuration carries no scheme")]
    MissingScheme,
    #[error("configuration of 0 nodes")]
    NoNodes,
    #[error("configuration of {got} nodes, more than the limit of {max}")]
    TooManyNodes { got: usize, max: usize },
    #[error("reduced-dim rank r = 0 (r is 1..=m)")]
    RankZero,
    #[error("{what} {got} is out of range")]
    Level { what: &'static str, got: u32 },
    #[error("configuration {what} has {got} values, expected {expected}")]
    Shape {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("configuration does not fit the network: {0}")]
    Config(String),
    #[error("telemetry trace refused: {0}")]
    Trace(String),
    #[error("telemetry rate {0} Hz is out of range (1..=1000 reports per second)")]
    TelemetryRate(String),
    #[error("resilience refused: {0}")]
    Resilience(String),
    #[error("revoked set refused: {0}")]
    Revoked(String),
}

/// A checked update: node `sender` (1-based) encoded `payload` at its iteration `seq` under
/// configuration `config_version`.
#[derive(Debug, Clone, PartialEq)]
pub struct WireUpdate {
    pub sender: u32,
    pub seq: u64,
    pub config_version: u64,
    pub payload: Payload,
    /// The replica after this update, every K updates (see the proto).
    pub keyframe: Option<Vec<f64>>,
}

fn check_values(values: &[f64]) -> Result<(), WireError> {
    if values.len() > MAX_VALUES {
        return Err(WireError::TooManyValues {
            got: values.len(),
            max: MAX_VALUES,
        });
    }
    if values.iter().any(|x| !x.is_finite()) {
        return Err(WireError::NotFinite);
    }
    Ok(())
}

fn check_header(sender: u32, seq: u64) -> Result<(), WireError> {
    if sender == 0 {
        return Err(WireError::SenderZero);
    }
    if seq == 0 {
        return Err(WireError::SeqZero);
    }
    Ok(())
}

fn decode_bounded<M: Message + Default>(bytes: &[u8]) -> Result<M, WireError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(WireError::Oversize {
            got: bytes.len(),
            max: MAX_MESSAGE_BYTES,
        });
    }
    M::decode(bytes).map_err(|e| WireError::Malformed(e.to_string().replace('\n', " ")))
}

impl TryFrom<pb::Update> for WireUpdate {
    type Error = WireError;

    fn try_from(msg: pb::Update) -> Result<Self, WireError> {
        use pb::update::Payload as P;
        check_header(msg.sender, msg.seq)?;
        let payload = match msg.payload.ok_or(WireError::MissingPayload)? {
            P::None(_) => Payload::Nothing,
            P::Full(v) => {
                check_values(&v.values)?;
                Payload::Estimate(v.values)
            }
            P::ReducedDim(v) => {
                check_values(&v.values)?;
                Payload::Projected(v.values)
            }
            P::SingleBitSign(bit) => Payload::SignBit(bit),
            P::SingleBitProjection(bit) => Payload::ProjectionBit(bit),
            P::AdaptiveSingleBit(bit) => Payload::AdaptiveBit(bit),
            P::PartialDiffusion(v) => {
                check_values(&v.values)?;
                Payload::Partial(v.values)
            }
            P::QuantizedDifferential(q) => {
                let bits = usize::try_from(q.bits).unwrap_or(usize::MAX);
                if !(MIN_QUANT_BITS..=MAX_QUANT_BITS).contains(&bits) {
                    return Err(WireError::Level {
                        what: "quantized-differential bits",
                        got: q.bits,
                    });
                }
                if q.levels.len() > MAX_VALUES {
                    return Err(WireError::TooManyValues {
                        got: q.levels.len(),
                        max: MAX_VALUES,
                    });
                }
                let levels = q
                    .levels
                    .iter()
                    .map(|&l| {
                        u16::try_from(l)
                            .ok()
                            .filter(|&l| u32::from(l) >> bits == 0)
                            .ok_or(WireError::Level {
                                what: "quantization level",
                                got: l,
                            })
                    })
                    .collect::<Result<Vec<u16>, WireError>>()?;
                Payload::Quantized {
                    bits: bits as u8,
                    levels,
                }
            }
            P::BatchedSingleBit(b) => {
                let count = usize::try_from(b.count).unwrap_or(usize::MAX);
                if count > MAX_BATCH {
                    return Err(WireError::TooManyValues {
                        got: count,
                        max: MAX_BATCH,
                    });
                }
                if b.packed.len() != count.div_ceil(8) {
                    return Err(WireError::Level {
                        what: "packed bytes of a bit batch",
                        got: u32::try_from(b.packed.len()).unwrap_or(u32::MAX),
                    });
                }
                Payload::Batch(
                    (0..count)
                        .map(|i| (b.packed[i / 8] >> (i % 8)) & 1 == 1)
                        .collect(),
                )
            }
        };
        let keyframe = match msg.keyframe {
            Some(v) => {
                check_values(&v.values)?;
                Some(v.values)
            }
            None => None,
        };
        Ok(Self {
            sender: msg.sender,
            seq: msg.seq,
            config_version: msg.config_version,
            payload,
            keyframe,
        })
    }
}

impl From<&WireUpdate> for pb::Update {
    fn from(u: &WireUpdate) -> Self {
        use pb::update::Payload as P;
        let payload = match &u.payload {
            Payload::Nothing => P::None(pb::Empty {}),
            Payload::Estimate(v) => P::Full(pb::Values { values: v.clone() }),
            Payload::Projected(v) => P::ReducedDim(pb::Values { values: v.clone() }),
            Payload::SignBit(bit) => P::SingleBitSign(*bit),
            Payload::ProjectionBit(bit) => P::SingleBitProjection(*bit),
            Payload::AdaptiveBit(bit) => P::AdaptiveSingleBit(*bit),
            Payload::Partial(v) => P::PartialDiffusion(pb::Values { values: v.clone() }),
            Payload::Quantized { bits, levels } => P::QuantizedDifferential(pb::Quantized {
                bits: u32::from(*bits),
                levels: levels.iter().map(|&l| u32::from(l)).collect(),
            }),
            Payload::Batch(bits) => {
                let mut packed = vec![0u8; bits.len().div_ceil(8)];
                for (i, _) in bits.iter().enumerate().filter(|(_, b)| **b) {
                    packed[i / 8] |= 1 << (i % 8);
                }
                P::BatchedSingleBit(pb::Bits {
                    count: u32::try_from(bits.len()).unwrap_or(u32::MAX),
                    packed,
                })
            }
        };
        Self {
            sender: u.sender,
            seq: u.seq,
            config_version: u.config_version,
            payload: Some(payload),
            keyframe: u
                .keyframe
                .as_ref()
                .map(|v| pb::Values { values: v.clone() }),
        }
    }
}

impl WireUpdate {
    /// The protobuf encoding.
    pub fn encode_to_vec(&self) -> Vec<u8> {
        pb::Update::from(self).encode_to_vec()
    }

    /// Decodes and checks received bytes.
    pub fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        decode_bounded::<pb::Update>(bytes)?.try_into()
    }
}

/// A checked replica snapshot (resync): the replica of node `sender` after its update `seq`.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    pub sender: u32,
    pub seq: u64,
    pub config_version: u64,
    pub replica: Vec<f64>,
}

impl TryFrom<pb::ReplicaSnapshot> for Snapshot {
    type Error = WireError;

    fn try_from(msg: pb::ReplicaSnapshot) -> Result<Self, WireError> {
        check_header(msg.sender, msg.seq)?;
        check_values(&msg.replica)?;
        Ok(Self {
            sender: msg.sender,
            seq: msg.seq,
            config_version: msg.config_version,
            replica: msg.replica,
        })
    }
}

impl From<&Snapshot> for pb::ReplicaSnapshot {
    fn from(s: &Snapshot) -> Self {
        Self {
            sender: s.sender,
            seq: s.seq,
            config_version: s.config_version,
            replica: s.replica.clone(),
        }
    }
}

impl Snapshot {
    /// The protobuf encoding.
    pub fn encode_to_vec(&self) -> Vec<u8> {
        pb::ReplicaSnapshot::from(self).encode_to_vec()
    }

    /// Decodes and checks received bytes.
    pub fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        decode_bounded::<pb::ReplicaSnapshot>(bytes)?.try_into()
    }
}

/// A checked external observation for node `node` (1-based): `d = w_o^T u + v`.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    pub node: u32,
    pub seq: u64,
    pub u: Vec<f64>,
    pub d: f64,
}

impl TryFrom<pb::Sample> for Sample {
    type Error = WireError;

    fn try_from(msg: pb::Sample) -> Result<Self, WireError> {
        check_header(msg.node, msg.seq)?;
        check_values(&msg.u)?;
        if !msg.d.is_finite() {
            return Err(WireError::NotFinite);
        }
        Ok(Self {
            node: msg.node,
            seq: msg.seq,
            u: msg.u,
            d: msg.d,
        })
    }
}

impl From<&Sample> for pb::Sample {
    fn from(s: &Sample) -> Self {
        Self {
            node: s.node,
            seq: s.seq,
            u: s.u.clone(),
            d: s.d,
        }
    }
}

impl Sample {
    /// The protobuf encoding.
    pub fn encode_to_vec(&self) -> Vec<u8> {
        pb::Sample::from(self).encode_to_vec()
    }

    /// Decodes and checks received bytes.
    pub fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        decode_bounded::<pb::Sample>(bytes)?.try_into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn update(payload: Payload) -> WireUpdate {
        WireUpdate {
            sender: 7,
            seq: 123_456,
            config_version: 3,
            payload,
            keyframe: None,
        }
    }

    #[test]
    fn every_payload_round_trips() {
        for payload in [
            Payload::Nothing,
            Payload::Estimate(vec![1.0, -2.5, 3.25, 0.0, 1e-300, -7.0]),
            Payload::Projected(vec![0.125, -4.0]),
            Payload::SignBit(true),
            Payload::SignBit(false),
            Payload::ProjectionBit(true),
            Payload::ProjectionBit(false),
            Payload::AdaptiveBit(true),
            Payload::AdaptiveBit(false),
            Payload::Partial(vec![0.5, -3.0]),
            Payload::Quantized {
                bits: 2,
                levels: vec![0, 3, 1, 2, 2, 0],
            },
            Payload::Quantized {
                bits: 16,
                levels: vec![65_535, 0, 12_345],
            },
            Payload::Batch(vec![]),
            Payload::Batch(vec![
                true, false, false, true, true, true, false, true, true,
            ]),
            Payload::Batch(vec![true; 1024]),
        ] {
            let u = update(payload);
            assert_eq!(WireUpdate::decode(&u.encode_to_vec()), Ok(u.clone()));
        }
    }

    /// A single-bit update fits in 16 bytes, for any sender id of a network up to 16 383 nodes
    /// and iterations up to 2^28 (over 8 years at 1 Hz).
    #[test]
    fn single_bit_updates_fit_in_16_bytes() {
        for payload in [
            Payload::SignBit(false),
            Payload::ProjectionBit(true),
            Payload::AdaptiveBit(true),
        ] {
            let u = WireUpdate {
                sender: 16_383,
                seq: (1 << 28) - 1,
                config_version: 127,
                payload,
                keyframe: None,
            };
            let bytes = u.encode_to_vec();
            assert!(bytes.len() <= 16, "{} bytes", bytes.len());
            // tags 4 + sender 2 + seq 4 + version 1 + bit 1 (the figure in docs/architecture.md)
            assert_eq!(bytes.len(), 12);
        }
    }

    #[test]
    fn malformed_updates_are_typed_errors() {
        let bad = |mut f: Box<dyn FnMut(&mut pb::Update)>| {
            let mut msg = pb::Update::from(&update(Payload::Estimate(vec![1.0, 2.0])));
            f(&mut msg);
            WireUpdate::decode(&msg.encode_to_vec())
        };
        assert_eq!(bad(Box::new(|m| m.sender = 0)), Err(WireError::SenderZero));
        assert_eq!(bad(Box::new(|m| m.seq = 0)), Err(WireError::SeqZero));
        assert_eq!(
            bad(Box::new(|m| m.payload = None)),
            Err(WireError::MissingPayload)
        );
        assert_eq!(
            bad(Box::new(|m| m.payload =
                Some(pb::update::Payload::Full(pb::Values {
                    values: vec![1.0, f64::NAN]
                })))),
            Err(WireError::NotFinite)
        );
        assert_eq!(
            bad(Box::new(|m| m.payload =
                Some(pb::update::Payload::ReducedDim(pb::Values {
                    values: vec![f64::INFINITY]
                })))),
            Err(WireError::NotFinite)
        );
        assert!(matches!(
            bad(Box::new(|m| m.payload =
                Some(pb::update::Payload::Full(pb::Values {
                    values: vec![0.0; MAX_VALUES + 1]
                })))),
            Err(WireError::TooManyValues { .. })
        ));
        let quantized = |bits, levels| {
            Some(pb::update::Payload::QuantizedDifferential(pb::Quantized {
                bits,
                levels,
            }))
        };
        for (bits, levels) in [
            (1, vec![0]),
            (17, vec![0]),
            (2, vec![4]),
            (16, vec![65_536]),
        ] {
            assert!(matches!(
                bad(Box::new(
                    move |m| m.payload = quantized(bits, levels.clone())
                )),
                Err(WireError::Level { .. })
            ));
        }
        let batch = |count, packed| {
            Some(pb::update::Payload::BatchedSingleBit(pb::Bits {
                count,
                packed,
            }))
        };
        assert!(matches!(
            bad(Box::new(move |m| m.payload = batch(9, vec![0]))),
            Err(WireError::Level { .. })
        ));
        assert!(matches!(
            bad(Box::new(move |m| m.payload = batch(2000, vec![0; 250]))),
            Err(WireError::TooManyValues { .. })
        ));
        assert_eq!(
            bad(Box::new(|m| m.payload =
                Some(pb::update::Payload::PartialDiffusion(pb::Values {
                    values: vec![f64::NAN]
                })))),
            Err(WireError::NotFinite)
        );
        assert!(matches!(
            WireUpdate::decode(&vec![0u8; MAX_MESSAGE_BYTES + 1]),
            Err(WireError::Oversize { .. })
        ));
        assert!(matches!(
            WireUpdate::decode(&[0xff, 0xff, 0xff]),
            Err(WireError::Malformed(_))
        ));
    }

    #[test]
    fn keyframes_round_trip_and_are_checked() {
        let mut u = update(Payload::SignBit(true));
        u.keyframe = Some(vec![0.5, -1.0, 2.0]);
        assert_eq!(WireUpdate::decode(&u.encode_to_vec()), Ok(u.clone()));
        let mut bad = pb::Update::from(&u);
        bad.keyframe = Some(pb::Values {
            values: vec![f64::NAN],
        });
        assert_eq!(
            WireUpdate::decode(&bad.encode_to_vec()),
            Err(WireError::NotFinite)
        );
    }

    #[test]
    fn samples_round_trip_and_are_checked() {
        let s = Sample {
            node: 3,
            seq: 9,
            u: vec![0.1, -0.2],
            d: 0.7,
        };
        assert_eq!(Sample::decode(&s.encode_to_vec()), Ok(s.clone()));
        let mut bad = pb::Sample::from(&s);
        bad.d = f64::INFINITY;
        assert_eq!(
            Sample::decode(&bad.encode_to_vec()),
            Err(WireError::NotFinite)
        );
        bad.node = 0;
        assert_eq!(
            Sample::decode(&bad.encode_to_vec()),
            Err(WireError::SenderZero)
        );
    }

    #[test]
    fn snapshots_round_trip_and_are_checked() {
        let s = Snapshot {
            sender: 2,
            seq: 40,
            config_version: 1,
            replica: vec![0.5, -0.25, 3.0],
        };
        assert_eq!(Snapshot::decode(&s.encode_to_vec()), Ok(s.clone()));
        let mut bad = pb::ReplicaSnapshot::from(&s);
        bad.replica[1] = f64::NAN;
        assert_eq!(
            Snapshot::decode(&bad.encode_to_vec()),
            Err(WireError::NotFinite)
        );
    }

    /// The configuration messages compile and round-trip (their domain conversions come with
    /// the control service).
    #[test]
    fn config_messages_round_trip() {
        let c = pb::NetworkConfig {
            version: 3,
            nodes: 2,
            scheme: Some(pb::SchemeConfig {
                kind: Some(pb::scheme_config::Kind::ReducedDim(2)),
            }),
            mu: vec![0.3, 0.3],
            sigma: vec![0.5, 0.5],
            projection_std: 0.5,
            self_weights: vec![0.9, 0.9],
            link_weights: vec![0.1],
            symmetric: true,
            telemetry_hz: 5.0,
            resilience: Some(pb::Resilience {
                exclude: 1,
                window: 100,
            }),
            revoked: vec!["node-2".into()],
        };
        assert_eq!(pb::NetworkConfig::decode(&*c.encode_to_vec()), Ok(c));
        let a = pb::ConfigAck {
            node: 1,
            version: 3,
            seq: 40,
        };
        assert_eq!(pb::ConfigAck::decode(&*a.encode_to_vec()), Ok(a));
    }

    proptest! {
        /// Arbitrary bytes never panic the decoders: a value or a typed error.
        #[test]
        fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
            let _ = WireUpdate::decode(&bytes);
            let _ = Snapshot::decode(&bytes);
        }

        /// Any accepted update re-encodes to an equal update.
        #[test]
        fn accepted_updates_round_trip(bytes in prop::collection::vec(any::<u8>(), 0..256)) {
            if let Ok(u) = WireUpdate::decode(&bytes) {
                prop_assert_eq!(WireUpdate::decode(&u.encode_to_vec()), Ok(u));
            }
        }

        /// Finite values of any length up to the limit round-trip exactly.
        #[test]
        fn values_round_trip(values in prop::collection::vec(-1e300f64..1e300, 0..64), seq in 1u64..u64::MAX) {
            let u = WireUpdate { sender: 1, seq, config_version: 0, payload: Payload::Projected(values), keyframe: None };
            prop_assert_eq!(WireUpdate::decode(&u.encode_to_vec()), Ok(u));
        }

        /// Arbitrary bytes never panic the sample decoder either.
        #[test]
        fn arbitrary_sample_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
            let _ = Sample::decode(&bytes);
        }
    }
}
