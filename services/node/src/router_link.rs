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
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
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
    linked: AtomicBool,
    /// Links lost since the service started.
    losses: AtomicU64,
    /// Failed tries to open the session.
    failed_opens: AtomicU64,
    state: Mutex<LinkState>,
}

#[derive(Debug)]
struct LinkState {
    /// When the current state (linked or not) began.
    since: Instant,
    /// Why there is no link (the last error), or which router it is.
    detail: String,
}

/// A snapshot of a [`RouterLink`].
#[derive(Debug, Clone, PartialEq)]
pub struct LinkStatus {
    pub linked: bool,
    /// Seconds in the current state.
    pub for_secs: f64,
    /// The router's zid while linked; the reason while not.
    pub detail: String,
    pub losses: u64,
    pub failed_opens: u64,
}

impl Default for RouterLink {
    fn default() -> Self {
        Self {
            linked: AtomicBool::new(false),
            losses: AtomicU64::new(0),
            failed_opens: AtomicU64::new(0),
            state: Mutex::new(LinkState {
                since: Instant::now(),
                detail: "not opened yet".into(),
            }),
        }
    }
}

impl RouterLink {
    /// Whether the client has a router now.
    pub fn linked(&self) -> bool {
        self.linked.load(Ordering::Acquire)
    }

    pub fn status(&self) -> LinkStatus {
        let s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        LinkStatus {
            linked: self.linked(),
            for_secs: s.since.elapsed().as_secs_f64(),
            detail: s.detail.clone(),
            losses: self.losses.load(Ordering::Relaxed),
            failed_opens: self.failed_opens.load(Ordering::Relaxed),
        }
    }

    /// The reason a health endpoint gives while there is no link (`None` while linked).
    pub fn problem(&self) -> Option<String> {
        let s = self.status();
        (!s.linked).then(|| {
            format!(
                "no zenoh router link for {:.1} s: {} (retrying)",
                s.for_secs, s.detail
            )
        })
    }

    /// Records a change; `true` when it is one (linked became unlinked or back).
    fn set(&self, linked: bool, detail: String) -> bool {
        let mut s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        let was = self.linked.swap(linked, Ordering::AcqRel);
        if was != linked {
            s.since = Instant::now();
            if was {
                self.losses.fetch_add(1, Ordering::Relaxed);
            }
        }
        s.detail = detail;
        was != linked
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
                link.failed_opens.fetch_add(1, Ordering::Relaxed);
                link.set(false, format!("cannot reach {endpoints}: {e}"));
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
        match router {
            Some(zid) => {
                let was_down = link.status();
                let now = format!("router {zid}");
                if was_down.linked && was_down.detail != now {
                    // lost and replaced between two looks (a reset link fails over in
                    // milliseconds): a loss all the same
                    link.losses.fetch_add(1, Ordering::Relaxed);
                    tracing::info!("{who}: now linked to {now} (was {})", was_down.detail);
                    link.set(true, now);
                } else if link.set(true, now) && was_down.losses + was_down.failed_opens > 0 {
                    tracing::info!(
                        "{who}: linked to router {zid} again after {:.1} s",
                        was_down.for_secs
                    );
                }
            }
            None => {
                if link.set(false, "the router link was lost".into()) {
                    tracing::warn!(
                        "{who}: lost its zenoh router link; zenoh tries every listed router (at most {:.1} s apart)",
                        RETRY_MAX.as_secs_f64()
                    );
                    reminded = Instant::now();
                } else if reminded.elapsed() >= REMIND_EVERY {
                    tracing::warn!(
                        "{who}: still no zenoh router link after {:.0} s; retrying",
                        link.status().for_secs
                    );
                    reminded = Instant::now();
                }
            }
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
        assert!(link.set(true, "router a".into()));
        assert_eq!(link.problem(), None);
        assert!(!link.set(true, "router a".into()), "no change");
        assert!(link.set(false, "lost".into()));
        assert!(!link.set(false, "lost".into()), "no change");
        let s = link.status();
        assert_eq!((s.linked, s.losses), (false, 1));
        assert!(
            link.problem()
                .is_some_and(|p| p.contains("lost") && p.contains("retrying"))
        );
        assert!(link.set(true, "router b".into()));
        assert_eq!(link.status().losses, 1);
    }

    #[test]
    fn the_retry_settings_are_valid_zenoh_keys() {
        let mut c = zenoh::Config::default();
        for (k, v) in retry_settings() {
            c.insert_json5(k, &v).expect(k);
        }
    }
}
