//! A client's link to the deployment's routers: opened without giving up, watched, reported.
//!
//! A node, the control service and the dashboard are zenoh clients of the routers the network
//! file lists. Zenoh's client links to the first router it reaches and, when that link is lost,
//! tries every listed router again, forever, by itself (`connect/retry`, at most
//! [`RETRY_MAX`] apart). What zenoh does not do is say so, and a client whose *first* open
//! finds no router fails at once. Both used to end the service: it exited after 10 s without a
//! router, and docker's restart back-off compounded that into minutes of lockout after a flood
//! had long ended. So here:
//!
//! - [`open_client`] retries `zenoh::open` (bounded back-off, at most [`RETRY_MAX`] between
//!   tries) until it links or the service stops: a network fault is never an exit. A
//!   configuration fault (a wrong certificate) is refused before, by the service's own check of
//!   its files, in one line with exit 2.
//! - [`watch`] follows the link afterwards (lost, back, through which router) and keeps it in
//!   a [`RouterLink`], which the health endpoints read (`503` with the reason while there is
//!   none) and which counts the losses.
//! - Warnings are rate-limited: one line when the link goes, one when it is back, and while it
//!   is down one reminder every [`REMIND_EVERY`].

use std::sync::Mutex;
use std::time::{Duration, Instant};

use tokio_util::sync::CancellationToken;

/// The longest wait between two tries to reach a router.
pub const RETRY_MAX: Duration = Duration::from_secs(2);
/// The first wait after a failed try (doubled up to [`RETRY_MAX`]).
pub const RETRY_FIRST: Duration = Duration::from_millis(250);
/// While there is no router, a warning at most this often.
pub const REMIND_EVERY: Duration = Duration::from_secs(10);
/// How often [`watch`] looks at the session's routers.
pub const WATCH_EVERY: Duration = Duration::from_millis(100);

/// A link that carries nothing (not even a keep-alive, sent every quarter of it) for this
/// long is declared dead, so a router whose host goes silent (unplugged, partitioned: no
/// reset ever comes) is left within `LEASE + RETRY_MAX` for another one. Zenoh's default is
/// 10 s: a silent router then cut its clients off the network for 12 s, which a converged
/// network pays for in MSD. A keep-alive every 0.75 s is 4 small messages a second per link.
pub const LEASE: Duration = Duration::from_secs(3);

/// How long one try to open a link (name lookup, TCP, TLS, zenoh's open) may take. Zenoh tries
/// the listed routers one after the other, the lost one first, and its default of 10 s let a
/// router that vanished (a killed container: its name no longer resolves, the lookup goes on
/// and on; a silent host: the SYN is never answered) hold every client it had for 10 s before
/// the next router was even tried. A handshake on a LAN takes milliseconds.
pub const OPEN_TIMEOUT: Duration = Duration::from_millis(1500);

/// The zenoh settings that make a lost link found and replaced in bounded time: a client's own
/// reconnection bounded like [`open_client`]'s (retries start after [`RETRY_FIRST`] and are at
/// most [`RETRY_MAX`] apart; zenoh's `connect/retry` is one object: its keys cannot be set one
/// by one while it is unset), the links' [`LEASE`] and each try's [`OPEN_TIMEOUT`].
pub fn retry_settings() -> [(&'static str, String); 4] {
    [
        (
            "connect/retry",
            format!(
                r#"{{"period_init_ms": {}, "period_max_ms": {}, "period_increase_factor": 2}}"#,
                RETRY_FIRST.as_millis(),
                RETRY_MAX.as_millis()
            ),
        ),
        ("transport/link/tx/lease", LEASE.as_millis().to_string()),
        ("transport/link/tx/keep_alive", "4".to_string()),
        (
            "transport/unicast/open_timeout",
            OPEN_TIMEOUT.as_millis().to_string(),
        ),
    ]
}

/// What a client knows of its router link, shared with its health endpoint and metrics.
#[derive(Debug)]
pub struct RouterLink {
    /// The status (its `for_secs` filled in when read), and when its state (linked or not)
    /// began.
    state: Mutex<(LinkStatus, Instant)>,
}

/// A snapshot of a [`RouterLink`].
#[derive(Debug, Clone, PartialEq)]
pub struct LinkStatus {
    pub linked: bool,
    /// Seconds in the current state.
    pub for_secs: f64,
    /// The router's zid while linked; the reason while not.
    pub detail: String,
    /// Links lost since the service started (a switch to another router between two looks
    /// counts too).
    pub losses: u64,
    /// Failed tries to open the session.
    pub failed_opens: u64,
}

impl LinkStatus {
    /// The reason a health endpoint gives while there is no link (`None` while linked).
    pub fn problem(&self) -> Option<String> {
        (!self.linked).then(|| {
            format!(
                "no zenoh router link for {:.1} s: {} (retrying)",
                self.for_secs, self.detail
            )
        })
    }
}

/// What [`RouterLink::set`] changed.
#[derive(Debug, Clone, PartialEq)]
enum Change {
    None,
    Lost,
    /// Linked again, after this long without.
    Back {
        after_secs: f64,
    },
    /// Linked through another router than at the last look (`from`: the one before).
    Switched {
        from: String,
    },
}

impl Default for RouterLink {
    fn default() -> Self {
        Self {
            state: Mutex::new((
                LinkStatus {
                    linked: false,
                    for_secs: 0.0,
                    detail: "not opened yet".into(),
                    losses: 0,
                    failed_opens: 0,
                },
                Instant::now(),
            )),
        }
    }
}

impl RouterLink {
    /// Whether the client has a router now.
    pub fn linked(&self) -> bool {
        self.status().linked
    }

    pub fn status(&self) -> LinkStatus {
        let state = self.state.lock().unwrap_or_else(|e| e.into_inner());
        LinkStatus {
            for_secs: state.1.elapsed().as_secs_f64(),
            ..state.0.clone()
        }
    }

    /// The reason a health endpoint gives while there is no link (`None` while linked).
    pub fn problem(&self) -> Option<String> {
        self.status().problem()
    }

    fn failed_open(&self, detail: String) {
        self.state
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .0
            .failed_opens += 1;
        self.set(false, detail);
    }

    /// Records what the client sees now: linked (`detail` names the router) or not (`detail`
    /// says why). A link lost, or replaced by another router's, counts as a loss.
    fn set(&self, linked: bool, detail: String) -> Change {
        let mut state = self.state.lock().unwrap_or_else(|e| e.into_inner());
        let (s, since) = &mut *state;
        let change = match (s.linked, linked) {
            (true, false) => Change::Lost,
            (false, true) => Change::Back {
                after_secs: since.elapsed().as_secs_f64(),
            },
            (true, true) if s.detail != detail => Change::Switched {
                from: s.detail.clone(),
            },
            _ => Change::None,
        };
        if matches!(change, Change::Lost | Change::Switched { .. }) {
            s.losses += 1;
        }
        if s.linked != linked {
            *since = Instant::now();
        }
        s.linked = linked;
        s.detail = detail;
        change
    }
}

/// Opens `config` as `who` (for the messages), trying again with a bounded back-off until it
/// opens or `shutdown` fires (`None` then). Each failure is recorded in `link`; a warning
/// says the first and then one every [`REMIND_EVERY`].
pub async fn open_client(
    config: zenoh::Config,
    who: &str,
    endpoints: &str,
    link: &RouterLink,
    shutdown: &CancellationToken,
) -> Option<zenoh::Session> {
    let mut wait = RETRY_FIRST;
    let mut reminded: Option<Instant> = None;
    loop {
        let opened = tokio::select! {
            _ = shutdown.cancelled() => return None,
            o = zenoh::open(config.clone()) => o,
        };
        match opened {
            Ok(session) => {
                if reminded.is_some() {
                    tracing::info!("{who}: reached a router of {endpoints}");
                }
                return Some(session);
            }
            Err(e) => {
                link.failed_open(format!("cannot reach {endpoints}: {e}"));
                if reminded.is_none_or(|t| t.elapsed() >= REMIND_EVERY) {
                    tracing::warn!(
                        "{who}: no zenoh router reachable at {endpoints} ({e}); retrying every {:.1} s at most, not exiting",
                        RETRY_MAX.as_secs_f64()
                    );
                    reminded = Some(Instant::now());
                }
            }
        }
        tokio::select! {
            _ = shutdown.cancelled() => return None,
            _ = tokio::time::sleep(wait) => {}
        }
        wait = (wait * 2).min(RETRY_MAX);
    }
}

/// Follows `session`'s router link until `shutdown`: records it in `link`, warns when it is
/// lost (and every [`REMIND_EVERY`] while it stays lost), says when it is back.
pub async fn watch(
    session: zenoh::Session,
    who: String,
    link: std::sync::Arc<RouterLink>,
    shutdown: CancellationToken,
) {
    let mut reminded = Instant::now();
    loop {
        let router = session.info().routers_zid().await.next();
        let (linked, detail) = match router {
            Some(zid) => (true, format!("router {zid}")),
            None => (false, "the router link was lost".to_string()),
        };
        match link.set(linked, detail.clone()) {
            Change::Lost => {
                tracing::warn!(
                    "{who}: lost its zenoh router link; zenoh tries every listed router (at most {:.1} s apart)",
                    RETRY_MAX.as_secs_f64()
                );
                reminded = Instant::now();
            }
            Change::Back { after_secs } => {
                let s = link.status();
                if s.losses + s.failed_opens > 0 {
                    tracing::info!("{who}: linked to {detail} again after {after_secs:.1} s");
                }
            }
            // lost and replaced between two looks (a reset link fails over in milliseconds)
            Change::Switched { from } => {
                tracing::info!("{who}: now linked to {detail} (was {from})");
            }
            Change::None if !linked && reminded.elapsed() >= REMIND_EVERY => {
                tracing::warn!(
                    "{who}: still no zenoh router link after {:.0} s; retrying",
                    link.status().for_secs
                );
                reminded = Instant::now();
            }
            Change::None => {}
        }
        tokio::select! {
            _ = shutdown.cancelled() => return,
            _ = tokio::time::sleep(WATCH_EVERY) => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lost_link_is_counted_once_and_reported_until_it_is_back() {
        let link = RouterLink::default();
        assert!(!link.linked());
        assert!(link.problem().is_some_and(|p| p.contains("not opened yet")));
        assert!(matches!(
            link.set(true, "router a".into()),
            Change::Back { .. }
        ));
        assert_eq!(link.problem(), None);
        assert_eq!(link.set(true, "router a".into()), Change::None, "no change");
        assert_eq!(link.set(false, "lost".into()), Change::Lost);
        assert_eq!(link.set(false, "lost".into()), Change::None, "no change");
        let s = link.status();
        assert_eq!((s.linked, s.losses), (false, 1));
        assert!(
            link.problem()
                .is_some_and(|p| p.contains("lost") && p.contains("retrying"))
        );
        assert!(matches!(
            link.set(true, "router b".into()),
            Change::Back { .. }
        ));
        assert_eq!(link.status().losses, 1);
        // another router between two looks: a loss too, and still linked
        assert_eq!(
            link.set(true, "router c".into()),
            Change::Switched {
                from: "router b".into()
            }
        );
        let s = link.status();
        assert_eq!((s.linked, s.losses, s.problem()), (true, 2, None));
        link.failed_open("refused".into());
        let s = link.status();
        assert_eq!((s.linked, s.losses, s.failed_opens), (false, 3, 1));
    }

    #[test]
    fn the_retry_settings_are_valid_zenoh_keys() {
        let mut c = zenoh::Config::default();
        for (k, v) in retry_settings() {
            c.insert_json5(k, &v).expect(k);
        }
    }
}
