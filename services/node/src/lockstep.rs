//! Lockstep mode: deterministic rounds. Round `t`: adapt and send update `t`, collect every
//! live neighbour's update `t` that is due (a batched neighbour sends only at its batch ends;
//! a short grace), fetch whatever is still missing or out of order from the neighbours'
//! `state` queryables (`?seq=t`, which answers once that neighbour has done round `t`),
//! combine. A lost update and a slow neighbour end the same way, exactly, so the run equals
//! the simulator's trial.

use std::collections::BTreeMap;
use std::sync::atomic::Ordering;
use std::time::Duration;

use diffusion_proto::{Sample, WireUpdate};
use tokio_util::sync::CancellationToken;
use zenoh::Session;

use crate::links::{Queues, fetch_state};
use crate::shell::Shell;
use crate::{Feed, NodeError, NodeReport, NodeSpec};

/// How long a round waits for the updates themselves before asking the missing neighbours'
/// state queryables.
const RESYNC_GRACE: Duration = Duration::from_millis(20);

/// Updates held per neighbour that arrived ahead of their round.
const EARLY: usize = 64;

/// An update of neighbour slot `slot` received during round `t`: applied now if it is of this
/// round (no longer missing) or late (applied in order, or refused as stale when a resync
/// already covered it), held if it is ahead.
fn take(
    shell: &mut Shell,
    early: &mut [BTreeMap<u64, WireUpdate>],
    missing: &mut Vec<usize>,
    t: u64,
    slot: usize,
    update: WireUpdate,
) {
    if update.seq > t {
        let held = &mut early[slot];
        if held.len() < EARLY {
            held.insert(update.seq, update);
        }
        return;
    }
    if update.seq == t {
        missing.retain(|&x| x != slot);
    }
    shell.deliver(slot, update);
}

pub(crate) async fn run(
    session: &Session,
    spec: &NodeSpec,
    mut shell: Shell,
    mut queues: Queues,
    mut feed: Feed,
    shutdown: CancellationToken,
) -> Result<NodeReport, NodeError> {
    if let Err(missing) = shell.links.wait_for_neighbours(spec.startup_timeout).await {
        return Err(NodeError::NeighboursAbsent {
            missing,
            waited: spec.startup_timeout,
        });
    }
    shell.start_config(session, &mut queues.configs).await?;
    let slots = shell.links.neighbours.len();
    let mut early: Vec<BTreeMap<u64, WireUpdate>> = vec![BTreeMap::new(); slots];
    loop {
        if shutdown.is_cancelled() || spec.iterations.is_some_and(|n| shell.core.iteration() >= n) {
            break;
        }
        if !shell.wait_while_frozen(&shutdown).await {
            break;
        }
        // configurations from the control service take effect at this round boundary
        while let Ok(bytes) = queues.configs.try_recv() {
            shell.on_config(&bytes);
        }
        shell.switch_if_due().await?;
        let (t, payload) = match &mut feed {
            Feed::Synthetic => shell.core.adapt_and_encode(),
            Feed::Csv { rows, next } => {
                let Some(o) = rows.get(*next) else { break };
                *next += 1;
                match shell.core.adapt_and_encode_with(&o.u, o.d) {
                    Ok(sent) => sent,
                    Err(_) => {
                        shell.bad_samples += 1;
                        continue;
                    }
                }
            }
            Feed::Samples => {
                let Some(rx) = queues.samples.as_mut() else {
                    break;
                };
                let bytes = tokio::select! {
                    _ = shutdown.cancelled() => break,
                    s = rx.recv() => match s { Some(s) => s, None => break },
                };
                match Sample::decode(&bytes)
                    .ok()
                    .map(|s| shell.core.adapt_and_encode_with(&s.u, s.d))
                {
                    Some(Ok(sent)) => sent,
                    _ => {
                        shell.bad_samples += 1;
                        continue;
                    }
                }
            }
        };
        shell.refresh_presence(None);
        shell.send(t, payload).await?;

        // Collect the live neighbours' updates of round t that are due.
        let mut missing: Vec<usize> = (0..slots)
            .filter(|&s| {
                shell.links.alive(s) && shell.core.expects_update(shell.links.neighbours[s], t)
            })
            .collect();
        // (an update is held only ahead of its round, and its round takes it)
        for (slot, held) in early.iter_mut().enumerate() {
            if let Some(u) = held.remove(&t) {
                shell.deliver(slot, u);
                missing.retain(|&x| x != slot);
            }
        }
        // what arrived already, due or not (a neighbour that switched out of a batched scheme
        // sends before this node knows it will)
        while let Ok((slot, bytes)) = queues.updates.try_recv() {
            if let Some(update) = shell.accept(slot, &bytes) {
                take(&mut shell, &mut early, &mut missing, t, slot, update);
            }
        }
        let start = tokio::time::Instant::now();
        let deadline = start + spec.round_timeout;
        let grace = start + RESYNC_GRACE.min(spec.round_timeout);
        while !missing.is_empty() {
            let (slot, bytes) = tokio::select! {
                _ = shutdown.cancelled() => break,
                _ = tokio::time::sleep_until(grace) => break,
                s = queues.updates.recv() => match s { Some(s) => s, None => break },
            };
            if let Some(update) = shell.accept(slot, &bytes) {
                take(&mut shell, &mut early, &mut missing, t, slot, update);
            }
        }
        // Whoever is live and missing or behind gets its replica from its state queryable.
        let me = shell.core.index();
        let mut behind: Vec<usize> = missing;
        behind.extend((0..slots).filter(|&s| shell.core.is_behind(shell.links.neighbours[s])));
        behind.sort_unstable();
        behind.dedup();
        for slot in behind {
            let k = shell.links.neighbours[slot];
            if !shell.links.alive(slot) || shell.faults.is_cut(me, k) {
                continue;
            }
            let left = deadline.saturating_duration_since(tokio::time::Instant::now());
            match fetch_state(session, &shell.links.keys, k, Some(t), left).await {
                Some(s) => shell.resynced(k, s.seq, s.config_version, &s.replica),
                None => {
                    shell.warnings.warn(Some(slot), "no state", || {
                        format!(
                            "node {}: no state of node {} for round {t}: its replica stays behind",
                            me + 1,
                            k + 1
                        )
                    });
                }
            }
        }
        shell.core.combine();
        shell.note_progress();
        shell.serve_inspection();
        let last = spec.iterations == Some(t);
        if last || t.is_multiple_of(spec.telemetry_every.max(1)) {
            shell.links.publish_telemetry(&shell.telemetry()).await?;
        }
    }
    // Keep serving resync queries until every live neighbour reported our last round (their
    // telemetry), so a slower neighbour can still resync from us; bounded by the round timeout.
    let done = shell.core.iteration();
    if shell.core.iteration() > 0 && spec.iterations.is_none_or(|n| n != done) {
        shell.links.publish_telemetry(&shell.telemetry()).await?;
    }
    let linger = tokio::time::Instant::now() + spec.round_timeout;
    while (0..slots)
        .any(|s| shell.links.alive(s) && shell.links.reported[s].load(Ordering::Relaxed) < done)
        && tokio::time::Instant::now() < linger
    {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            _ = tokio::time::sleep(Duration::from_millis(5)) => {}
        }
    }
    Ok(shell.report())
}
