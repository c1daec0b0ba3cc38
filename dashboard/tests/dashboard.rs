//! The dashboard end to end: the logger into an in-memory recording, over zenoh on loopback,
//! into an `.rrd` file read back with rerun's own decoder, and the `Auto` sink without a
//! viewer on the search path. Deterministic: no assertion on timing (waits are bounded polls).

use std::collections::{BTreeMap, BTreeSet};
use std::io::{Read, Write};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use diffusion_dashboard::rerun::{self, RecordingStreamBuilder, log::Chunk, log::LogMsg};
use diffusion_dashboard::{
    Dashboard, DashboardSpec, Logger, Outcome, Policy, Refusal, Sink, entities,
};
use diffusion_estimator::Scenario;
use diffusion_estimator::scheme::SchemeKind;
use diffusion_node::Keys;
use diffusion_proto::{WireConfig, pb};
use prost::Message;
use tokio_util::sync::CancellationToken;
use zenoh::qos::CongestionControl;

// ---------------------------------------------------------------------------------------------
// What a recording holds, by entity path (without the leading `/`).

#[derive(Debug, Clone, PartialEq)]
struct Row {
    /// `None`: static.
    iteration: Option<i64>,
    values: Vec<f64>,
}

#[derive(Debug, Default)]
struct Recorded {
    scalars: BTreeMap<String, Vec<Row>>,
    texts: BTreeMap<String, Vec<(i64, String)>>,
    /// `network/topology` node ids, per logged row.
    graph_nodes: Vec<(Option<i64>, Vec<String>)>,
    graph_edges: usize,
    /// Timelines seen per entity.
    timelines: BTreeMap<String, BTreeSet<String>>,
}

fn time_of(t: rerun::time::TimeInt) -> Option<i64> {
    (!t.is_static()).then(|| t.as_i64())
}

fn recorded(msgs: impl IntoIterator<Item = LogMsg>) -> Recorded {
    let iteration = rerun::TimelineName::from(entities::ITERATION);
    let scalars = rerun::Scalars::descriptor_scalars().component;
    let text = rerun::TextLog::descriptor_text().component;
    let node_ids = rerun::GraphNodes::descriptor_node_ids().component;
    let edges = rerun::GraphEdges::descriptor_edges().component;
    let mut out = Recorded::default();
    for msg in msgs {
        let LogMsg::ArrowMsg(store, arrow) = msg else {
            continue;
        };
        if !store.is_recording() {
            continue; // the blueprint
        }
        let chunk = Chunk::from_arrow_msg(&arrow).expect("a chunk");
        let path = chunk.entity_path().to_string();
        let path = path.trim_start_matches('/').to_string();
        let names = out.timelines.entry(path.clone()).or_default();
        names.extend(chunk.timelines().keys().map(|n| n.as_str().to_string()));
        let rows: Vec<Row> = chunk
            .iter_component_indices(iteration, scalars)
            .zip(chunk.iter_slices::<f64>(scalars))
            .map(|((t, _), v)| Row {
                iteration: time_of(t),
                values: v.to_vec(),
            })
            .collect();
        if !rows.is_empty() {
            out.scalars.entry(path.clone()).or_default().extend(rows);
        }
        for ((t, _), v) in chunk
            .iter_component_indices(iteration, text)
            .zip(chunk.iter_slices::<String>(text))
        {
            for s in v {
                out.texts
                    .entry(path.clone())
                    .or_default()
                    .push((t.as_i64(), s.to_string()));
            }
        }
        for ((t, _), v) in chunk
            .iter_component_indices(iteration, node_ids)
            .zip(chunk.iter_slices::<String>(node_ids))
        {
            out.graph_nodes
                .push((time_of(t), v.iter().map(|s| s.to_string()).collect()));
        }
        out.graph_edges += chunk.iter_component_indices(iteration, edges).count();
    }
    for rows in out.scalars.values_mut() {
        rows.sort_by_key(|r| r.iteration);
    }
    for rows in out.texts.values_mut() {
        rows.sort_by_key(|r| r.0);
    }
    out.graph_nodes.sort_by_key(|r| r.0);
    out
}

impl Recorded {
    fn series(&self, path: &str) -> &[Row] {
        self.scalars
            .get(path)
            .map(Vec::as_slice)
            .unwrap_or_else(|| panic!("no scalars at {path}; have {:?}", self.scalars.keys()))
    }
    fn iterations(&self, path: &str) -> Vec<i64> {
        self.series(path)
            .iter()
            .filter_map(|r| r.iteration)
            .collect()
    }
    /// The value of a step series at iteration `t` (its last row at or before `t`).
    fn step_at(&self, path: &str, t: i64) -> Option<f64> {
        self.series(path)
            .iter()
            .rfind(|r| r.iteration.is_some_and(|i| i <= t))
            .map(|r| r.values[0])
    }
}

// ---------------------------------------------------------------------------------------------
// A synthetic paper network.

const M: usize = 6;
const SWITCH: u64 = 500;

fn paper() -> Arc<Scenario> {
    Arc::new(Scenario::paper_fig3())
}

fn config(version: u64, kind: SchemeKind) -> WireConfig {
    let s = Scenario::paper_fig3();
    let n = s.nodes();
    WireConfig {
        version,
        nodes: n,
        kind,
        mu: vec![0.05; n],
        sigma: vec![0.5; n],
        projection_std: 1.0,
        weights: diffusion_proto::LinkWeights::of(s.weights.matrix(), &s.topology),
        telemetry_hz: None,
        resilience: Default::default(),
        revoked: Vec::new(),
    }
}

fn msd_of(k: u32, t: u64) -> f64 {
    (0.5 + 0.1 * k as f64) * (-(t as f64) / 300.0).exp() + 1e-3
}

/// Node `k`'s report of iteration `t`: `full` (m = 6: 384 bits per iteration) up to
/// [`SWITCH`], `single-bit-sign` (1 bit) after; node 3 loses an update every 100 iterations,
/// node 5 resyncs every 250.
fn telemetry(k: u32, t: u64) -> pb::Telemetry {
    let bits = if t <= SWITCH {
        384 * t
    } else {
        384 * SWITCH + (t - SWITCH)
    };
    pb::Telemetry {
        sender: k,
        seq: t,
        config_version: if t <= SWITCH { 1 } else { 2 },
        estimate: (0..M)
            .map(|j| (j as f64 + 1.0) * 0.1 + 1.0 / t as f64)
            .collect(),
        msd: Some(msd_of(k, t)),
        squared_error: 0.25,
        payload_bits_sent: bits,
        encoded_bytes_sent: 60 * t,
        updates_received: 2 * t,
        updates_dropped: if k == 3 { t / 100 } else { 0 },
        updates_rejected: 0,
        resyncs: if k == 5 { t / 250 } else { 0 },
        updates_sent: t,
        ..Default::default()
    }
}

fn wall(t: u64) -> f64 {
    1.7e9 + t as f64 * 1e-3
}

/// Feeds `iterations` iterations of the 7 nodes to `logger` in a shuffled node order, node 4
/// skipping every third report (as if decimated upstream), and the two configuration versions
/// republished several times each.
fn feed(logger: &mut Logger, iterations: u64) {
    for _ in 0..3 {
        logger.config(&config(1, SchemeKind::Full), wall(0));
    }
    for t in 1..=iterations {
        if t == SWITCH {
            for _ in 0..5 {
                logger.config(&config(2, SchemeKind::SingleBitSign), wall(t));
            }
        }
        let order = [(t % 7) as u32 + 1, 7, 2, 4, 1, 6, 5, 3];
        let mut seen = BTreeSet::new();
        for k in order {
            if !seen.insert(k) || (k == 4 && t.is_multiple_of(3) && t != iterations) {
                continue;
            }
            assert_eq!(logger.telemetry(&telemetry(k, t), wall(t)), Outcome::Logged);
        }
    }
}

/// The network MSD in dB at `t` by the definition: mean over the nodes of their latest report
/// at or before `t`.
fn expected_network_db(t: u64) -> f64 {
    let mean = (1..=7)
        .map(|k| {
            let last = if k == 4 && t.is_multiple_of(3) {
                t - 1
            } else {
                t
            };
            msd_of(k, last)
        })
        .sum::<f64>()
        / 7.0;
    10.0 * mean.log10()
}

fn memory_logger(policy: &Policy) -> (Logger, rerun::sink::MemorySinkStorage) {
    let (rec, storage) = RecordingStreamBuilder::new(entities::APPLICATION_ID)
        .memory()
        .expect("memory recording");
    (Logger::new(rec, &paper(), policy), storage)
}

// ---------------------------------------------------------------------------------------------

#[test]
fn every_entity_gets_data_and_the_network_msd_once_per_iteration() {
    const T: u64 = 1000;
    let (mut logger, storage) = memory_logger(&Policy::default());
    feed(&mut logger, T);
    let stats = logger.finish(wall(T + 1));
    let r = recorded(storage.take());

    // every entity of the contract, on the `iteration` and `wall_time` timelines
    let mut paths = vec![
        entities::NETWORK_MSD_DB.to_string(),
        entities::DIAGNOSTICS_DECIMATED.to_string(),
    ];
    for k in 1..=7 {
        paths.extend([
            entities::node_msd_db(k),
            entities::node_estimate(k),
            entities::node_payload_bits(k),
            entities::node_updates_dropped(k),
            entities::node_updates_rejected(k),
            entities::node_resyncs(k),
        ]);
    }
    for path in &paths {
        assert!(!r.series(path).is_empty(), "{path}");
        let timelines = &r.timelines[path];
        assert!(
            timelines.contains(entities::ITERATION) && timelines.contains(entities::WALL_TIME),
            "{path}: {timelines:?}"
        );
    }
    assert!(!r.timelines["network/msd_db"].contains("log_time"));

    // network/msd_db: exactly one value per iteration 1..=T, by the definition
    let network = r.iterations(entities::NETWORK_MSD_DB);
    assert_eq!(network, (1..=T as i64).collect::<Vec<_>>());
    assert_eq!(stats.network_points, T);
    assert_eq!(stats.last_iteration, Some(T));
    for row in r.series(entities::NETWORK_MSD_DB) {
        let t = row.iteration.expect("temporal") as u64;
        let expected = expected_network_db(t);
        assert!((row.values[0] - expected).abs() < 1e-9, "t = {t}");
    }

    // per node: MSD and estimate at every report, m values
    let node1 = r.series(&entities::node_msd_db(1));
    assert_eq!(node1.len(), T as usize);
    assert!((node1[9].values[0] - 10.0 * msd_of(1, 10).log10()).abs() < 1e-9);
    let estimates = r.series(&entities::node_estimate(2));
    assert_eq!(estimates.len(), T as usize);
    assert!(estimates.iter().all(|row| row.values.len() == M));
    assert_eq!(
        r.iterations(&entities::node_msd_db(4)).len(),
        T as usize - 333
    );

    // payload bits per node-iteration: 384 up to the switch, then 1
    for k in [1, 4, 7] {
        let bits = entities::node_payload_bits(k);
        assert_eq!(r.step_at(&bits, SWITCH as i64), Some(384.0), "node {k}");
        assert_eq!(r.step_at(&bits, SWITCH as i64 + 2), Some(1.0), "node {k}");
        assert_eq!(r.step_at(&bits, T as i64), Some(1.0), "node {k}");
        let values: BTreeSet<u64> = r.series(&bits).iter().map(|x| x.values[0] as u64).collect();
        if k != 4 {
            assert_eq!(values, BTreeSet::from([1, 384]), "node {k}");
        }
    }
    // counters as step series
    assert_eq!(r.step_at(&entities::node_updates_dropped(3), 99), Some(0.0));
    assert_eq!(
        r.step_at(&entities::node_updates_dropped(3), 100),
        Some(1.0)
    );
    assert_eq!(
        r.step_at(&entities::node_updates_dropped(3), T as i64),
        Some(10.0)
    );
    assert_eq!(r.step_at(&entities::node_resyncs(5), T as i64), Some(4.0));
    assert_eq!(r.step_at(&entities::node_resyncs(1), T as i64), Some(0.0));

    // one events/config entry per version, not per republication
    let configs = &r.texts[entities::EVENTS_CONFIG];
    assert_eq!(configs.len(), 2, "{configs:?}");
    assert!(
        configs[0].1.starts_with("version 1: scheme full, mu 0.05"),
        "{configs:?}"
    );
    assert!(
        configs[1]
            .1
            .starts_with("version 2: scheme single-bit-sign, mu 0.05"),
        "{configs:?}"
    );
    assert!(configs[1].0 >= SWITCH as i64 - 2 && configs[1].0 < SWITCH as i64);
    assert_eq!((stats.config_versions, stats.config_repeats), (2, 6));
    // and the nodes' switches
    let switches = r.texts[entities::EVENTS_NODES]
        .iter()
        .filter(|(_, e)| e.contains("configuration version 2"))
        .count();
    assert_eq!(switches, 7);

    // the graph: 9 edges once, nodes 1..=7 re-logged with their colours
    assert_eq!(r.graph_edges, 1, "one static edges row");
    let ids: Vec<String> = (1..=7).map(|k| k.to_string()).collect();
    assert!(r.graph_nodes.len() >= 3, "{}", r.graph_nodes.len());
    assert!(r.graph_nodes.iter().all(|(_, n)| *n == ids));
    assert_eq!(r.graph_nodes[0].0, Some(0));

    // nothing decimated by the logger
    assert_eq!(
        r.step_at(entities::DIAGNOSTICS_DECIMATED, i64::MAX),
        Some(0.0)
    );
    assert_eq!(stats.logged, stats.reports);
}

/// The spread of the node MSD, the worst few by name and the mean estimate: from each live
/// node's latest report, with the topology colours.
#[test]
fn the_spread_names_the_worst_nodes_and_agrees_with_the_reports() {
    const T: u64 = 1000;
    let (mut logger, storage) = memory_logger(&Policy::default());
    feed(&mut logger, T);
    logger.finish(wall(T + 1));
    let r = recorded(storage.take());
    // at the end every node's latest report is of iteration T; msd_of grows with k
    let at_end = |k: u32| 10.0 * msd_of(k, T).log10();
    for (q, node) in [("p10", 2), ("median", 4), ("p90", 6), ("worst", 7)] {
        let path = entities::network_msd_spread(q);
        let rows = r.series(&path);
        assert!(rows.len() >= 3, "{path}: {}", rows.len());
        let last = rows.last().expect("a row").values[0];
        assert!(
            (last - at_end(node)).abs() < 1e-9,
            "{path}: {last} vs node {node}"
        );
    }
    // ordered at every row
    let rows = |q: &str| r.series(&entities::network_msd_spread(q)).to_vec();
    for (lo, hi) in rows("p10").iter().zip(rows("worst").iter()) {
        assert!(lo.values[0] <= hi.values[0]);
    }
    // the worst three by name (the set never changes: one entry)
    let worst = &r.texts[entities::NETWORK_WORST];
    assert_eq!(worst.len(), 1, "{worst:?}");
    assert!(
        worst[0].1.starts_with("worst: node 7 ") && worst[0].1.contains(", node 6 "),
        "{worst:?}"
    );
    assert!(worst[0].1.contains(", node 5 ") && !worst[0].1.contains("node 4"));
    // the mean estimate: m values, the mean of the nodes' (equal) estimates
    let mean = r.series(entities::NETWORK_ESTIMATE_MEAN);
    let last = &mean.last().expect("a row").values;
    assert_eq!(last.len(), M);
    let expected = telemetry(1, T).estimate;
    for (a, b) in last.iter().zip(&expected) {
        assert!((a - b).abs() < 1e-12, "{last:?} vs {expected:?}");
    }
}

/// Node `k`'s report of iteration `t` carrying the MSD trace of iterations `t-9..=t` (as a
/// node reporting every 10 iterations sends it).
fn traced(k: u32, t: u64) -> pb::Telemetry {
    let q = |s: u64| (10.0 * msd_of(k, s).log10() / 0.05).round() as i32;
    let first = t - 9;
    let trace = (first..=t)
        .map(|s| if s == first { q(s) } else { q(s) - q(s - 1) })
        .collect();
    pb::Telemetry {
        first_seq: first,
        msd_trace: trace,
        ..telemetry(k, t)
    }
}

/// A large network's live policy: each node's per-node series once per period, one MSD
/// point per report instead of its trace, every other report thinned (counted), and still
/// one network MSD value per iteration.
#[test]
fn a_large_networks_policy_logs_each_node_once_per_period() {
    assert_eq!(Policy::for_nodes(7), Policy::default());
    let large = Policy::for_nodes(100);
    assert_eq!(large.node_period, Duration::from_secs(2));
    assert!(!large.node_trace);
    const T: u64 = 1000;
    // 1000 iterations in 1 s of wall time (`wall`): 4 or 5 loggings per node at 0.25 s
    let period = Duration::from_millis(250);
    for node_trace in [false, true] {
        let policy = Policy {
            node_period: period,
            node_trace,
            ..large.clone()
        };
        let (mut logger, storage) = memory_logger(&policy);
        logger.config(&config(1, SchemeKind::Full), wall(0));
        let mut logged = BTreeMap::new();
        for t in (10..=T).step_by(10) {
            for k in 1..=7u32 {
                match logger.telemetry(&traced(k, t), wall(t)) {
                    Outcome::Logged => *logged.entry(k).or_insert(0usize) += 1,
                    Outcome::Thinned => {}
                    other => panic!("node {k} at {t}: {other:?}"),
                }
            }
        }
        let stats = logger.finish(wall(T + 1));
        let r = recorded(storage.take());
        for (k, n) in &logged {
            assert!((4..=5).contains(n), "node {k}: logged {n} times");
            let rows = r.series(&entities::node_msd_db(*k as usize)).len();
            // one point per logged report, or its whole trace (10 iterations each)
            let expected = if node_trace { 10 * n } else { *n };
            assert_eq!(rows, expected, "node {k}, trace {node_trace}");
        }
        assert_eq!(stats.logged as usize, logged.values().sum::<usize>());
        assert_eq!(stats.thinned, 7 * T / 10 - stats.logged);
        assert_eq!(
            r.iterations(entities::NETWORK_MSD_DB),
            (1..=T as i64).collect::<Vec<_>>()
        );
    }
}

#[test]
fn thinning_is_counted_and_the_network_msd_stays_one_per_iteration() {
    const T: u64 = 300;
    let policy = Policy {
        node_every: 10,
        ..Policy::default()
    };
    let (mut logger, storage) = memory_logger(&policy);
    let mut thinned = 0;
    for t in 1..=T {
        for k in 1..=7 {
            match logger.telemetry(&telemetry(k, t), wall(t)) {
                Outcome::Logged => {}
                Outcome::Thinned => thinned += 1,
                other => panic!("{other:?}"),
            }
        }
    }
    logger.set_upstream(5, 0);
    let stats = logger.finish(wall(T + 1));
    assert_eq!(stats.thinned, thinned);
    assert_eq!(stats.logged + stats.thinned, 7 * T);
    assert_eq!(logger.decimated(), thinned + 5);
    let r = recorded(storage.take());
    assert_eq!(
        r.iterations(entities::NETWORK_MSD_DB),
        (1..=T as i64).collect::<Vec<_>>()
    );
    assert_eq!(r.series(&entities::node_msd_db(1)).len(), T as usize / 10);
    assert_eq!(
        r.step_at(entities::DIAGNOSTICS_DECIMATED, i64::MAX),
        Some((thinned + 5) as f64)
    );
    // an average over the thinned interval is still 384 bits per iteration
    assert_eq!(
        r.step_at(&entities::node_payload_bits(2), T as i64),
        Some(384.0)
    );
}

#[test]
fn bad_reports_are_refused_and_counted_never_a_panic() {
    let (mut logger, _storage) = memory_logger(&Policy::default());
    let good = telemetry(1, 1);
    let cases = [
        (
            pb::Telemetry {
                sender: 0,
                ..good.clone()
            },
            Refusal::Sender,
        ),
        (
            pb::Telemetry {
                sender: 8,
                ..good.clone()
            },
            Refusal::Sender,
        ),
        (
            pb::Telemetry {
                seq: 0,
                ..good.clone()
            },
            Refusal::SeqZero,
        ),
        (
            pb::Telemetry {
                estimate: vec![0.0; M + 1],
                ..good.clone()
            },
            Refusal::Dimension,
        ),
        (
            pb::Telemetry {
                estimate: vec![f64::NAN; M],
                ..good.clone()
            },
            Refusal::NotFinite,
        ),
        (
            pb::Telemetry {
                msd: Some(f64::INFINITY),
                ..good.clone()
            },
            Refusal::NotFinite,
        ),
        (
            pb::Telemetry {
                msd: Some(-1.0),
                ..good.clone()
            },
            Refusal::NotFinite,
        ),
    ];
    for (bad, why) in &cases {
        assert_eq!(logger.telemetry(bad, 0.0), Outcome::Refused(*why));
    }
    assert_eq!(logger.telemetry(&good, 0.0), Outcome::Logged);
    assert_eq!(logger.telemetry(&good, 0.0), Outcome::Repeated);
    let stats = logger.stats();
    assert_eq!((stats.refused, stats.repeated, stats.logged), (7, 1, 1));
    assert_eq!(logger.decimated(), 0, "a repeat is not decimation");
    assert_eq!(logger.malformed(), 7);
}

#[test]
fn a_restarted_node_is_an_event_and_the_network_goes_on() {
    let (mut logger, storage) = memory_logger(&Policy::default());
    for t in 1..=50 {
        for k in 1..=7 {
            logger.telemetry(&telemetry(k, t), wall(t));
        }
    }
    logger.node_left(6, "its liveliness token went away", wall(50));
    for t in 51..=60 {
        for k in [1, 2, 3, 4, 5, 7] {
            logger.telemetry(&telemetry(k, t), wall(t));
        }
    }
    // node 6 comes back from iteration 1
    logger.telemetry(&telemetry(6, 1), wall(61));
    for k in [1, 2, 3, 4, 5, 7] {
        logger.telemetry(&telemetry(k, 61), wall(61));
    }
    logger.finish(wall(62));
    let r = recorded(storage.take());
    assert_eq!(
        r.iterations(entities::NETWORK_MSD_DB),
        (1..=61).collect::<Vec<_>>()
    );
    let events: Vec<&String> = r.texts[entities::EVENTS_NODES]
        .iter()
        .map(|e| &e.1)
        .collect();
    assert!(
        events.iter().any(|e| e.starts_with("node 6 left")),
        "{events:?}"
    );
    assert!(
        events
            .iter()
            .any(|e| e.starts_with("node 6 restarted: iteration 1 after 50")),
        "{events:?}"
    );
    // at 61 node 6 counts again, with its report of iteration 1
    let at61 = r
        .series(entities::NETWORK_MSD_DB)
        .last()
        .expect("a value")
        .values[0];
    let mean = ([1, 2, 3, 4, 5, 7]
        .iter()
        .map(|&k| msd_of(k, 61))
        .sum::<f64>()
        + msd_of(6, 1))
        / 7.0;
    assert!((at61 - 10.0 * mean.log10()).abs() < 1e-9);
}

/// A version that revokes node 3 is logged on `events/nodes`; node 3's telemetry stops
/// counting in the network MSD until a later version takes it back.
#[test]
fn a_revocation_is_logged_and_the_revoked_node_stops_counting() {
    let (mut logger, storage) = memory_logger(&Policy::default());
    for t in 1..=20 {
        for k in 1..=7 {
            logger.telemetry(&telemetry(k, t), wall(t));
        }
    }
    let mut revoking = config(1, SchemeKind::Full);
    revoking.revoked = vec!["node-3".into(), "sensor-2".into()];
    assert!(logger.config(&revoking, wall(20)));
    for t in 21..=30 {
        for k in 1..=7 {
            let outcome = logger.telemetry(&telemetry(k, t), wall(t));
            if k == 3 {
                assert_eq!(outcome, Outcome::Refused(Refusal::Revoked));
            }
        }
    }
    // an older version arriving late changes nothing
    assert!(logger.config(&config(0, SchemeKind::Full), wall(30)));
    assert_eq!(
        logger.telemetry(&telemetry(3, 31), wall(31)),
        Outcome::Refused(Refusal::Revoked)
    );
    let back = config(2, SchemeKind::Full);
    assert!(logger.config(&back, wall(31)));
    assert_eq!(
        logger.telemetry(&telemetry(3, 31), wall(31)),
        Outcome::Logged
    );
    logger.finish(wall(32));
    let r = recorded(storage.take());
    let events: Vec<&String> = r.texts[entities::EVENTS_NODES]
        .iter()
        .map(|e| &e.1)
        .collect();
    for want in [
        "node-3 revoked (configuration version 1)",
        "sensor-2 revoked (configuration version 1)",
        "node 3 left: its identity was revoked",
        "node-3 is no longer revoked (configuration version 2)",
    ] {
        assert!(
            events.iter().any(|e| e.starts_with(want)),
            "{want}: {events:?}"
        );
    }
    // at 30 the network MSD is the six others'
    let at30 = r
        .series(entities::NETWORK_MSD_DB)
        .iter()
        .find(|p| p.iteration == Some(30))
        .expect("iteration 30")
        .values[0];
    let six = [1, 2, 4, 5, 6, 7]
        .iter()
        .map(|&k| msd_of(k, 30))
        .sum::<f64>()
        / 6.0;
    assert!((at30 - 10.0 * six.log10()).abs() < 1e-9, "{at30} vs {six}");
}

/// `nodes/<k>/excluded` tells which neighbours a node's resilient combination leaves out,
/// whenever that changes (and only ids of the network: a lying report cannot name node 99).
#[test]
fn exclusions_are_logged_when_they_change() {
    let (mut logger, storage) = memory_logger(&Policy::default());
    for t in 1..=30 {
        for k in 1..=7 {
            let mut report = telemetry(k, t);
            if k == 1 && (10..20).contains(&t) {
                report.excluded = vec![3, 99, 1];
            }
            logger.telemetry(&report, wall(t));
        }
    }
    logger.finish(wall(31));
    let r = recorded(storage.take());
    let texts: Vec<(i64, &String)> = r.texts[&entities::node_excluded(1)]
        .iter()
        .map(|(t, e)| (*t, e))
        .collect();
    assert_eq!(
        texts,
        vec![
            (10, &"leaves out node 3".to_string()),
            (20, &"leaves out no neighbour".to_string())
        ]
    );
    assert!(!r.texts.contains_key(&entities::node_excluded(2)));
}

/// How fast the logger alone turns reports into rerun rows (printed, not asserted).
#[test]
fn logger_throughput() {
    const T: u64 = 5000;
    let (mut logger, storage) = memory_logger(&Policy::default());
    let reports: Vec<pb::Telemetry> = (1..=T)
        .flat_map(|t| (1..=7).map(move |k| telemetry(k, t)))
        .collect();
    let started = Instant::now();
    for r in &reports {
        logger.telemetry(r, wall(r.seq));
    }
    let stats = logger.finish(wall(T + 1));
    let secs = started.elapsed().as_secs_f64();
    eprintln!(
        "logger: {} reports in {secs:.2} s = {:.0} reports/s ({} network points)",
        reports.len(),
        reports.len() as f64 / secs,
        stats.network_points
    );
    assert_eq!(stats.logged, 7 * T);
    drop(storage.take());
}

/// The binary holds the dashboard across awaits, in spawned tasks.
#[test]
fn the_public_types_can_move_between_threads() {
    fn send<T: Send>() {}
    send::<Dashboard>();
    send::<DashboardSpec>();
    send::<Logger>();
}

// ---------------------------------------------------------------------------------------------
// Over zenoh.

fn zenoh_config(listen: &[String], connect: &[String]) -> zenoh::Config {
    let mut config =
        diffusion_node::loopback::peer_config(listen, connect).expect("a peer's configuration");
    diffusion_node::loopback::set(&mut config, "scouting/gossip/enabled", "false".into())
        .expect("zenoh config");
    config
}

/// A session listening on a fresh loopback port.
async fn listening_session() -> (zenoh::Session, String) {
    use diffusion_node::loopback::{LoopbackError, open_on_free_port};
    open_on_free_port::<LoopbackError, _>("tcp", |endpoint| {
        Ok(zenoh_config(&[endpoint.to_string()], &[]))
    })
    .await
    .expect("a loopback session")
}

/// A session with no links at all (its own publications still reach its own subscribers).
async fn lone_session() -> zenoh::Session {
    zenoh::open(zenoh_config(&[], &[])).await.expect("session")
}

async fn wait_until(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let started = Instant::now();
    while !f() {
        assert!(
            started.elapsed() < timeout,
            "{what}: not within {timeout:?}"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

async fn matched(publisher: &zenoh::pubsub::Publisher<'_>) {
    let started = Instant::now();
    loop {
        let status = publisher.matching_status().await.expect("matching status");
        if status.matching() {
            return;
        }
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "no subscriber matched"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// Publishes `iterations` iterations of the 7 nodes, the configuration three times, the last
/// iteration again and two malformed payloads ([`published`] messages), as fast as zenoh takes
/// them.
fn published(iterations: u64) -> u64 {
    7 * iterations + 7 + 2
}

async fn publish(session: &zenoh::Session, keys: &Keys, iterations: u64) {
    // Block, not zenoh's default Drop: a flood must not be dropped at the publisher
    let config_pub = session
        .declare_publisher(keys.config())
        .congestion_control(CongestionControl::Block)
        .await
        .expect("publisher");
    let mut pubs = Vec::new();
    for k in 1..=7 {
        let p = session
            .declare_publisher(keys.telemetry(k))
            .congestion_control(CongestionControl::Block)
            .await
            .expect("publisher");
        matched(&p).await;
        pubs.push(p);
    }
    matched(&config_pub).await;
    for _ in 0..3 {
        config_pub
            .put(config(1, SchemeKind::Full).encode_to_vec())
            .await
            .expect("put");
    }
    for t in 1..=iterations {
        for (i, p) in pubs.iter().enumerate() {
            p.put(telemetry(i as u32 + 1, t).encode_to_vec())
                .await
                .expect("put");
        }
    }
    // a stopping free-running node re-reports its last iteration
    for (i, p) in pubs.iter().enumerate() {
        p.put(telemetry(i as u32 + 1, iterations).encode_to_vec())
            .await
            .expect("put");
    }
    pubs[0].put(vec![0xffu8, 0xff, 0xff]).await.expect("put");
    pubs[1]
        .put(vec![0u8; diffusion_proto::MAX_MESSAGE_BYTES + 1])
        .await
        .expect("put");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_logs_what_arrives_over_zenoh() {
    const T: u64 = 200;
    let (dashboard_session, endpoint) = listening_session().await;
    let publisher_session = zenoh::open(zenoh_config(&[], std::slice::from_ref(&endpoint)))
        .await
        .expect("publisher session");
    let keys = Keys::new("loopback");
    let spec = DashboardSpec::new("loopback", paper(), Sink::Memory);
    let dashboard = Dashboard::start(&dashboard_session, spec, CancellationToken::new())
        .await
        .expect("dashboard");
    publish(&publisher_session, &keys, T).await;
    let expected = published(T);
    wait_until("every message received", Duration::from_secs(30), || {
        dashboard.stats().received >= expected
    })
    .await;
    let memory = dashboard.memory().expect("memory sink");
    let report = dashboard.finish().await.expect("finish");
    let s = report.stats;
    assert_eq!(s.received, expected);
    assert_eq!((s.malformed, s.repeated), (2, 7));
    assert_eq!(
        s.received,
        s.malformed + s.logged + s.decimated + s.repeated
    );
    assert_eq!(s.decimated, 0, "7 × {T} reports fit the queue");
    assert_eq!(s.network_points, T);
    assert_eq!(s.last_iteration, Some(T));
    assert_eq!(s.config_versions, 1);
    assert_eq!(report.sink, Sink::Memory);
    let r = recorded(memory.take());
    assert_eq!(
        r.iterations(entities::NETWORK_MSD_DB),
        (1..=T as i64).collect::<Vec<_>>()
    );
    assert_eq!(r.texts[entities::EVENTS_CONFIG].len(), 1);
    assert_eq!(
        r.step_at(entities::DIAGNOSTICS_MALFORMED, i64::MAX),
        Some(2.0)
    );
    for k in 1..=7 {
        assert_eq!(r.series(&entities::node_msd_db(k)).len(), T as usize);
    }
    publisher_session.close().await.expect("close");
    dashboard_session.close().await.expect("close");
}

fn temp_path(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!(
        "diffusion-dashboard-test-{}-{name}",
        std::process::id()
    ))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_rrd_sink_writes_a_file_rerun_reads_back() {
    const T: u64 = 120;
    let path = temp_path("network.rrd");
    let session = lone_session().await;
    let keys = Keys::new("rrd");
    let spec = DashboardSpec::new("rrd", paper(), Sink::Rrd(path.clone()));
    let dashboard = Dashboard::start(&session, spec, CancellationToken::new())
        .await
        .expect("dashboard");
    publish(&session, &keys, T).await;
    wait_until("every message received", Duration::from_secs(30), || {
        dashboard.stats().received >= published(T)
    })
    .await;
    let report = dashboard.finish().await.expect("finish");
    assert_eq!(report.stats.network_points, T);
    // complete on disk: rerun's decoder reads it to the end
    let file = std::fs::File::open(&path).expect("the rrd file");
    let msgs: Vec<LogMsg> =
        rerun::external::re_log_encoding::DecoderApp::decode_lazy(std::io::BufReader::new(file))
            .collect::<Result<_, _>>()
            .expect("a valid rrd");
    let r = recorded(msgs);
    let network = r.series(entities::NETWORK_MSD_DB);
    assert_eq!(
        network
            .iter()
            .filter_map(|x| x.iteration)
            .collect::<Vec<_>>(),
        (1..=T as i64).collect::<Vec<_>>()
    );
    let last = network.last().expect("values").values[0];
    let mean = (1..=7).map(|k| msd_of(k, T)).sum::<f64>() / 7.0;
    assert!((last - 10.0 * mean.log10()).abs() < 1e-9);
    // for CI: keep the file for check_rrd.py
    if let Some(keep) = std::env::var_os("DIFFUSION_DASHBOARD_KEEP_RRD") {
        std::fs::copy(&path, keep).expect("copy the rrd");
    }
    let _ = std::fs::remove_file(&path);
    session.close().await.expect("close");
}

/// GET `/` of an `http://host:port/...` URL; the status line and the body.
fn http_get_root(url: &str) -> (String, String) {
    let rest = url.strip_prefix("http://").expect("an http URL");
    let host = rest.split('/').next().expect("host:port");
    let mut stream = std::net::TcpStream::connect(host).expect("connect");
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .expect("timeout");
    write!(
        stream,
        "GET / HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n"
    )
    .expect("request");
    let mut response = String::new();
    let _ = stream.read_to_string(&mut response);
    let status = response.lines().next().unwrap_or_default().to_string();
    (status, response)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn auto_without_rerun_on_the_path_serves_the_web_viewer() {
    let empty = temp_path("empty-path");
    std::fs::create_dir_all(&empty).expect("dir");
    let session = lone_session().await;
    let mut spec = DashboardSpec::new("auto", paper(), Sink::Auto);
    spec.viewer_search_path = Some(empty.clone().into_os_string());
    let dashboard = Dashboard::start(&session, spec, CancellationToken::new())
        .await
        .expect("dashboard");
    assert!(
        matches!(dashboard.sink(), Sink::Serve { .. }),
        "{:?}",
        dashboard.sink()
    );
    let url = dashboard.url().expect("a URL when serving");
    assert!(url.starts_with("http://127.0.0.1:"), "{url}");
    let grpc = dashboard.grpc_url().expect("a gRPC URL");
    assert!(
        grpc.starts_with("rerun+http://127.0.0.1:") && grpc.ends_with("/proxy"),
        "{grpc}"
    );
    assert!(url.contains("?url=rerun%2Bhttp://127.0.0.1:"), "{url}");
    let (status, body) = tokio::task::spawn_blocking({
        let url = url.clone();
        move || http_get_root(&url)
    })
    .await
    .expect("get");
    assert!(status.contains("200"), "{status}");
    assert!(body.to_lowercase().contains("<html"), "the viewer's page");
    let keys = Keys::new("auto");
    publish(&session, &keys, 10).await;
    wait_until("every message received", Duration::from_secs(30), || {
        dashboard.stats().received >= published(10)
    })
    .await;
    let report = dashboard.finish().await.expect("finish");
    assert_eq!(report.url.as_deref(), Some(url.as_str()));
    assert_eq!(report.stats.network_points, 10);
    let _ = std::fs::remove_dir_all(empty);
    session.close().await.expect("close");
}

/// Cancelling the shutdown token stops the logging; finish() still reports everything.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_stops_the_dashboard() {
    let session = lone_session().await;
    let shutdown = CancellationToken::new();
    let spec = DashboardSpec::new("stop", paper(), Sink::Memory);
    let dashboard = Dashboard::start(&session, spec, shutdown.clone())
        .await
        .expect("dashboard");
    publish(&session, &Keys::new("stop"), 5).await;
    wait_until("every message received", Duration::from_secs(30), || {
        dashboard.stats().received >= published(5)
    })
    .await;
    shutdown.cancel();
    let report = dashboard.finish().await.expect("finish");
    let s = report.stats;
    assert_eq!(
        s.received,
        s.malformed + s.logged + s.decimated + s.repeated
    );
    assert_eq!(s.network_points, 5);
    session.close().await.expect("close");
}

/// A flood through a deliberately small queue: whatever the logger keeps up with, every
/// report is accounted for, `network/msd_db` never repeats an iteration, and the last
/// iteration always gets through (the overflow keeps each node's newest report).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_through_a_small_queue_is_accounted_for() {
    const T: u64 = 3000;
    let (dashboard_session, endpoint) = listening_session().await;
    let publisher_session = zenoh::open(zenoh_config(&[], std::slice::from_ref(&endpoint)))
        .await
        .expect("publisher session");
    let mut spec = DashboardSpec::new("flood", paper(), Sink::Memory);
    spec.policy.queue_capacity = 16;
    let dashboard = Dashboard::start(&dashboard_session, spec, CancellationToken::new())
        .await
        .expect("dashboard");
    let started = Instant::now();
    publish(&publisher_session, &Keys::new("flood"), T).await;
    wait_until("every message received", Duration::from_secs(60), || {
        dashboard.stats().received >= published(T)
    })
    .await;
    let memory = dashboard.memory().expect("memory sink");
    let report = dashboard.finish().await.expect("finish");
    let secs = started.elapsed().as_secs_f64();
    let s = report.stats;
    eprintln!(
        "flood: {} messages in {secs:.2} s ({:.0}/s): {} logged, {} decimated, {} network points",
        s.received,
        s.received as f64 / secs,
        s.logged,
        s.decimated,
        s.network_points
    );
    assert_eq!(s.received, published(T));
    assert_eq!(s.malformed, 2);
    assert_eq!(
        s.received,
        s.malformed + s.logged + s.decimated + s.repeated
    );
    assert_eq!(s.last_iteration, Some(T));
    let r = recorded(memory.take());
    let network = r.iterations(entities::NETWORK_MSD_DB);
    assert!(
        network.windows(2).all(|w| w[0] < w[1]),
        "strictly increasing"
    );
    assert_eq!(network.len() as u64, s.network_points);
    assert_eq!(
        r.step_at(entities::DIAGNOSTICS_DECIMATED, i64::MAX),
        Some(s.decimated as f64)
    );
    publisher_session.close().await.expect("close");
    dashboard_session.close().await.expect("close");
}
