//! `ZenohNodes` against simulated nodes: plain zenoh sessions on loopback (multicast off) that
//! declare `alive/<k>`, fetch and follow `config`, and publish `ConfigAck` and `Telemetry` the
//! way the module docs of `diffusion_control::zenoh_nodes` say a node must.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::common::Call;
use axum::http::StatusCode;
use diffusion_control::config::Versioned;
use diffusion_control::validate::{self, ValidConfig};
use diffusion_control::{
    ApiOptions, NodeLive, Nodes, ZenohNodes, router, serve_zenoh, to_proto, zenoh_state,
};
use diffusion_estimator::Scenario;
use diffusion_estimator::scheme::SchemeKind;
use diffusion_node::Keys;
use diffusion_proto::pb;
use prost::Message;
use serde_json::json;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::mpsc;
use tokio_util::sync::CancellationToken;
use zenoh::Session;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;

const CLOSE: Duration = Duration::from_secs(3);

/// The control side's session, listening on a free loopback port.
async fn control_session() -> (Session, String) {
    diffusion_node::loopback::open_peer(&[])
        .await
        .expect("a loopback session")
}

/// A node's session: it only connects to the control session.
async fn node_session(control: &str) -> Session {
    let config = diffusion_node::loopback::peer_config(&[], &[control.to_string()])
        .expect("a peer's configuration");
    zenoh::open(config).await.expect("zenoh::open")
}

async fn close(session: Session) {
    let _ = tokio::time::timeout(CLOSE, session.close()).await;
}

fn paper() -> Arc<Scenario> {
    Arc::new(Scenario::paper_fig3())
}

/// Version 0 of the paper network running `full`.
fn initial() -> Arc<Versioned<ValidConfig>> {
    Arc::new(Versioned {
        version: 0,
        config: validate::initial(&paper(), 1).unwrap(),
    })
}

/// Version `version` of the paper network running `scheme`.
fn version(version: u64, scheme: usize) -> Arc<Versioned<ValidConfig>> {
    Arc::new(Versioned {
        version,
        config: validate::initial(&paper(), scheme).unwrap(),
    })
}

async fn eventually(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let deadline = Instant::now() + timeout;
    while !f() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

fn alive_ids(live: &[NodeLive]) -> Vec<usize> {
    live.iter().filter(|l| l.alive).map(|l| l.id).collect()
}

async fn wait_alive(nodes: &dyn Nodes, ids: &[usize]) {
    eventually(
        &format!("nodes {ids:?} alive"),
        Duration::from_secs(10),
        || alive_ids(&nodes.live()) == ids,
    )
    .await;
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Behaviour {
    /// Switches to every newer version and acknowledges it.
    Ack,
    /// Receives configs but never acknowledges (nor reports a newer version).
    Silent,
    /// Acts as if the first `n` publications were lost, then acknowledges.
    LoseFirst(usize),
    /// Acts as if every publication was lost until [`FakeNode::open_gate`], then acknowledges.
    Gated,
}

/// A simulated node: fetches the current config, follows `config`, acknowledges.
struct FakeNode {
    session: Session,
    /// The config the queryable answered at start.
    fetched: Option<pb::NetworkConfig>,
    /// Versions received on `config`, in order (repeats included).
    received: Arc<Mutex<Vec<u64>>>,
    /// Closed: publications are ignored (as if lost).
    gate: Arc<AtomicBool>,
    _token: LivelinessToken,
    _subscriber: Subscriber<()>,
    task: tokio::task::JoinHandle<()>,
}

impl FakeNode {
    async fn start(control: &str, network: &str, id: usize, behaviour: Behaviour) -> Self {
        let session = node_session(control).await;
        let keys = Keys::new(network);
        // Subscribe first, then fetch, then show the token (as a node does).
        let (tx, mut rx) = mpsc::unbounded_channel::<pb::NetworkConfig>();
        let subscriber = session
            .declare_subscriber(keys.config())
            .callback(move |sample| {
                if let Ok(c) = pb::NetworkConfig::decode(&*sample.payload().to_bytes()) {
                    let _ = tx.send(c);
                }
            })
            .await
            .unwrap();
        let fetched = fetch(&session, &keys).await;
        let received = Arc::new(Mutex::new(Vec::new()));
        let gate = Arc::new(AtomicBool::new(behaviour != Behaviour::Gated));
        let ack = session.declare_publisher(keys.ack(id)).await.unwrap();
        let telemetry = session.declare_publisher(keys.telemetry(id)).await.unwrap();
        let mut running = 0;
        let mut seq = 1;
        if behaviour != Behaviour::Silent
            && let Some(c) = &fetched
        {
            running = c.version;
            let msg = pb::ConfigAck {
                node: id as u32,
                version: running,
                seq,
            };
            ack.put(msg.encode_to_vec()).await.unwrap();
        }
        let token = session
            .liveliness()
            .declare_token(keys.alive(id))
            .await
            .unwrap();
        let task = {
            let (received, gate) = (Arc::clone(&received), Arc::clone(&gate));
            tokio::spawn(async move {
                let mut lost = 0;
                while let Some(config) = rx.recv().await {
                    received.lock().unwrap().push(config.version);
                    match behaviour {
                        Behaviour::Silent => continue,
                        Behaviour::LoseFirst(n) if lost < n => {
                            lost += 1;
                            continue;
                        }
                        Behaviour::Gated if !gate.load(Ordering::Relaxed) => continue,
                        _ => {}
                    }
                    if config.version <= running {
                        continue; // a republication: nothing to do
                    }
                    running = config.version;
                    seq += 1;
                    let msg = pb::ConfigAck {
                        node: id as u32,
                        version: running,
                        seq,
                    };
                    ack.put(msg.encode_to_vec()).await.unwrap();
                    let t = pb::Telemetry {
                        sender: id as u32,
                        seq,
                        config_version: running,
                        ..Default::default()
                    };
                    telemetry.put(t.encode_to_vec()).await.unwrap();
                }
            })
        };
        Self {
            session,
            fetched,
            received,
            gate,
            _token: token,
            _subscriber: subscriber,
            task,
        }
    }

    fn open_gate(&self) {
        self.gate.store(true, Ordering::Relaxed);
    }

    fn received(&self) -> Vec<u64> {
        self.received.lock().unwrap().clone()
    }

    async fn stop(self) {
        self.task.abort();
        drop(self._token);
        drop(self._subscriber);
        close(self.session).await;
    }
}

/// What the `config` queryable answers (one reply expected).
async fn fetch(session: &Session, keys: &Keys) -> Option<pb::NetworkConfig> {
    let replies = session
        .get(keys.config())
        .timeout(Duration::from_secs(3))
        .await
        .unwrap();
    let mut out = None;
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            assert_eq!(sample.key_expr().as_str(), keys.config());
            let c = pb::NetworkConfig::decode(&*sample.payload().to_bytes()).unwrap();
            assert!(out.is_none(), "one reply");
            out = Some(c);
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn apply_waits_for_the_live_nodes_and_names_the_one_that_never_acks() {
    let net = "zn-laggard";
    let (control, endpoint) = control_session().await;
    let nodes = ZenohNodes::new(&control, net, 7, initial()).await.unwrap();
    let n1 = FakeNode::start(&endpoint, net, 1, Behaviour::Ack).await;
    let n2 = FakeNode::start(&endpoint, net, 2, Behaviour::Ack).await;
    let n3 = FakeNode::start(&endpoint, net, 3, Behaviour::Silent).await;
    wait_alive(&nodes, &[1, 2, 3]).await;
    // every node fetched version 0 at start, and 1 and 2 acknowledged it
    for n in [&n1, &n2, &n3] {
        assert_eq!(n.fetched.as_ref().unwrap(), &to_proto(&initial()));
    }
    eventually("acks of version 0", Duration::from_secs(5), || {
        nodes.acked(1) == Some(0) && nodes.acked(2) == Some(0)
    })
    .await;
    assert_eq!(nodes.acked(3), None);

    let started = Instant::now();
    let outcome = nodes
        .apply(version(1, 3), Duration::from_millis(1500))
        .await;
    let elapsed = started.elapsed();
    assert_eq!(outcome.applied, vec![1, 2]);
    assert_eq!(outcome.pending, vec![3]);
    assert_eq!(outcome.not_live, vec![4, 5, 6, 7]);
    assert!(elapsed >= Duration::from_millis(1500), "{elapsed:?}");
    assert!(elapsed < Duration::from_secs(4), "{elapsed:?}");
    // republished while node 3 lagged (~every 200 ms), and it did receive them
    let times = n3.received().iter().filter(|&&v| v == 1).count();
    assert!(times >= 4, "node 3 got version 1 {times} times");
    assert_eq!(nodes.acked(1), Some(1));
    assert_eq!(nodes.current().version, 1);

    // node 3 stops: the next version is not waited for on it, and resolves at once
    n3.stop().await;
    wait_alive(&nodes, &[1, 2]).await;
    let started = Instant::now();
    let outcome = nodes.apply(version(2, 4), Duration::from_secs(5)).await;
    assert_eq!(outcome.applied, vec![1, 2]);
    assert!(outcome.pending.is_empty(), "{outcome:?}");
    assert_eq!(outcome.not_live, vec![3, 4, 5, 6, 7]);
    assert!(
        started.elapsed() < Duration::from_secs(2),
        "{:?}",
        started.elapsed()
    );
    // a stopped node is still listed, as down
    let live = nodes.live();
    assert_eq!(live.iter().map(|l| l.id).collect::<Vec<_>>(), vec![1, 2, 3]);
    assert!(!live[2].alive);
    assert_eq!(live[0].config_version, 2);

    n1.stop().await;
    n2.stop().await;
    drop(nodes);
    close(control).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn late_joiners_fetch_the_current_config_and_are_waited_for_once_up() {
    let net = "zn-late";
    let (control, endpoint) = control_session().await;
    let nodes = Arc::new(ZenohNodes::new(&control, net, 7, initial()).await.unwrap());
    let n1 = FakeNode::start(&endpoint, net, 1, Behaviour::Ack).await;
    wait_alive(&*nodes, &[1]).await;
    let v1 = version(1, 2); // reduced-dim r = 1
    let outcome = nodes.apply(Arc::clone(&v1), Duration::from_secs(5)).await;
    assert_eq!(outcome.applied, vec![1]);
    assert_eq!(outcome.not_live, vec![2, 3, 4, 5, 6, 7]);

    // node 2 starts after the change: the queryable hands it version 1 (it then ignores the
    // next version until its gate opens, which keeps the next change waiting)
    let n2 = FakeNode::start(&endpoint, net, 2, Behaviour::Gated).await;
    let fetched = n2.fetched.clone().expect("the queryable answers");
    assert_eq!(fetched, to_proto(&v1));
    assert_eq!(fetched.version, 1);
    assert_eq!(
        fetched.scheme.unwrap().kind,
        Some(pb::scheme_config::Kind::ReducedDim(1))
    );
    wait_alive(&*nodes, &[1, 2]).await;

    // node 3 comes up during a change: it fetches the new version from the queryable and
    // acknowledges it; the change completes once node 2 catches up
    let apply = {
        let nodes = Arc::clone(&nodes);
        tokio::spawn(async move { nodes.apply(version(2, 4), Duration::from_secs(20)).await })
    };
    tokio::time::sleep(Duration::from_millis(50)).await;
    let n3 = FakeNode::start(&endpoint, net, 3, Behaviour::Ack).await;
    assert_eq!(n3.fetched.as_ref().map(|c| c.version), Some(2));
    wait_alive(&*nodes, &[1, 2, 3]).await;
    eventually("node 3's ack", Duration::from_secs(10), || {
        nodes.acked(3) == Some(2)
    })
    .await;
    assert!(!apply.is_finished(), "node 2 has not acknowledged");
    let started = Instant::now();
    n2.open_gate();
    let outcome = apply.await.unwrap();
    assert_eq!(outcome.applied, vec![1, 2, 3], "{outcome:?}");
    assert!(outcome.pending.is_empty());
    assert_eq!(outcome.not_live, vec![4, 5, 6, 7]);
    // caught by the next republication
    assert!(
        started.elapsed() < Duration::from_secs(5),
        "{:?}",
        started.elapsed()
    );

    // a node that comes up during a change and does not ack is a laggard, not "not live"
    // (node 5, up from the start and silent, keeps the change waiting)
    let n5 = FakeNode::start(&endpoint, net, 5, Behaviour::Silent).await;
    wait_alive(&*nodes, &[1, 2, 3, 5]).await;
    let apply = {
        let nodes = Arc::clone(&nodes);
        tokio::spawn(async move { nodes.apply(version(3, 1), Duration::from_secs(3)).await })
    };
    tokio::time::sleep(Duration::from_millis(100)).await;
    let n4 = FakeNode::start(&endpoint, net, 4, Behaviour::Silent).await;
    assert_eq!(n4.fetched.as_ref().map(|c| c.version), Some(3));
    wait_alive(&*nodes, &[1, 2, 3, 4, 5]).await;
    let outcome = apply.await.unwrap();
    assert_eq!(outcome.applied, vec![1, 2, 3], "{outcome:?}");
    assert_eq!(outcome.pending, vec![4, 5]);
    assert_eq!(outcome.not_live, vec![6, 7]);

    for n in [n1, n2, n3, n4, n5] {
        n.stop().await;
    }
    drop(nodes);
    close(control).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lost_publication_is_republished_until_acknowledged() {
    let net = "zn-lossy";
    let (control, endpoint) = control_session().await;
    let nodes = ZenohNodes::new(&control, net, 7, initial()).await.unwrap();
    let n1 = FakeNode::start(&endpoint, net, 1, Behaviour::LoseFirst(2)).await;
    wait_alive(&nodes, &[1]).await;
    let started = Instant::now();
    let outcome = nodes.apply(version(1, 4), Duration::from_secs(5)).await;
    let elapsed = started.elapsed();
    assert_eq!(outcome.applied, vec![1], "{outcome:?}");
    assert!(outcome.is_complete());
    // the third publication was the one that got through: the apply loop and the
    // reconciliation (the node runs an older version) both republish every 200 ms, so it
    // came at least one period in
    assert!(elapsed >= Duration::from_millis(150), "{elapsed:?}");
    assert!(elapsed < Duration::from_secs(3), "{elapsed:?}");
    let received = n1.received();
    assert!(
        received.len() >= 3 && received.iter().all(|&v| v == 1),
        "{received:?}"
    );
    n1.stop().await;
    drop(nodes);
    close(control).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_reflects_telemetry_and_liveliness_and_ignores_garbage() {
    let net = "zn-live";
    let keys = Keys::new(net);
    let (control, endpoint) = control_session().await;
    let nodes = ZenohNodes::new(&control, net, 7, initial()).await.unwrap();
    assert!(nodes.live().is_empty(), "nodes never heard of are absent");
    let session = node_session(&endpoint).await;
    let token = session
        .liveliness()
        .declare_token(keys.alive(5))
        .await
        .unwrap();
    wait_alive(&nodes, &[5]).await;
    let fresh = nodes.live();
    assert_eq!(fresh.len(), 1);
    assert_eq!(fresh[0].seq, 0);
    assert_eq!(fresh[0].msd, None);

    let telemetry = pb::Telemetry {
        sender: 5,
        seq: 42,
        config_version: 0,
        estimate: vec![0.5; 6],
        msd: Some(0.125),
        squared_error: 0.01,
        payload_bits_sent: 42 * 64,
        encoded_bytes_sent: 42 * 80,
        updates_received: 120,
        updates_dropped: 3,
        updates_rejected: 1,
        resyncs: 2,
        updates_sent: 42,
        telemetry_bytes_sent: 378,
        ack_bytes_sent: 42,
        ..Default::default()
    };
    // garbage, a sender that disagrees with its key, an id out of range: all ignored
    session
        .put(keys.telemetry(5), vec![0xff_u8, 0xff, 0xff])
        .await
        .unwrap();
    let liar = pb::Telemetry {
        sender: 6,
        seq: 999,
        ..telemetry.clone()
    };
    session
        .put(keys.telemetry(5), liar.encode_to_vec())
        .await
        .unwrap();
    let far = pb::Telemetry {
        sender: 9,
        ..telemetry.clone()
    };
    session
        .put(keys.telemetry(9), far.encode_to_vec())
        .await
        .unwrap();
    let bad_ack = pb::ConfigAck {
        node: 4,
        version: 7,
        seq: 1,
    };
    session
        .put(keys.ack(5), bad_ack.encode_to_vec())
        .await
        .unwrap();
    session
        .put(keys.ack(5), b"not protobuf at all".to_vec())
        .await
        .unwrap();
    session
        .put(keys.telemetry(5), telemetry.encode_to_vec())
        .await
        .unwrap();
    eventually("telemetry of node 5", Duration::from_secs(5), || {
        nodes.live().first().is_some_and(|l| l.seq == 42)
    })
    .await;
    let live = nodes.live();
    assert_eq!(live.len(), 1, "{live:?}");
    let l = &live[0];
    assert_eq!(l.id, 5);
    assert!(l.alive);
    assert_eq!(l.msd, Some(0.125));
    assert_eq!(l.payload_bits_sent, 42 * 64);
    assert_eq!(l.encoded_bytes_sent, 42 * 80);
    assert_eq!(l.published_bytes, 42 * 80 + 378 + 42);
    assert_eq!(l.published_bytes_per_iteration, Some(90.0));
    assert_eq!(l.updates_sent, 42);
    assert_eq!(
        (
            l.updates_received,
            l.updates_dropped,
            l.updates_rejected,
            l.resyncs
        ),
        (120, 3, 1, 2)
    );
    assert_eq!(l.config_version, 0);
    assert!(l.last_seen_secs < 5.0);
    assert_eq!(
        nodes.acked(5),
        Some(0),
        "telemetry counts as an ack of its version"
    );

    // the token goes: still listed, as down, with its last telemetry
    drop(token);
    eventually("node 5 down", Duration::from_secs(5), || {
        nodes.live().first().is_some_and(|l| !l.alive)
    })
    .await;
    assert_eq!(nodes.live()[0].seq, 42);
    close(session).await;
    drop(nodes);
    close(control).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_patch_answers_200_once_every_live_node_acked_and_504_naming_the_laggard() {
    let net = "zn-rest";
    let (control, endpoint) = control_session().await;
    let options = ApiOptions {
        token: None,
        apply_timeout: Duration::from_millis(1000),
        request_timeout: Duration::from_secs(10),
        state_file: None,
        ..ApiOptions::default()
    };
    let (state, nodes) = zenoh_state(&control, net, paper(), 1, options)
        .await
        .unwrap();
    let app = router(state.clone());
    let mut fake = Vec::new();
    for id in 1..=3 {
        fake.push(FakeNode::start(&endpoint, net, id, Behaviour::Ack).await);
    }
    wait_alive(&*nodes, &[1, 2, 3]).await;

    let reply = Call::patch("/v1/network", r#"{"scheme": {"name": "single-bit-sign"}}"#)
        .without("authorization")
        .send(&app)
        .await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.text);
    let body = reply.json();
    assert_eq!(body["version"], 1);
    assert_eq!(body["outcome"]["applied"], json!([1, 2, 3]));
    assert_eq!(body["outcome"]["not_live"], json!([4, 5, 6, 7]));
    assert_eq!(nodes.current().config.scheme(), SchemeKind::SingleBitSign);
    let node2 = Call::get("/v1/nodes/2").send(&app).await.json();
    assert_eq!(node2["live"]["config_version"], 1, "{node2}");
    assert_eq!(node2["live"]["alive"], true);

    // node 4 comes up and never acknowledges: the next change is a 504 naming it
    fake.push(FakeNode::start(&endpoint, net, 4, Behaviour::Silent).await);
    wait_alive(&*nodes, &[1, 2, 3, 4]).await;
    let started = Instant::now();
    let reply = Call::patch("/v1/network", r#"{"mu": 0.02}"#)
        .without("authorization")
        .send(&app)
        .await;
    assert!(started.elapsed() >= Duration::from_millis(1000));
    assert_eq!(reply.status, StatusCode::GATEWAY_TIMEOUT, "{}", reply.text);
    let error = &reply.json()["error"];
    assert_eq!(error["code"], "apply_timeout");
    assert_eq!(error["version"], 2);
    assert_eq!(error["pending"], json!([4]));
    assert_eq!(error["applied"], json!([1, 2, 3]));
    assert_eq!(error["not_live"], json!([5, 6, 7]));
    // accepted anyway: it is what the queryable serves now
    assert_eq!(state.current().version, 2);
    assert_eq!(nodes.current().version, 2);
    assert_eq!(
        fetch(&control, nodes.keys()).await.unwrap().mu,
        vec![0.02; 7]
    );

    for n in fake {
        n.stop().await;
    }
    drop(app);
    drop(state);
    drop(nodes);
    close(control).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serve_zenoh_serves_the_api_until_shutdown() {
    let net = "zn-serve";
    let (control, endpoint) = control_session().await;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let shutdown = CancellationToken::new();
    let server = {
        let (control, shutdown) = (control.clone(), shutdown.clone());
        tokio::spawn(async move {
            serve_zenoh(
                &control,
                net,
                paper(),
                1,
                ApiOptions::default(),
                listener,
                shutdown,
            )
            .await
        })
    };
    // once the service is up, a node fetches version 0 from its queryable
    let keys = Keys::new(net);
    let deadline = Instant::now() + Duration::from_secs(10);
    while fetch(&control, &keys).await.is_none() {
        assert!(
            Instant::now() < deadline,
            "the config queryable never answered"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let n1 = FakeNode::start(&endpoint, net, 1, Behaviour::Ack).await;
    assert_eq!(n1.fetched.as_ref().map(|c| c.version), Some(0));
    assert_eq!(n1.fetched.as_ref().unwrap(), &to_proto(&initial()));
    let get = |path: &'static str| async move {
        let mut stream = tokio::net::TcpStream::connect(addr).await.unwrap();
        let request = format!("GET {path} HTTP/1.1\r\nHost: test\r\nConnection: close\r\n\r\n");
        stream.write_all(request.as_bytes()).await.unwrap();
        let mut response = String::new();
        stream.read_to_string(&mut response).await.unwrap();
        response
    };
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let health = get("/healthz").await;
        assert!(health.starts_with("HTTP/1.1 200"), "{health}");
        if health.contains("\"nodes_alive\":1") {
            break;
        }
        assert!(Instant::now() < deadline, "node 1 never showed: {health}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    shutdown.cancel();
    tokio::time::timeout(Duration::from_secs(5), server)
        .await
        .expect("serve_zenoh stops after shutdown")
        .unwrap()
        .unwrap();
    n1.stop().await;
    close(control).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_arguments_are_refused() {
    let (control, _) = control_session().await;
    let e = ZenohNodes::new(&control, "a/b", 7, initial())
        .await
        .unwrap_err();
    assert!(e.to_string().contains("cannot be used"), "{e}");
    let e = ZenohNodes::new(&control, "ok", 5, initial())
        .await
        .unwrap_err();
    assert!(e.to_string().contains("7 nodes"), "{e}");
    let e = ZenohNodes::new(&control, "ok", 0, initial())
        .await
        .unwrap_err();
    assert!(e.to_string().contains("at least one"), "{e}");
    close(control).await;
}

/// A control service that starts without a state file adopts the configuration most live
/// nodes serve on `node/<k>/config` (byte for byte), not version 0, and not the one node
/// that serves a lie of a higher version.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_a_state_file_the_service_adopts_what_most_nodes_run() {
    let net = "zn-adopt";
    let (control, endpoint) = control_session().await;
    let keys = Keys::new(net);
    let running = version(4, 3); // single-bit-sign as version 4
    let lie = version(9, 2); // reduced-dim-r1 as version 9, from one node only
    let mut sessions = Vec::new();
    let mut queryables = Vec::new();
    for k in 1..=7 {
        let s = node_session(&endpoint).await;
        let served = if k == 5 { &lie } else { &running };
        // nodes 6 and 7 run version 0: they serve nothing
        if k < 6 {
            let bytes = to_proto(served).encode_to_vec();
            let key = keys.node_config(k);
            let q = s
                .declare_queryable(key.clone())
                .callback(move |query| {
                    let (key, bytes) = (key.clone(), bytes.clone());
                    tokio::spawn(async move {
                        let _ = query.reply(key, bytes).await;
                    });
                })
                .await
                .expect("queryable");
            queryables.push(q);
        }
        sessions.push(s);
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let options = ApiOptions {
        token: None,
        apply_timeout: Duration::from_millis(500),
        request_timeout: Duration::from_secs(10),
        state_file: None,
        ..ApiOptions::default()
    };
    let (state, _nodes) = zenoh_state(&control, net, paper(), 1, options)
        .await
        .expect("starts");
    let current = state.current();
    assert_eq!(current.version, 4, "adopted version");
    assert_eq!(current.config.scheme(), SchemeKind::SingleBitSign);
    assert_eq!(current.config.config(), running.config.config());
    drop(state);
    drop(queryables);
    for s in sessions {
        close(s).await;
    }
    close(control).await;
}
