//! External data sources: a node fed by a CSV file or by samples published by another zenoh
//! session, instead of the synthetic streams.
//!
//! - CSV, lockstep: three nodes replaying their files equal three `NodeCore`s fed the same rows
//!   in memory, bit for bit, and stop when the files end.
//! - samples, free-running: an outside session publishes `Sample`s on `node/<k>/samples`; the
//!   nodes iterate as they arrive and learn the `w_o` behind them.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use diffusion_estimator::Scenario;
use diffusion_estimator::node::NodeCore;
use diffusion_node::{Keys, Mode, NodeReport, NodeSpec, SourceSpec, run_node};
use diffusion_proto::Sample;
use tokio_util::sync::CancellationToken;

mod common;
use common::{close, sessions};

const SCENARIO: &str = r#"
name = "triangle"
seed = 5
[topology]
kind = "edges"
nodes = 3
edges = [[1, 2], [2, 3], [1, 3]]
[combination]
rule = "scaled-metropolis"
alpha = 0.1
[data]
dimension = 4
regressor_variance = 0.1
noise_scale = 0.1
beta = "uniform"
target = "gaussian"
[[scheme]]
name = "single-bit-sign"
mu = 0.3
sigma = 0.01
projection_std = 0.1
[[scheme]]
name = "full"
mu = 0.3
"#;

const W_O: [f64; 4] = [0.8, -0.5, 0.3, 1.1];

/// xorshift64* and Box–Muller: the test's own data, independent of the core's streams.
struct Gen(u64);

impl Gen {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (a, b) = (self.uniform(), self.uniform());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    }
    /// `(u, d)` with `u ~ N(0, 0.1 I)` and `d = w_o^T u + N(0, 0.01)`.
    fn observation(&mut self) -> (Vec<f64>, f64) {
        let u: Vec<f64> = (0..4).map(|_| 0.1f64.sqrt() * self.normal()).collect();
        let d = u.iter().zip(W_O).map(|(a, b)| a * b).sum::<f64>() + 0.1 * self.normal();
        (u, d)
    }
}

fn spawn_nodes(
    sessions: &[zenoh::Session],
    specs: Vec<NodeSpec>,
    shutdown: &CancellationToken,
) -> Vec<tokio::task::JoinHandle<NodeReport>> {
    specs
        .into_iter()
        .zip(sessions)
        .map(|(spec, session)| {
            let (session, token) = (session.clone(), shutdown.child_token());
            tokio::spawn(async move { run_node(&session, spec, token).await.unwrap() })
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[allow(clippy::needless_range_loop)] // t indexes every node's rows
async fn csv_replay_in_lockstep_equals_nodes_fed_in_memory() {
    let scenario = Arc::new(Scenario::from_toml(SCENARIO, "triangle", "triangle").unwrap());
    let rows = 400;
    let dir: PathBuf = std::env::temp_dir().join(format!("diffusion-csv-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut data: Vec<Vec<(Vec<f64>, f64)>> = Vec::new();
    for k in 1..=3u64 {
        let mut g = Gen(0x9E37_79B9 * k);
        let obs: Vec<(Vec<f64>, f64)> = (0..rows).map(|_| g.observation()).collect();
        let mut text = String::from("u1,u2,u3,u4,d\n");
        for (u, d) in &obs {
            let fields: Vec<String> = u.iter().chain([d]).map(|x| format!("{x:?}")).collect();
            text.push_str(&fields.join(","));
            text.push('\n');
        }
        std::fs::write(dir.join(format!("node-{k}.csv")), text).unwrap();
        data.push(obs);
    }
    // the reference: NodeCores in memory, lockstep, every update delivered
    let mut cores: Vec<NodeCore> = (0..3)
        .map(|k| {
            let mut c = NodeCore::new(&scenario, 0, k, 9);
            c.set_target(Some(W_O.to_vec()));
            c
        })
        .collect();
    for t in 0..rows {
        let sent: Vec<_> = cores
            .iter_mut()
            .enumerate()
            .map(|(k, c)| {
                c.adapt_and_encode_with(&data[k][t].0, data[k][t].1)
                    .unwrap()
            })
            .collect();
        for (to, core) in cores.iter_mut().enumerate() {
            for (from, (seq, payload)) in sent.iter().enumerate() {
                if from != to {
                    core.receive(from, *seq, payload).unwrap();
                }
            }
            core.combine();
        }
    }
    let sessions = sessions(3).await;
    let shutdown = CancellationToken::new();
    let specs = (0..3)
        .map(|k| {
            let mut spec = NodeSpec::new("csv-test", scenario.clone(), 0, k, 9);
            spec.mode = Mode::Lockstep;
            spec.source = SourceSpec::Csv(dir.join("node-{k}.csv"));
            spec.target = Some(W_O.to_vec());
            spec
        })
        .collect();
    let tasks = spawn_nodes(&sessions, specs, &shutdown);
    for (k, task) in tasks.into_iter().enumerate() {
        let r = task.await.unwrap();
        assert_eq!(
            r.iterations,
            rows as u64,
            "node {} stops with its file",
            k + 1
        );
        assert_eq!(r.estimate, cores[k].estimate(), "node {}", k + 1);
        assert_eq!(r.msd, cores[k].msd());
    }
    close(sessions).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn published_samples_drive_free_running_nodes() {
    let scenario = Arc::new(Scenario::from_toml(SCENARIO, "triangle", "triangle").unwrap());
    let samples = 1500u64;
    let mut sessions = sessions(4).await;
    let feeder = sessions.pop().unwrap();
    let shutdown = CancellationToken::new();
    let specs = (0..3)
        .map(|k| {
            let mut spec = NodeSpec::new("samples-test", scenario.clone(), 1, k, 9);
            spec.mode = Mode::FreeRunning { rate_hz: None };
            spec.source = SourceSpec::Samples;
            spec.target = Some(W_O.to_vec());
            spec.iterations = Some(samples);
            spec
        })
        .collect();
    let tasks = spawn_nodes(&sessions, specs, &shutdown);
    let keys = Keys::new("samples-test");
    // wait until every node's liveliness token is visible, so its samples subscriber is there
    for k in 1..=3 {
        loop {
            let replies = feeder.liveliness().get(keys.alive(k)).await.unwrap();
            let mut alive = false;
            while let Ok(r) = replies.recv_async().await {
                alive |= r.result().is_ok();
            }
            if alive {
                break;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    let publishers: Vec<_> = {
        let mut v = Vec::new();
        for k in 1..=3 {
            v.push(feeder.declare_publisher(keys.samples(k)).await.unwrap());
        }
        v
    };
    let mut gens: Vec<Gen> = (1..=3u64).map(|k| Gen(0xABCD_1234 * k)).collect();
    // a bad sample first: counted and skipped, the node goes on
    publishers[0]
        .put(
            Sample {
                node: 1,
                seq: 1,
                u: vec![1.0],
                d: 0.0,
            }
            .encode_to_vec(),
        )
        .await
        .unwrap();
    for seq in 1..=samples {
        for (k, p) in publishers.iter().enumerate() {
            let (u, d) = gens[k].observation();
            let s = Sample {
                node: k as u32 + 1,
                seq,
                u,
                d,
            };
            p.put(s.encode_to_vec()).await.unwrap();
        }
        if seq % 100 == 0 {
            // a sensor's pace, and room for the nodes' queues
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
    let start: f64 = W_O.iter().map(|x| x * x).sum();
    for (k, task) in tasks.into_iter().enumerate() {
        let r = tokio::time::timeout(Duration::from_secs(60), task)
            .await
            .expect("node finished")
            .unwrap();
        assert_eq!(r.iterations, samples, "node {}", k + 1);
        let msd = r.msd.expect("w_o given");
        assert!(
            10.0 * (msd / start).log10() < -15.0,
            "node {} did not learn w_o: MSD {msd}",
            k + 1
        );
        if k == 0 {
            assert_eq!(r.bad_samples, 1);
        }
    }
    drop(publishers);
    sessions.push(feeder);
    close(sessions).await;
}
