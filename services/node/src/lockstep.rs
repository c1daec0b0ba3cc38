//! Lockstep mode: deterministic rounds. Round `t`: adapt and send update `t`, collect every
//! live neighbour's update `t` that is due (a batched neighbour sends only at its batch ends;
//! a short grace), fetch whatever is still missing or out of order from the neighbours'
//! `state` queryables (`?seq=t`, which answers once that neighbour has done round `t`),
//! combine. A lost update and a slow neighbour end the same way, exactly, so the run equals
//! the simulator's trial.
//!
//! **Rejoining.** A starting node asks its neighbours' `state` queryables whether it is
//! rejoining (`?rejoin=<k>`: only a neighbour that saw its liveliness token go away answers,
//! with its latest snapshot); if any answer, it restarted, and it starts at the lower median of
//! their rounds ([`NodeCore::start_at`](diffusion_estimator::node::NodeCore::start_at)): its
//! data source seeks there, its first update is a gap to its neighbours (who reset their
//! replica of it when its liveliness token came back, and do not wait for it until it sent
//! something), and its own replicas of them are gaps too, repaired from their snapshots. So
//! the network's rounds go on, none waiting for the restarted node's past updates.

use std::sync::atomic::Ordering;
use std::time::Duration;

use diffusion_proto::Sample;
use tokio_util::sync::CancellationToken;
use zenoh::Session;

use crate::links::{Queues, fetch_state, latest_rounds};
use crate::shell::Shell;
use crate::{Feed, NodeError, NodeReport, NodeSpec};

/// How long a round waits for the updates themselves before asking the missing neighbours'
/// state queryables.
const RESYNC_GRACE: Duration = Duration::from_millis(20);

/// How long a starting node waits for its neighbours' latest snapshots.
const JOIN_QUERY: Duration = Duration::from_secs(1);

/// The round a restarted node joins at: the lower median of the latest rounds of the live
/// neighbours that saw it leave (`None`: none did, the network is starting with it). The
/// median, so that with three answers or more one neighbour claiming a far round cannot move
/// the node there; the lower one, so that with two a far claim is not taken.
async fn join_round(session: &Session, shell: &Shell) -> Option<u64> {
    let live: Vec<usize> = (0..shell.links.neighbours.len())
        .filter(|&s| shell.links.alive(s))
        .map(|s| shell.links.neighbours[s])
        .collect();
    let me = shell.links.id;
    let mut rounds = latest_rounds(session, &shell.links.keys, me, &live, JOIN_QUERY).await;
    rounds.sort_unstable();
    // the lower median: with two answers the smaller, so a far claim is not taken
    rounds.get(rounds.len().saturating_sub(1) / 2).copied()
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
    // right before the first round, so that the network has not moved on meanwhile
    if let Some(round) = join_round(session, &shell).await
        && shell.proto.core.start_at(round)
    {
        if let Feed::Csv { next, .. } = &mut feed {
            // row t - 1 is iteration t's
            *next = usize::try_from(round).unwrap_or(usize::MAX);
        }
        tracing::info!(
            "node {}: joins the running network at round {}",
            shell.links.id,
            round + 1
        );
    }
    let slots = shell.links.neighbours.len();
    loop {
        if shutdown.is_cancelled()
            || spec
                .iterations
                .is_some_and(|n| shell.proto.core.iteration() >= n)
        {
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
            Feed::Synthetic => shell.proto.core.adapt_and_encode(),
            Feed::Csv { rows, next } => {
                let Some(o) = rows.get(*next) else { break };
                *next += 1;
                match shell.proto.core.adapt_and_encode_with(&o.u, o.d) {
                    Ok(sent) => sent,
                    Err(_) => {
                        shell.proto.counts.bad_samples += 1;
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
                    .map(|s| shell.proto.core.adapt_and_encode_with(&s.u, s.d))
                {
                    Some(Ok(sent)) => sent,
                    _ => {
                        shell.proto.counts.bad_samples += 1;
                        continue;
                    }
                }
            }
        };
        shell.refresh_presence(None);
        shell.send(t, payload).await?;

        // Collect the live neighbours' updates of round t that are due.
        let mut round = shell.begin_round(t);
        // what arrived already, due or not (a neighbour that switched out of a batched scheme
        // sends before this node knows it will)
        while let Ok((slot, bytes)) = queues.updates.try_recv() {
            if let Some(update) = shell.accept(slot, &bytes) {
                shell.take(&mut round, slot, update);
            }
        }
        let start = tokio::time::Instant::now();
        let deadline = start + spec.round_timeout;
        let grace = start + RESYNC_GRACE.min(spec.round_timeout);
        while !round.is_complete() {
            let (slot, bytes) = tokio::select! {
                _ = shutdown.cancelled() => break,
                _ = tokio::time::sleep_until(grace) => break,
                s = queues.updates.recv() => match s { Some(s) => s, None => break },
            };
            if let Some(update) = shell.accept(slot, &bytes) {
                shell.take(&mut round, slot, update);
            }
        }
        // Whoever is live and missing or behind gets its replica from its state queryable.
        let me = shell.proto.core.index();
        let mut timed_out = false;
        for (slot, at) in shell.proto.to_resync(round) {
            let k = shell.proto.neighbour(slot);
            if !shell.links.alive(slot) || shell.is_cut(me, k) || shutdown.is_cancelled() {
                continue;
            }
            let left = deadline.saturating_duration_since(tokio::time::Instant::now());
            let alive = {
                let (probe, stop) = (shell.links.alive_probe(slot), shutdown.clone());
                move || probe() && !stop.is_cancelled()
            };
            match fetch_state(session, &shell.links.keys, k, at, left, alive).await {
                Some(s) => shell.resynced(k, s.seq, s.config_version, &s.replica),
                None => {
                    // a timeout, unless the neighbour left meanwhile (its token went) or
                    // this node is stopping
                    timed_out |= shell.links.alive(slot) && !shutdown.is_cancelled();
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
        if timed_out {
            shell.proto.counts.rounds_timed_out += 1;
        }
        shell.proto.core.combine();
        shell.note_progress();
        shell.serve_inspection();
        shell.report_iteration(spec.iterations == Some(t)).await?;
    }
    let done = shell.proto.core.iteration();
    if done > 0 && spec.iterations.is_none_or(|n| n != done) {
        shell.report_now().await?;
    }
    // After the last round: keep serving resync queries until every live neighbour reported
    // our last round (their telemetry), so a slower neighbour can still resync from us;
    // bounded by the round timeout. Not when stopped: the neighbours go on, and the sooner
    // our liveliness token goes, the sooner they stop waiting for us.
    if shutdown.is_cancelled() {
        return Ok(shell.report());
    }
    let linger = tokio::time::Instant::now() + spec.round_timeout;
    while (0..slots)
        .any(|s| shell.links.alive(s) && shell.links.reported[s].load(Ordering::Relaxed) < done)
        && tokio::time::Instant::now() < linger
    {
        // still between rounds: an inspection asked now is answered, not left to time out
        shell.serve_inspection();
        tokio::select! {
            _ = shutdown.cancelled() => break,
            _ = tokio::time::sleep(Duration::from_millis(5)) => {}
        }
    }
    Ok(shell.report())
}
