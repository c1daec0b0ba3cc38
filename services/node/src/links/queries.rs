//! The queries a node asks of others: a neighbour's replica snapshot (resync), whether it is
//! rejoining a running network (the neighbours' latest rounds), and the control service's
//! current configuration. Every reply is hostile until checked: a snapshot must name the node
//! asked and, when a seq was asked for, be exactly at it.

use std::time::Duration;

use diffusion_proto::{Keys, Snapshot};
use tracing::debug;
use zenoh::Session;

/// Asks neighbour `k` (0-based) for its replica snapshot: at exactly `seq` (lockstep: the
/// neighbour holds the query until it has done round `seq` and answers then, so nobody polls;
/// asked again only if a query ended unanswered; free-running: the seq of the newest update
/// held from it), or its latest (`None`: nothing held). Every reply is looked at (no consolidation:
/// another queryable on the same key must not hide the real one); only a snapshot that names
/// `k` and, when asked for, exactly `seq` is taken, so an answer cannot move the replica past
/// what its sender was heard to send. Gives up when `alive` turns false (the neighbour's
/// liveliness token went away: it will not get there).
pub(crate) async fn fetch_state(
    session: &Session,
    keys: &Keys,
    k: usize,
    seq: Option<u64>,
    timeout: Duration,
    alive: impl Fn() -> bool,
) -> Option<Snapshot> {
    let selector = match seq {
        Some(seq) => format!("{}?seq={seq}", keys.state(k + 1)),
        None => keys.state(k + 1),
    };
    let deadline = tokio::time::Instant::now() + timeout;
    loop {
        let left = deadline.saturating_duration_since(tokio::time::Instant::now());
        if left.is_zero() || !alive() {
            return None;
        }
        if let Some(s) = query_snapshot(session, &selector, k, seq, left).await {
            return Some(s);
        }
        // unanswered: the neighbour held the query longer than it holds any, or is an older
        // node that does not hold them
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

/// One query of `selector` (a `state` key of neighbour `k`, 0-based): the first reply that
/// decodes, names `k` and, when `seq` is given, is exactly at `seq`. Every reply is looked at
/// (no consolidation: another queryable on the same key must not hide the real one).
async fn query_snapshot(
    session: &Session,
    selector: &str,
    k: usize,
    seq: Option<u64>,
    timeout: Duration,
) -> Option<Snapshot> {
    let replies = session
        .get(selector)
        .consolidation(zenoh::query::ConsolidationMode::None)
        .timeout(timeout)
        .await
        .ok()?;
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.into_result()
            && let Ok(s) = Snapshot::decode(&sample.payload().to_bytes())
            && s.sender as usize == k + 1
            && seq.is_none_or(|seq| s.seq == seq)
        {
            return Some(s);
        }
    }
    None
}

/// Node `me` (1-based) starting: the latest rounds of those of its neighbours `ks` (0-based)
/// that saw it leave before (`state?rejoin=<me>`: a neighbour answers with its latest
/// snapshot only if it saw `me`'s liveliness token go away, so at a network's first start
/// nobody answers), one query each, all at once, within `timeout`. Empty: `me` is not
/// rejoining a running network.
pub(crate) async fn latest_rounds(
    session: &Session,
    keys: &Keys,
    me: usize,
    ks: &[usize],
    timeout: Duration,
) -> Vec<u64> {
    latest_snapshots(session, keys, me, ks, timeout)
        .await
        .into_iter()
        .map(|s| s.seq)
        .collect()
}

/// [`latest_rounds`]'s answers whole: the latest snapshots of the neighbours `ks` (0-based)
/// that saw node `me` (1-based) leave, each naming the neighbour asked (a free-running node
/// that restarts takes its first estimate from them).
pub(crate) async fn latest_snapshots(
    session: &Session,
    keys: &Keys,
    me: usize,
    ks: &[usize],
    timeout: Duration,
) -> Vec<Snapshot> {
    let mut queries = tokio::task::JoinSet::new();
    for &k in ks {
        let (session, key) = (
            session.clone(),
            format!("{}?rejoin={me}", keys.state(k + 1)),
        );
        queries.spawn(async move { query_snapshot(&session, &key, k, None, timeout).await });
    }
    queries.join_all().await.into_iter().flatten().collect()
}

/// Asks the control service for the current configuration (`None` when none answers within
/// `timeout`, e.g. no control service is running: the node keeps the one it started with).
pub(crate) async fn fetch_config(
    session: &Session,
    keys: &Keys,
    timeout: Duration,
) -> Option<Vec<u8>> {
    let replies = session
        .get(keys.config())
        .timeout(timeout)
        .await
        .map_err(|e| debug!("config query failed: {e}"))
        .ok()?;
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.into_result() {
            return Some(sample.payload().to_bytes().into_owned());
        }
    }
    None
}
