//! What a node answers: its `state` queryable (its replica snapshot, latest or `?seq=t`, and
//! whether it saw a neighbour leave, `?rejoin=j`) and its running configuration
//! (`node/<k>/config`). A query for an iteration the node has not done yet, but is about to, is
//! held until it has (bounded in number, distance and time), so a lockstep neighbour never
//! polls.

use std::collections::VecDeque;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use diffusion_proto::{Keys, Snapshot};
use tokio::sync::Notify;
use tokio::task::JoinHandle;
use tracing::debug;
use zenoh::Session;

use super::history::{Recorded, latest, recorded};
use super::{Presence, SentCounters};
use crate::{NodeError, zenoh_err};

/// How far ahead of this node's latest iteration a `state?seq=` query may ask and still be
/// held until the state exists (a lockstep neighbour asks for the round it is in, which this
/// node is about to finish); farther is no neighbour's honest question and gets no answer.
const PARK_AHEAD: u64 = 64;

/// Queries held at once, and for how long (the requester's own timeout ends its wait
/// earlier; the oldest held goes first when full).
const PARKED: usize = 64;
const PARK_FOR: Duration = Duration::from_secs(2);

/// A `state?seq=` query for an iteration this node has not done yet, answered when it has.
struct Parked {
    seq: u64,
    query: zenoh::query::Query,
    until: tokio::time::Instant,
}

/// What the `state` queryable reads: the snapshots, the byte counters, the neighbours'
/// presence (for `?rejoin=`), and the signal that a new iteration was recorded.
pub(super) struct StateServed {
    pub history: Arc<Mutex<VecDeque<Recorded>>>,
    pub sent: Arc<SentCounters>,
    pub presence: Arc<Vec<Presence>>,
    pub neighbours: Vec<usize>,
    pub recorded: Arc<Notify>,
}

/// Declares node `id`'s `state` queryable and answers it until the task is aborted.
pub(super) async fn state(
    session: &Session,
    keys: &Keys,
    id: usize,
    served: StateServed,
) -> Result<JoinHandle<()>, NodeError> {
    let queryable = session
        .declare_queryable(keys.state(id))
        .await
        .map_err(zenoh_err)?;
    let StateServed {
        history,
        sent,
        presence,
        neighbours,
        recorded: notify,
    } = served;
    let key = keys.state(id);
    Ok(tokio::spawn(async move {
        let reply = |query: zenoh::query::Query, s: Snapshot| {
            let (key, sent) = (key.clone(), sent.clone());
            async move {
                let bytes = s.encode_to_vec();
                let len = bytes.len() as u64;
                match query.reply(key.as_str(), bytes).await {
                    Ok(()) => {
                        sent.replies.fetch_add(len, Ordering::Relaxed);
                    }
                    Err(e) => debug!("state reply failed: {e}"),
                }
            }
        };
        let mut parked: VecDeque<Parked> = VecDeque::new();
        loop {
            let next_expiry = parked.iter().map(|p| p.until).min();
            tokio::select! {
                query = queryable.recv_async() => {
                    let Ok(query) = query else { break };
                    let wanted: Option<u64> =
                        query.parameters().get("seq").and_then(|s| s.parse().ok());
                    // `?rejoin=j`: neighbour j starting asks whether it restarted; only a node
                    // that saw j's token go away answers (with its latest snapshot)
                    if let Some(j) = query.parameters().get("rejoin") {
                        let left = j
                            .parse::<usize>()
                            .ok()
                            .and_then(|j| neighbours.iter().position(|&n| n + 1 == j))
                            .is_some_and(|slot| {
                                presence[slot].departures.load(Ordering::Relaxed) > 0
                            });
                        if !left {
                            continue;
                        }
                    }
                    let (snapshot, last) = {
                        let h = history.lock().unwrap_or_else(|e| e.into_inner());
                        (recorded(&h, wanted), latest(&h))
                    };
                    match (snapshot, wanted) {
                        (Some(s), _) => reply(query, s).await,
                        // not done yet: held until it is (no polling by the asker)
                        (None, Some(seq)) if seq > last && seq - last <= PARK_AHEAD => {
                            if parked.len() == PARKED {
                                parked.pop_front();
                            }
                            parked.push_back(Parked {
                                seq,
                                query,
                                until: tokio::time::Instant::now() + PARK_FOR,
                            });
                        }
                        _ => {}
                    }
                }
                _ = notify.notified(), if !parked.is_empty() => {
                    let ready: Vec<(Parked, Option<Snapshot>)> = {
                        let h = history.lock().unwrap_or_else(|e| e.into_inner());
                        let last = latest(&h);
                        let (ready, waiting): (Vec<Parked>, Vec<Parked>) =
                            parked.drain(..).partition(|p| p.seq <= last);
                        parked.extend(waiting);
                        ready
                            .into_iter()
                            .map(|p| {
                                let s = recorded(&h, Some(p.seq));
                                (p, s)
                            })
                            .collect()
                    };
                    for (p, s) in ready {
                        if let Some(s) = s {
                            reply(p.query, s).await;
                        }
                    }
                }
                _ = tokio::time::sleep_until(
                    next_expiry.unwrap_or_else(tokio::time::Instant::now)
                ), if next_expiry.is_some() => {
                    let now = tokio::time::Instant::now();
                    parked.retain(|p| p.until > now);
                }
            }
        }
    }))
}

/// Declares node `id`'s `node/<k>/config` queryable: the configuration it runs, as received
/// (none under version 0), for a control service that lost its state.
pub(super) async fn running_config(
    session: &Session,
    keys: &Keys,
    id: usize,
    running: Arc<Mutex<Option<Vec<u8>>>>,
    sent: Arc<SentCounters>,
) -> Result<JoinHandle<()>, NodeError> {
    let queryable = session
        .declare_queryable(keys.node_config(id))
        .await
        .map_err(zenoh_err)?;
    let key = keys.node_config(id);
    Ok(tokio::spawn(async move {
        while let Ok(query) = queryable.recv_async().await {
            let bytes = running.lock().unwrap_or_else(|e| e.into_inner()).clone();
            if let Some(bytes) = bytes {
                let len = bytes.len() as u64;
                match query.reply(key.as_str(), bytes).await {
                    Ok(()) => {
                        sent.replies.fetch_add(len, Ordering::Relaxed);
                    }
                    Err(e) => debug!("config reply failed: {e}"),
                }
            }
        }
    }))
}
