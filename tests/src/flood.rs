//! A connection flood from one source address: idle TCP connections and stalled TLS
//! ClientHellos against a listener, every one the listener closes opened again at once. On
//! loopback the flood binds another address of 127/8 (Linux routes all of it to loopback), so
//! the listener sees it as another host than the legitimate clients on 127.0.0.1.

use std::collections::VecDeque;
use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use tokio::io::AsyncWriteExt;
use tokio::net::{TcpSocket, TcpStream};
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

/// The first bytes of a TLS ClientHello: a handshake record header announcing 512 bytes, and
/// the start of the handshake message. The rest never comes.
const STALLED_HELLO: [u8; 9] = [0x16, 0x03, 0x01, 0x02, 0x00, 0x01, 0x00, 0x01, 0xfc];

/// What a flood did.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct FloodStats {
    /// Connections opened (each one the listener closed was opened again).
    pub opened: u64,
    /// Connect attempts that failed (refused, timed out, out of ports).
    pub failed: u64,
}

/// A running flood; [`stop`](Self::stop) ends it.
pub struct ConnectionFlood {
    stop: CancellationToken,
    tasks: Vec<JoinHandle<()>>,
    opened: Arc<AtomicU64>,
    failed: Arc<AtomicU64>,
}

impl ConnectionFlood {
    /// From `source`, holds `idle` idle connections and `stalled` connections that sent the
    /// start of a TLS ClientHello, against `target`, re-opening each one closed.
    pub fn start(target: SocketAddr, source: IpAddr, idle: usize, stalled: usize) -> Self {
        let stop = CancellationToken::new();
        let (opened, failed) = (Arc::new(AtomicU64::new(0)), Arc::new(AtomicU64::new(0)));
        let mut tasks = Vec::new();
        // a few connectors per kind, each holding its share
        for (count, hello) in [(idle, false), (stalled, true)] {
            let connectors = count.div_ceil(500).clamp(1, 8);
            for c in 0..connectors {
                let share = count / connectors + usize::from(c < count % connectors);
                if share == 0 {
                    continue;
                }
                tasks.push(tokio::spawn(hold(
                    target,
                    source,
                    share,
                    hello,
                    stop.clone(),
                    opened.clone(),
                    failed.clone(),
                )));
            }
        }
        Self {
            stop,
            tasks,
            opened,
            failed,
        }
    }

    /// What it did so far.
    pub fn stats(&self) -> FloodStats {
        FloodStats {
            opened: self.opened.load(Ordering::Relaxed),
            failed: self.failed.load(Ordering::Relaxed),
        }
    }

    /// Ends the flood (every connection closed) and says what it did.
    pub async fn stop(self) -> FloodStats {
        self.stop.cancel();
        for t in self.tasks {
            let _ = t.await;
        }
        FloodStats {
            opened: self.opened.load(Ordering::Relaxed),
            failed: self.failed.load(Ordering::Relaxed),
        }
    }
}

async fn connect(target: SocketAddr, source: IpAddr) -> Option<TcpStream> {
    let socket = match source {
        IpAddr::V4(_) => TcpSocket::new_v4(),
        IpAddr::V6(_) => TcpSocket::new_v6(),
    }
    .ok()?;
    socket.bind(SocketAddr::new(source, 0)).ok()?;
    tokio::time::timeout(Duration::from_secs(1), socket.connect(target))
        .await
        .ok()?
        .ok()
}

/// Holds `count` connections open, replacing each one closed, until `stop`.
async fn hold(
    target: SocketAddr,
    source: IpAddr,
    count: usize,
    hello: bool,
    stop: CancellationToken,
    opened: Arc<AtomicU64>,
    failed: Arc<AtomicU64>,
) {
    let mut held: VecDeque<TcpStream> = VecDeque::with_capacity(count);
    let mut since_sweep = 0usize;
    while !stop.is_cancelled() {
        if held.len() < count {
            match connect(target, source).await {
                Some(mut s) => {
                    if hello {
                        let _ = s.write_all(&STALLED_HELLO).await;
                    }
                    opened.fetch_add(1, Ordering::Relaxed);
                    held.push_back(s);
                }
                None => {
                    failed.fetch_add(1, Ordering::Relaxed);
                    tokio::time::sleep(Duration::from_millis(5)).await;
                }
            }
            since_sweep += 1;
        } else {
            tokio::select! {
                _ = stop.cancelled() => break,
                _ = tokio::time::sleep(Duration::from_millis(20)) => {}
            }
            since_sweep = usize::MAX;
        }
        // drop the connections the listener closed, so that they are opened again
        if since_sweep >= 64 {
            let mut probe = [0u8; 64];
            held.retain(|s| match s.try_read(&mut probe) {
                Ok(0) => false,
                Ok(_) => true,
                Err(e) => e.kind() == std::io::ErrorKind::WouldBlock,
            });
            since_sweep = 0;
            tokio::task::yield_now().await;
        }
    }
}
