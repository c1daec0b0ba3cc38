//! What is known of one node ([`Seen`]), the record every callback updates, and what cannot be
//! trusted in its telemetry ([`distrust`]).

use std::time::Instant;

use diffusion_proto::pb;

/// What is known of one node.
#[derive(Debug, Default)]
pub(super) struct Seen {
    /// Liveliness tokens of this id present (a restarted node's new token can arrive before
    /// the old one's removal).
    pub(super) tokens: u32,
    /// Heard of at all (token, ack or telemetry): only those appear in
    /// [`Nodes::live`](crate::nodes::Nodes::live).
    pub(super) heard: bool,
    /// The highest version it acknowledged (by `ConfigAck` or telemetry).
    pub(super) acked: Option<u64>,
    /// The version its latest ack or telemetry named.
    pub(super) running: u64,
    pub(super) telemetry: Option<pb::Telemetry>,
    pub(super) last_seen: Option<Instant>,
    /// What cannot be trusted in its latest telemetry ([`distrust`]).
    pub(super) distrust: Option<String>,
}

/// Beyond this magnitude an estimate is no estimate (the nodes' default
/// `limits.max_abs_value`): the node diverged, or lies.
const MAX_ESTIMATE: f64 = 1e4;

/// What cannot be trusted in a telemetry report: a non-finite or negative MSD, a non-finite
/// estimate or one beyond [`MAX_ESTIMATE`], an estimate of another dimension than its peers'.
pub(super) fn distrust(t: &pb::Telemetry) -> Option<String> {
    if t.estimate.iter().any(|x| !x.is_finite()) {
        return Some("reports a non-finite estimate".into());
    }
    if let Some(msd) = t.msd
        && !(msd.is_finite() && msd >= 0.0)
    {
        return Some(format!("reports an impossible MSD ({msd})"));
    }
    let largest = t.estimate.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    if largest > MAX_ESTIMATE {
        return Some(format!(
            "reports an estimate of magnitude {largest:.3e}, beyond {MAX_ESTIMATE:e}: diverged or lying"
        ));
    }
    None
}

impl Seen {
    pub(super) fn alive(&self) -> bool {
        self.tokens > 0
    }

    pub(super) fn has_applied(&self, version: u64) -> bool {
        self.acked.is_some_and(|a| a >= version)
    }

    /// The node says it runs `version`; it acknowledges only a version this service issued
    /// (`<= issued`): one it never issued (a forged ack, `u64::MAX`) is shown as a problem
    /// and never counts as applied.
    pub(super) fn acknowledge(&mut self, version: u64, issued: u64) -> bool {
        self.running = version;
        if version > issued || self.has_applied(version) {
            return false;
        }
        self.acked = Some(version);
        true
    }
}
