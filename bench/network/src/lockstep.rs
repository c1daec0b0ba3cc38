//! One lockstep run of the paper network: every node on its own session of the clique, running
//! `diffusion_node::run_node` for a fixed number of rounds.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Result, anyhow, bail};
use diffusion_estimator::Scenario;
use diffusion_node::{Keys, Mode, NodeSpec, run_node};
use diffusion_proto::pb;
use prost::Message;
use tokio_util::sync::CancellationToken;
use zenoh::Session;

/// What one run measured.
#[derive(Debug, Clone)]
pub struct Run {
    pub rounds: u64,
    /// From spawning the nodes to the last report: includes each node's wait for its
    /// neighbours' liveliness tokens and its final linger.
    pub wall: Duration,
    /// Seen by a telemetry subscriber: from every node having reported round 1 to every node
    /// having reported the last round (`rounds - 1` rounds); `None` if a mark was missed.
    pub observed: Option<Duration>,
    /// From spawning the nodes to every node past round 1 (the liveliness wait and round 1).
    pub to_first: Option<Duration>,
    /// From every node past the last round to the last report (the linger).
    pub after_last: Option<Duration>,
    pub resyncs: u64,
    pub updates_dropped: u64,
    pub encoded_bytes_sent: u64,
}

impl Run {
    /// Rounds per second seen by the telemetry subscriber.
    pub fn observed_rate(&self) -> Option<f64> {
        let d = self.observed?.as_secs_f64();
        (self.rounds > 1 && d > 0.0).then(|| (self.rounds - 1) as f64 / d)
    }
}

/// When one node's telemetry of round 1 and of the last round arrived.
#[derive(Debug, Clone, Copy, Default)]
struct Mark {
    first: Option<Instant>,
    last: Option<Instant>,
}

type Marks = Arc<Mutex<Vec<Mark>>>;

/// Runs scheme `scheme` of `scenario` for `rounds` lockstep rounds under `diffusion/<network>/`
/// (a network name used once, so nothing of an earlier run is mistaken for this one's).
pub async fn run(
    sessions: &[Session],
    scenario: &Arc<Scenario>,
    scheme: usize,
    seed: u64,
    rounds: u64,
    network: &str,
) -> Result<Run> {
    let n = scenario.nodes();
    if sessions.len() != n {
        bail!("{} sessions for {n} nodes", sessions.len());
    }
    let keys = Keys::new(network);
    let marks: Marks = Arc::new(Mutex::new(vec![Mark::default(); n]));
    let observer = {
        let marks = marks.clone();
        sessions[0]
            .declare_subscriber(keys.all_telemetry())
            .callback(move |sample| {
                let now = Instant::now();
                let Ok(t) = pb::Telemetry::decode(&*sample.payload().to_bytes()) else {
                    return;
                };
                let k = t.sender as usize;
                if k == 0 || k > n {
                    return;
                }
                let mut m = marks.lock().unwrap_or_else(|e| e.into_inner());
                let mark = &mut m[k - 1];
                // the node's first report: it covers round 1 (a report carries the rounds
                // since the previous one; at 1000 reports/s it comes within a millisecond)
                if mark.first.is_none() {
                    mark.first = Some(now);
                }
                if t.seq == rounds {
                    mark.last = Some(now);
                }
            })
            .await
            .map_err(|e| anyhow!("declaring the telemetry observer: {e}"))?
    };
    // let the observer's declaration reach the other sessions before round 1 (not timed)
    tokio::time::sleep(Duration::from_millis(50)).await;

    let shutdown = CancellationToken::new();
    let start = Instant::now();
    let mut tasks = Vec::with_capacity(n);
    for (index, session) in sessions.iter().enumerate() {
        let mut spec = NodeSpec::new(network, scenario.clone(), scheme, index, seed);
        spec.mode = Mode::Lockstep;
        spec.iterations = Some(rounds);
        spec.startup_timeout = Duration::from_secs(20);
        // the fastest telemetry a configuration allows: the marks above come from it
        spec.telemetry_hz = *diffusion_proto::telemetry::TELEMETRY_HZ_RANGE.end();
        let (session, shutdown) = (session.clone(), shutdown.clone());
        tasks.push(tokio::spawn(async move {
            run_node(&session, spec, shutdown).await
        }));
    }
    // generous: a round that loses everything ends after the 2 s round timeout
    let limit = Duration::from_secs(60) + Duration::from_millis(rounds.saturating_mul(20));
    let mut reports = Vec::with_capacity(n);
    let mut failure = None;
    let mut tasks = tasks.into_iter().enumerate();
    for (index, task) in tasks.by_ref() {
        let left = limit.saturating_sub(start.elapsed());
        match tokio::time::timeout(left, task).await {
            Ok(Ok(Ok(report))) => reports.push(report),
            Ok(Ok(Err(e))) => {
                failure = Some(anyhow!("node {}: {e}", index + 1));
                break;
            }
            Ok(Err(e)) => {
                failure = Some(anyhow!("node {} task: {e}", index + 1));
                break;
            }
            Err(_) => {
                failure = Some(anyhow!("the run did not finish within {limit:?}"));
                break;
            }
        }
    }
    let end = Instant::now();
    let wall = end - start;
    if let Some(e) = failure {
        shutdown.cancel();
        for (_, task) in tasks {
            let _ = tokio::time::timeout(Duration::from_secs(5), task).await;
        }
        let _ = observer.undeclare().await;
        return Err(e.context(format!("lockstep run {network}")));
    }
    observer
        .undeclare()
        .await
        .map_err(|e| anyhow!("undeclaring the telemetry observer: {e}"))?;
    for r in &reports {
        if r.iterations != rounds {
            bail!(
                "lockstep run {network}: node {} did {} of {rounds} rounds",
                r.index + 1,
                r.iterations
            );
        }
    }
    // every node past round 1, every node past the last round (`None` if a mark was missed)
    let (first, last) = {
        let m = marks.lock().unwrap_or_else(|e| e.into_inner());
        let all = |pick: fn(&Mark) -> Option<Instant>| {
            m.iter()
                .map(pick)
                .collect::<Option<Vec<_>>>()?
                .into_iter()
                .max()
        };
        (all(|x| x.first), all(|x| x.last))
    };
    let observed = first.zip(last).map(|(f, l)| l.saturating_duration_since(f));
    Ok(Run {
        rounds,
        wall,
        observed,
        to_first: first.map(|f| f.saturating_duration_since(start)),
        after_last: last.map(|l| end.saturating_duration_since(l)),
        resyncs: reports.iter().map(|r| r.counters.resyncs).sum(),
        updates_dropped: reports.iter().map(|r| r.counters.updates_dropped).sum(),
        encoded_bytes_sent: reports.iter().map(|r| r.encoded_bytes_sent).sum(),
    })
}
