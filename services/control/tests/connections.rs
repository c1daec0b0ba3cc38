//! The API's HTTP server under connection abuse, over real TCP on loopback.
//!
//! - An idle flood: up to 20 000 TCP connections that send nothing (as many as this process's
//!   descriptor limit allows beside what it needs itself; the number is printed). The server
//!   holds at most `max_connections` of them, evicting the oldest idle one for each new
//!   connection, so `/healthz` on a fresh connection is answered within 1 s while they are all
//!   open, a new zenoh session still links to the zenoh listener of the same process (they
//!   share its descriptors, which an unbounded server exhausted), and the server's resident
//!   memory comes back to its level before.
//! - A flood from another address (127.0.0.2; Linux routes all of 127/8 to loopback), idle and
//!   then churning (every connection the server closes is opened again at once, by 8
//!   connectors): at least 99 % of well-formed requests from 127.0.0.1, each sent 100 ms after
//!   its connection opened, are answered within 2 s, because the flood's address holds at
//!   most its share and only ever evicts its own (evicting the oldest idle connection of
//!   anyone, as before, cut most of them off: the flood opens far more than 256 connections
//!   in 100 ms).
//! - A slow client (slowloris): a connection that sends half a request head and then nothing is
//!   closed after the header timeout.

mod common;

use std::io::{Read, Write};
use std::net::TcpStream as StdStream;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use common::FakeNodes;
use diffusion_control::{ServeOptions, ServeStats, serve_bounded};
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;

/// The soft limit on open files of this process (`/proc/self/limits`), if readable.
fn open_files_limit() -> Option<usize> {
    let limits = std::fs::read_to_string("/proc/self/limits").ok()?;
    let line = limits.lines().find(|l| l.starts_with("Max open files"))?;
    line.split_whitespace().nth(3)?.parse().ok()
}

fn rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// `GET /healthz` on a fresh connection: the status line, within `limit`.
fn healthz(addr: std::net::SocketAddr, limit: Duration) -> Result<String, String> {
    let mut s = StdStream::connect_timeout(&addr, limit).map_err(|e| e.to_string())?;
    s.set_read_timeout(Some(limit)).map_err(|e| e.to_string())?;
    s.write_all(b"GET /healthz HTTP/1.1\r\nhost: x\r\nconnection: close\r\n\r\n")
        .map_err(|e| e.to_string())?;
    let mut text = String::new();
    s.read_to_string(&mut text).map_err(|e| e.to_string())?;
    Ok(text.lines().next().unwrap_or("").to_string())
}

async fn start(
    options: ServeOptions,
) -> (std::net::SocketAddr, Arc<ServeStats>, CancellationToken) {
    let (app, _nodes, _state) = common::app(FakeNodes::new(7), None);
    let listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
    let addr = listener.local_addr().expect("addr");
    let stats = Arc::new(ServeStats::default());
    let stop = CancellationToken::new();
    tokio::spawn(serve_bounded(
        listener,
        app,
        options,
        stats.clone(),
        stop.clone(),
    ));
    (addr, stats, stop)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_idle_flood_leaves_healthz_and_the_zenoh_listener_answering() {
    let max = 128;
    // the zenoh listener the API shares its process with (what `diffusion run` hosts)
    let zport = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let zendpoint = format!("tcp/127.0.0.1:{zport}");
    let listener = zenoh::open(zenoh_config(&zendpoint, true))
        .await
        .expect("the zenoh listener opens");
    let (addr, stats, stop) = start(ServeOptions {
        max_connections: max,
        header_timeout: Duration::from_secs(30),
        ..ServeOptions::default()
    })
    .await;
    assert!(
        healthz(addr, Duration::from_secs(1))
            .expect("answers")
            .contains("200")
    );
    let rss_before = rss_bytes();
    let wanted = open_files_limit()
        .map_or(20_000, |l| l.saturating_sub(1_000))
        .min(20_000);
    let idle = tokio::task::spawn_blocking(move || {
        let mut held = Vec::with_capacity(wanted);
        for _ in 0..wanted {
            match StdStream::connect(addr) {
                Ok(s) => held.push(s),
                Err(e) => {
                    eprintln!("connect failed after {}: {e}", held.len());
                    break;
                }
            }
        }
        held
    })
    .await
    .expect("connector");
    let opened = idle.len();
    let started = Instant::now();
    let status = tokio::task::spawn_blocking(move || healthz(addr, Duration::from_secs(1)))
        .await
        .expect("client");
    let answered_in = started.elapsed();
    // a new zenoh session links to the listener while the flood holds its connections
    let started = Instant::now();
    let linked = match zenoh::open(zenoh_config(&zendpoint, false)).await {
        Ok(session) => {
            let deadline = Instant::now() + Duration::from_secs(5);
            let mut linked = false;
            while !linked && Instant::now() < deadline {
                linked = session
                    .info()
                    .peers_zid()
                    .await
                    .any(|z| z == listener.zid());
                if !linked {
                    tokio::time::sleep(Duration::from_millis(20)).await;
                }
            }
            let _ = session.close().await;
            linked
        }
        Err(e) => {
            eprintln!("a new zenoh session during the flood: {e}");
            false
        }
    };
    eprintln!(
        "a new zenoh session during the flood: linked {linked} in {:.1} ms",
        started.elapsed().as_secs_f64() * 1e3
    );
    let open = stats.open.load(Ordering::Relaxed);
    eprintln!(
        "{opened} idle connections: /healthz {status:?} in {:.1} ms; the server holds {open} (max {max}), evicted {}, refused {}",
        answered_in.as_secs_f64() * 1e3,
        stats.evicted.load(Ordering::Relaxed),
        stats.refused.load(Ordering::Relaxed),
    );
    assert!(
        opened >= 10_000,
        "only {opened} connections could be opened"
    );
    assert!(
        status.as_deref().is_ok_and(|s| s.contains("200")),
        "healthz within 1 s during the flood: {status:?}"
    );
    assert!(linked, "no new zenoh session could link during the flood");
    assert!(open <= max as u64, "{open} connections held");
    assert!(stats.evicted.load(Ordering::Relaxed) >= (opened - max) as u64 / 2);
    drop(idle);
    // the evicted and the dropped connections are gone; memory comes back
    let deadline = Instant::now() + Duration::from_secs(10);
    while stats.open.load(Ordering::Relaxed) > 1 && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let rss_after = rss_bytes();
    if let (Some(before), Some(after)) = (rss_before, rss_after) {
        eprintln!(
            "resident memory {:.1} MB before, {:.1} MB after",
            before as f64 / 1e6,
            after as f64 / 1e6
        );
        assert!(
            after < before + 32_000_000,
            "memory stayed up: {before} -> {after}"
        );
    }
    assert!(
        healthz(addr, Duration::from_secs(1))
            .expect("answers")
            .contains("200")
    );
    stop.cancel();
    let _ = listener.close().await;
}

/// A peer on loopback, listening on `endpoint` or connecting to it, multicast off.
fn zenoh_config(endpoint: &str, listen: bool) -> zenoh::Config {
    let mut c = zenoh::Config::default();
    let key = if listen {
        "listen/endpoints"
    } else {
        "connect/endpoints"
    };
    for (k, v) in [
        ("mode", r#""peer""#.to_string()),
        ("scouting/multicast/enabled", "false".to_string()),
        (key, format!("[\"{endpoint}\"]")),
    ] {
        c.insert_json5(k, &v).expect("a valid zenoh key");
    }
    c
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_slow_client_is_closed_after_the_header_timeout() {
    let (addr, stats, stop) = start(ServeOptions {
        max_connections: 16,
        header_timeout: Duration::from_millis(500),
        ..ServeOptions::default()
    })
    .await;
    let closed_after = tokio::task::spawn_blocking(move || {
        let mut s = StdStream::connect(addr).expect("connect");
        s.write_all(b"GET /healthz HTTP/1.1\r\nhost:")
            .expect("half a head");
        s.set_read_timeout(Some(Duration::from_secs(5)))
            .expect("timeout");
        let started = Instant::now();
        let mut buf = [0u8; 512];
        // the server closes it (EOF, or a 408 and then EOF)
        loop {
            match s.read(&mut buf) {
                Ok(0) | Err(_) => return started.elapsed(),
                Ok(_) => continue,
            }
        }
    })
    .await
    .expect("client");
    eprintln!(
        "a half-sent request head was closed after {:.2} s",
        closed_after.as_secs_f64()
    );
    assert!(closed_after < Duration::from_secs(4), "{closed_after:?}");
    assert!(
        healthz(addr, Duration::from_secs(1))
            .expect("answers")
            .contains("200")
    );
    assert_eq!(stats.refused.load(Ordering::Relaxed), 0);
    stop.cancel();
}

/// `GET /healthz` from 127.0.0.1 with a deadline of `limit` for the whole exchange; the
/// request goes `think` after connecting (a client across a LAN, or busy with a TLS
/// handshake: during that time the connection is idle, and a flood that opens connections
/// faster than the table's size per `think` would have it evicted under a policy that
/// evicts the oldest idle connection of anyone).
async fn healthz_async(addr: std::net::SocketAddr, think: Duration, limit: Duration) -> bool {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let exchange = async {
        let mut s = tokio::net::TcpStream::connect(addr).await.ok()?;
        tokio::time::sleep(think).await;
        s.write_all(b"GET /healthz HTTP/1.1\r\nhost: x\r\nconnection: close\r\n\r\n")
            .await
            .ok()?;
        let mut text = Vec::new();
        s.read_to_end(&mut text).await.ok()?;
        Some(text.starts_with(b"HTTP/1.1 200"))
    };
    matches!(tokio::time::timeout(limit, exchange).await, Ok(Some(true)))
}

/// Connections from 127.0.0.2 to `addr`, re-opened as fast as they are closed: `connectors`
/// tasks, each holding up to `hold` at once (the oldest dropped first), until `stop`. Returns
/// how many were opened.
fn flood_from_another_address(
    addr: std::net::SocketAddr,
    connectors: usize,
    hold: usize,
    stop: CancellationToken,
) -> tokio::task::JoinHandle<u64> {
    tokio::spawn(async move {
        let mut tasks = Vec::new();
        for _ in 0..connectors {
            let stop = stop.clone();
            tasks.push(tokio::spawn(async move {
                let mut held = std::collections::VecDeque::new();
                let mut opened = 0u64;
                while !stop.is_cancelled() {
                    let Ok(socket) = tokio::net::TcpSocket::new_v4() else {
                        break;
                    };
                    if socket
                        .bind("127.0.0.2:0".parse().expect("an address"))
                        .is_err()
                    {
                        break;
                    }
                    match tokio::time::timeout(Duration::from_secs(1), socket.connect(addr)).await {
                        Ok(Ok(s)) => {
                            opened += 1;
                            held.push_back(s);
                            if held.len() > hold {
                                held.pop_front();
                            }
                        }
                        _ => tokio::time::sleep(Duration::from_millis(1)).await,
                    }
                    // drop the connections the server closed, so they are opened again
                    if opened.is_multiple_of(64) {
                        let mut probe = [0u8; 1];
                        held.retain(|s| !matches!(s.try_read(&mut probe), Ok(0)));
                        tokio::task::yield_now().await;
                    }
                }
                opened
            }));
        }
        let mut opened = 0;
        for t in tasks {
            opened += t.await.unwrap_or(0);
        }
        opened
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_from_one_address_does_not_cut_off_another() {
    let (addr, stats, stop) = start(ServeOptions::default()).await;
    let flood_stop = CancellationToken::new();
    let flood = flood_from_another_address(addr, 8, 250, flood_stop.clone());
    // let it fill its share and churn
    tokio::time::sleep(Duration::from_millis(500)).await;
    let requests = 100;
    let mut answered = 0;
    for _ in 0..requests {
        let think = Duration::from_millis(100);
        if healthz_async(addr, think, Duration::from_secs(2)).await {
            answered += 1;
        }
    }
    flood_stop.cancel();
    let opened = flood.await.expect("the flood");
    eprintln!(
        "a churning flood from 127.0.0.2 ({opened} connections opened): {answered} of {requests} requests from 127.0.0.1 answered within 2 s; the server evicted {} and refused {}",
        stats.evicted.load(Ordering::Relaxed),
        stats.refused.load(Ordering::Relaxed),
    );
    assert!(opened > 2_000, "the flood opened only {opened} connections");
    assert!(
        answered * 100 >= requests * 99,
        "{answered} of {requests} answered"
    );
    stop.cancel();
}
