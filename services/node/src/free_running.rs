//! Free-running mode: the node iterates at its data rate (a tick for the synthetic and CSV
//! sources, or each arriving sample) and combines with the latest reconstructions of its
//! neighbours, whatever their pace. Between iterations it applies the updates that arrive.
//! A gap in a stateful neighbour's updates starts one asynchronous resync (its latest
//! snapshot) while the updates that keep coming are held and replayed after it; a keyframe
//! repairs the replica without a query. A node restarted into a running network takes its
//! first estimate from its neighbours' snapshots ([`crate::protocol`]'s `warm`).
//!
//! **Unpaced** (`rate_hz = 0`, the synthetic and CSV sources): a node runs as fast as it can,
//! but never more than [`AHEAD`](crate::protocol::presence::AHEAD) iterations ahead of a live neighbour's
//! last update it applied
//! ([`Protocol::holds_back`](crate::protocol::Protocol::holds_back)): back-pressure instead of
//! loss. Without it the fastest of 7 nodes in one process ran 3× as fast as the slowest,
//! flooded its queue
//! (thousands of updates dropped, then resyncs) and the network settled 3 dB above the
//! simulator.

use std::collections::HashSet;
use std::time::Duration;

use diffusion_proto::{Sample, Snapshot};
use tokio::sync::mpsc;
use tokio::time::{Interval, MissedTickBehavior};
use tokio_util::sync::CancellationToken;
use zenoh::Session;

use crate::links::{Queues, fetch_state, latest_snapshots};
use crate::shell::Shell;
use crate::source::Observation;
use crate::{Feed, NodeError, NodeReport, NodeSpec};

/// How long a starting node waits for its neighbours' latest snapshots (a neighbour that did
/// not see it leave does not answer, and the query ends when every one has said so).
const WARM_QUERY: Duration = Duration::from_secs(1);

/// How often a node held back by a neighbour looks at the neighbours' presence again.
const HELD_RECHECK: Duration = Duration::from_millis(50);

/// What the loop does next.
enum Step {
    /// `(neighbour slot, bytes)`.
    Update(usize, Vec<u8>),
    /// A `NetworkConfig` from the control service.
    Config(Vec<u8>),
    Resync(usize, Option<Snapshot>),
    /// Iterate, on the synthetic source (`None`) or an observation.
    Iterate(Option<Observation>),
    /// A sample that did not decode.
    BadSample,
    Stop,
}

pub(crate) async fn run(
    session: &Session,
    spec: &NodeSpec,
    rate_hz: Option<f64>,
    mut shell: Shell,
    mut queues: Queues,
    mut feed: Feed,
    shutdown: CancellationToken,
) -> Result<NodeReport, NodeError> {
    if let Err(missing) = shell.links.wait_for_neighbours(spec.startup_timeout).await {
        tracing::warn!(
            "node {}: neighbours {missing:?} not alive after {:?}; starting without them",
            shell.links.id,
            spec.startup_timeout
        );
    }
    shell.start_config(session, &mut queues.configs).await?;
    // a restart into a running network starts from the neighbours' estimates, not zero
    // (protocol::warm); at a network's first start nobody answers
    let live: Vec<usize> = (0..shell.links.neighbours.len())
        .filter(|&s| shell.links.alive(s))
        .map(|s| shell.links.neighbours[s])
        .collect();
    let snapshots = latest_snapshots(
        session,
        &shell.links.keys,
        shell.links.id,
        &live,
        WARM_QUERY,
    )
    .await;
    let used = shell.proto.warm_start(&snapshots);
    if used > 0 {
        tracing::info!(
            "node {}: restarted into a running network: starts from the estimates of {used} neighbours",
            shell.links.id
        );
    }
    let mut ticker: Option<Interval> = rate_hz.filter(|hz| *hz > 0.0).map(|hz| {
        let mut i = tokio::time::interval(Duration::from_secs_f64(1.0 / hz));
        i.set_missed_tick_behavior(MissedTickBehavior::Delay);
        i
    });
    let (resync_tx, mut resync_rx) =
        mpsc::channel::<(usize, Option<Snapshot>)>(shell.links.neighbours.len().max(1));
    let mut fetching: HashSet<usize> = HashSet::new();
    let me = shell.proto.core.index();
    let mut updates_open = true;
    // back-pressure applies to the sources the node paces itself (samples come when they come)
    let unpaced = ticker.is_none() && !matches!(feed, Feed::Samples);
    loop {
        if !shell.wait_while_frozen(&shutdown).await {
            break;
        }
        shell.serve_inspection();
        if spec
            .iterations
            .is_some_and(|n| shell.proto.core.iteration() >= n)
        {
            break;
        }
        let held = unpaced && shell.holds_back(shell.proto.core.iteration() + 1);
        let step = tokio::select! {
            biased;
            _ = shutdown.cancelled() => Step::Stop,
            u = queues.updates.recv(), if updates_open => match u {
                Some((slot, bytes)) => Step::Update(slot, bytes),
                None => { updates_open = false; continue }
            },
            Some(bytes) = queues.configs.recv() => Step::Config(bytes),
            Some((k, s)) = resync_rx.recv() => Step::Resync(k, s),
            step = next(&mut feed, &mut ticker, queues.samples.as_mut()), if !held => step,
            // held back: look again at who is live now and then (a neighbour that fell silent
            // stops holding this node once it is stale)
            _ = tokio::time::sleep(HELD_RECHECK), if held => {
                shell.refresh_presence(Some(spec.stale_after));
                continue;
            }
        };
        match step {
            Step::Stop => break,
            Step::Update(slot, bytes) => {
                if let Some(update) = shell.accept(slot, &bytes) {
                    shell.deliver(slot, update);
                }
            }
            Step::Config(bytes) => {
                // between iterations: switches before the next one
                shell.on_config(&bytes);
                shell.switch_if_due().await?;
            }
            Step::Resync(k, snapshot) => {
                fetching.remove(&k);
                if let Some(s) = snapshot {
                    shell.resynced(k, s.seq, s.config_version, &s.replica);
                }
            }
            Step::BadSample => shell.proto.counts.bad_samples += 1,
            Step::Iterate(observation) => {
                let sent = match observation {
                    None => shell.proto.core.adapt_and_encode(),
                    Some(o) => match shell.proto.core.adapt_and_encode_with(&o.u, o.d) {
                        Ok(sent) => sent,
                        Err(_) => {
                            shell.proto.counts.bad_samples += 1;
                            continue;
                        }
                    },
                };
                let (t, payload) = sent;
                shell.refresh_presence(Some(spec.stale_after));
                shell.send(t, payload).await?;
                shell.proto.core.combine();
                shell.note_progress();
                // one resync in flight per neighbour that is behind
                let behind: Vec<usize> = shell.proto.behind().collect();
                for slot in behind {
                    let k = shell.proto.neighbour(slot);
                    if shell.links.alive(slot) && !shell.is_cut(me, k) && fetching.insert(k) {
                        let (session, keys, tx) =
                            (session.clone(), shell.links.keys.clone(), resync_tx.clone());
                        let timeout = spec.round_timeout;
                        let wanted = shell.proto.resync_seq(slot);
                        let alive = shell.links.alive_probe(slot);
                        tokio::spawn(async move {
                            let s = fetch_state(&session, &keys, k, wanted, timeout, alive).await;
                            let _ = tx.send((k, s)).await;
                        });
                    }
                }
                shell.report_iteration(spec.iterations == Some(t)).await?;
                if ticker.is_none() {
                    // unpaced: let the rest of the runtime in between iterations
                    tokio::task::yield_now().await;
                }
            }
        }
    }
    if shell.proto.core.iteration() > 0 && spec.iterations != Some(shell.proto.core.iteration()) {
        shell.report_now().await?;
    }
    Ok(shell.report())
}

/// The next observation of the feed, paced by `ticker` for the synthetic and CSV sources.
/// Cancel-safe: nothing is taken from the feed before the last await.
async fn next(
    feed: &mut Feed,
    ticker: &mut Option<Interval>,
    samples: Option<&mut mpsc::Receiver<Vec<u8>>>,
) -> Step {
    match feed {
        Feed::Samples => {
            let Some(rx) = samples else { return Step::Stop };
            match rx.recv().await {
                Some(bytes) => match Sample::decode(&bytes) {
                    Ok(s) => Step::Iterate(Some(s.into())),
                    Err(_) => Step::BadSample,
                },
                None => Step::Stop,
            }
        }
        Feed::Synthetic => {
            if let Some(t) = ticker {
                t.tick().await;
            }
            Step::Iterate(None)
        }
        Feed::Csv { rows, next } => {
            if *next >= rows.len() {
                return Step::Stop;
            }
            if let Some(t) = ticker {
                t.tick().await;
            }
            let o = rows[*next].clone();
            *next += 1;
            Step::Iterate(Some(o))
        }
    }
}
