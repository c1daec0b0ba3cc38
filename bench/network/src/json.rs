//! The `--json` document of `netbench` as typed records: its shape is written down here once
//! and checked by the compiler. A figure that is missing or not finite is written as `null`.

use std::collections::BTreeMap;

use serde::Serialize;

/// The whole document.
#[derive(Debug, Serialize)]
pub(crate) struct Report {
    /// With `--tls`, by scheme label (`null` without).
    pub(crate) tls: Option<BTreeMap<String, TlsScheme>>,
    pub(crate) settings: Settings,
    pub(crate) ping_pong: PingPongSummary,
    /// By scheme label.
    pub(crate) lockstep: BTreeMap<String, LockstepScheme>,
    /// By scheme label, every scheme of paper-fig3 and paper-fig4.
    pub(crate) bytes_per_update: BTreeMap<String, BytesPerUpdate>,
}

/// What was measured, and how.
#[derive(Debug, Serialize)]
pub(crate) struct Settings {
    pub(crate) scenario: String,
    pub(crate) nodes: usize,
    /// `per-node` or `shared`.
    pub(crate) sessions: &'static str,
    pub(crate) rounds_n: u64,
    pub(crate) rounds_2n: u64,
    pub(crate) repeats: usize,
    pub(crate) pings: u64,
    pub(crate) ping_bytes: u64,
    pub(crate) bytes_iterations: u64,
    pub(crate) keyframe_every: u64,
    pub(crate) seed: u64,
    pub(crate) method: &'static str,
}

impl Settings {
    pub(crate) const METHOD: &'static str = "rounds/s = (2N-1) rounds timed inside the 2N run by a telemetry subscriber (startup and linger excluded); wall diff = N / (wall(2N) - wall(N)); best = fastest of the repeats; paired ratio = per repeat, telemetry rounds/s ÷ that repeat's ping-pong rt/s";
}

/// zenoh's ping-pong over the repeats.
#[derive(Debug, Serialize)]
pub(crate) struct PingPongSummary {
    pub(crate) best_round_trips_per_sec: Option<f64>,
    pub(crate) median_round_trips_per_sec: Option<f64>,
    pub(crate) repeats: Vec<PingPongRepeat>,
}

/// zenoh's ping-pong in one repeat.
#[derive(Debug, Serialize)]
pub(crate) struct PingPongRepeat {
    pub(crate) round_trips_per_sec: f64,
    pub(crate) round_trips: u64,
    pub(crate) lost: u64,
    pub(crate) median_micros: f64,
    pub(crate) p99_micros: f64,
    pub(crate) payload_bytes: usize,
}

/// One scheme in lockstep over the repeats.
#[derive(Debug, Serialize)]
pub(crate) struct LockstepScheme {
    pub(crate) best_rounds_per_sec: Option<f64>,
    pub(crate) median_rounds_per_sec: Option<f64>,
    pub(crate) wall_diff_rounds_per_sec_of_min_walls: Option<f64>,
    pub(crate) median_wall_diff_rounds_per_sec: Option<f64>,
    pub(crate) median_secs_to_all_past_round_1: Option<f64>,
    pub(crate) median_secs_after_all_past_last_round: Option<f64>,
    pub(crate) ratio_best_to_best_ping_pong: Option<f64>,
    pub(crate) median_paired_ratio: Option<f64>,
    pub(crate) repeats: Vec<LockstepRepeat>,
}

/// One scheme in lockstep in one repeat (the N and the 2N run).
#[derive(Debug, Serialize)]
pub(crate) struct LockstepRepeat {
    /// 1-based.
    pub(crate) repeat: usize,
    pub(crate) wall_secs_n: f64,
    pub(crate) wall_secs_2n: f64,
    pub(crate) telemetry_rounds_per_sec: Option<f64>,
    pub(crate) wall_diff_rounds_per_sec: Option<f64>,
    pub(crate) resyncs: u64,
    pub(crate) updates_dropped: u64,
    pub(crate) encoded_bytes_sent_2n: u64,
    pub(crate) ping_pong_round_trips_per_sec: f64,
    pub(crate) ratio_to_ping_pong: Option<f64>,
}

/// The encoded bytes per update of one scheme (the sizes `null` when it sends nothing).
#[derive(Debug, Serialize)]
pub(crate) struct BytesPerUpdate {
    pub(crate) sent: bool,
    pub(crate) stateful: bool,
    pub(crate) payload_bits: u64,
    pub(crate) updates: u64,
    pub(crate) mean_bytes: Option<f64>,
    pub(crate) min_bytes: Option<usize>,
    pub(crate) max_bytes: Option<usize>,
    pub(crate) keyframe_message_mean_bytes: Option<f64>,
    pub(crate) amortised_bytes_with_keyframes: Option<f64>,
}

/// One scheme over a router, plaintext against TLS, over the repeats.
#[derive(Debug, Serialize)]
pub(crate) struct TlsScheme {
    pub(crate) best_plaintext_rounds_per_sec: Option<f64>,
    pub(crate) best_tls_rounds_per_sec: Option<f64>,
    pub(crate) ratio_best_tls_to_best_plaintext: Option<f64>,
    pub(crate) median_paired_ratio: Option<f64>,
    pub(crate) repeats: Vec<TlsRepeat>,
}

/// One scheme over a router, plaintext against TLS, in one repeat.
#[derive(Debug, Serialize)]
pub(crate) struct TlsRepeat {
    /// 1-based.
    pub(crate) repeat: usize,
    pub(crate) plaintext_rounds_per_sec: Option<f64>,
    pub(crate) tls_rounds_per_sec: Option<f64>,
    pub(crate) ratio: Option<f64>,
    pub(crate) resyncs: u64,
}
