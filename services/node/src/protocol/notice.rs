//! What the protocol tells the shell to log. Refusals are warnings the shell rate-limits per
//! neighbour and kind ([`Notice::warning`], [`crate::warnings`]): anyone who reaches the router
//! can make a node refuse messages as fast as it can send them. The rest are events said once.

use std::fmt;

use diffusion_estimator::error::DecodeError;
use diffusion_estimator::node::ReceiveError;
use diffusion_estimator::scheme::SchemeKind;
use diffusion_proto::WireError;

/// One thing worth a log line. Node indices are 0-based, as in the core; the lines name them
/// 1-based.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Notice {
    /// Bytes on neighbour `from`'s update key did not decode.
    Malformed {
        slot: usize,
        from: usize,
        error: WireError,
    },
    /// An update on neighbour `from`'s key named sender `named` (1-based).
    ForgedSender {
        slot: usize,
        from: usize,
        named: u32,
    },
    /// An update of `from` with more values than dimension `m` allows.
    Oversize { slot: usize, from: usize, m: usize },
    /// The core refused update `seq` of `from` as undecodable for its scheme.
    Refused {
        slot: usize,
        from: usize,
        seq: u64,
        reason: DecodeError,
    },
    /// Well formed, beyond what the sender can plausibly have sent.
    Implausible { slot: usize, error: ReceiveError },
    /// Updates of `from` are of a configuration version this node does not know yet (held).
    UnknownVersion {
        slot: usize,
        from: usize,
        version: u64,
    },
    /// A configuration message refused (`version`: when it decoded far enough to tell).
    ConfigRefused { version: Option<u64>, error: String },
    /// A configuration added to the core, to be switched to.
    ConfigReceived {
        version: u64,
        kind: SchemeKind,
        mu: f64,
    },
    /// The node runs `version` from iteration `seq`.
    Switched {
        version: u64,
        seq: u64,
        kind: SchemeKind,
    },
    /// The core could not switch to `version` (the node goes on under the one it runs).
    SwitchFailed { version: u64, error: String },
    /// Neighbour `k`'s liveliness token came back: it restarted.
    Restarted { k: usize },
    /// Neighbour `k` counts (again) in the combination, or no longer.
    Live { k: usize, live: bool },
    /// Configuration `version` revokes neighbour `k` (or, `revoked: false`, takes it back).
    Revoked {
        k: usize,
        version: u64,
        revoked: bool,
    },
    /// Configuration `version` revokes this node itself: its neighbours drop what it sends.
    SelfRevoked { version: u64 },
}

impl Notice {
    /// For a refusal: the rate-limiting key (neighbour slot or none, kind). `None`: an event,
    /// said each time.
    pub fn warning(&self) -> Option<(Option<usize>, &'static str)> {
        match self {
            Self::Malformed { slot, .. } => Some((Some(*slot), "malformed")),
            Self::ForgedSender { slot, .. } => Some((Some(*slot), "forged sender")),
            Self::Oversize { slot, .. } => Some((Some(*slot), "oversize")),
            Self::Refused { slot, .. } => Some((Some(*slot), "refused")),
            Self::Implausible { slot, .. } => Some((Some(*slot), "implausible")),
            Self::UnknownVersion { slot, .. } => Some((Some(*slot), "unknown version")),
            Self::ConfigRefused { .. } => Some((None, "config")),
            _ => None,
        }
    }

    /// Whether it says a neighbour left (not news while the node itself stops).
    pub fn is_departure(&self) -> bool {
        matches!(self, Self::Live { live: false, .. })
    }

    /// Whether the line is a warning (refusals, a failed switch) rather than information.
    pub fn is_warning(&self) -> bool {
        self.warning().is_some()
            || matches!(
                self,
                Self::SwitchFailed { .. }
                    | Self::SelfRevoked { .. }
                    | Self::Revoked { revoked: true, .. }
            )
    }
}

impl fmt::Display for Notice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Malformed { from, error, .. } => write!(
                f,
                "malformed update on node {}'s key dropped: {error}",
                from + 1
            ),
            Self::ForgedSender { from, named, .. } => write!(
                f,
                "update naming sender {named} on node {}'s key refused",
                from + 1
            ),
            Self::Oversize { from, m, .. } => write!(
                f,
                "update of node {} with more values than dimension {m} allows refused",
                from + 1
            ),
            Self::Refused {
                from, seq, reason, ..
            } => write!(f, "update {seq} of node {} refused: {reason}", from + 1),
            Self::Implausible { error, .. } => write!(f, "{error}"),
            Self::UnknownVersion { from, version, .. } => write!(
                f,
                "updates of node {} are of configuration {version}, unknown here: held until it arrives",
                from + 1
            ),
            Self::ConfigRefused {
                version: None,
                error,
            } => write!(f, "configuration refused: {error}"),
            Self::ConfigRefused {
                version: Some(v),
                error,
            } => write!(f, "configuration {v} refused: {error}"),
            Self::ConfigReceived { version, kind, mu } => {
                write!(f, "configuration {version} received ({kind}, mu {mu})")
            }
            Self::Switched { version, seq, kind } => {
                write!(
                    f,
                    "runs configuration {version} from iteration {seq} ({kind})"
                )
            }
            Self::SwitchFailed { version, error } => {
                write!(f, "cannot switch to configuration {version}: {error}")
            }
            Self::Restarted { k } => write!(f, "neighbour {} restarted", k + 1),
            Self::Live { k, live: true } => write!(f, "neighbour {} is back", k + 1),
            Self::Live { k, live: false } => {
                write!(f, "neighbour {} is gone: weights renormalized", k + 1)
            }
            Self::Revoked {
                k,
                version,
                revoked: true,
            } => write!(
                f,
                "neighbour {} revoked by configuration {version}: its updates, state and telemetry are dropped",
                k + 1
            ),
            Self::Revoked {
                k,
                version,
                revoked: false,
            } => write!(
                f,
                "neighbour {} no longer revoked (configuration {version}): taken back once it sends",
                k + 1
            ),
            Self::SelfRevoked { version } => write!(
                f,
                "this node's identity is revoked by configuration {version}: its neighbours drop what it sends"
            ),
        }
    }
}
