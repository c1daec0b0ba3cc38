//! The HTTP server of the control API: bounded connections, slow clients shed, optional TLS.
//!
//! `axum::serve` accepts every connection and keeps it as long as the client likes. On a LAN
//! that is a denial of service for the price of a `connect()`: 20 000 idle TCP connections (no
//! bytes, no token) exhausted the process's file descriptors, which it shares with the zenoh
//! listener, so `/healthz` stopped answering and new zenoh sessions were refused. So this
//! server, built from the same pieces (hyper's HTTP/1 connection, `hyper-util`'s adapter of the
//! axum router), adds:
//!
//! - **a bound on connections** ([`ServeOptions::max_connections`]). A connection that has not
//!   yet sent a complete request is *idle*; when the bound is reached, a new connection evicts
//!   an idle one, and when every connection is busy with a request the new one is closed at
//!   once. Memory and descriptors stay bounded whatever arrives.
//! - **a share per source address** ([`ServeOptions::max_per_source`]). One address holds at
//!   most this many connections: its next one evicts *its own* oldest idle connection. When
//!   the whole table is full, the connection evicted is the oldest idle one of the address
//!   holding the most. So a flood from one host, idle or re-opened as fast as it can, only
//!   ever evicts its own connections, and a request from another host is never the one cut
//!   off before it is read (before this, the oldest idle connection of anyone was evicted:
//!   under a churning flood of 2 000 connections, 2 to 6 of 12 well-formed requests from
//!   another host lost that race).
//! - **a deadline for the request head** ([`ServeOptions::header_timeout`]), and for the TLS
//!   handshake: a client that trickles bytes (slowloris) is closed.
//! - **TLS** (rustls, ring) when [`ServeOptions::tls`] is set: the deployment's certificate.
//! - **graceful shutdown**: on `shutdown`, no new connection; the ones in flight finish their
//!   request (each bounded by the router's request timeout) and close.

use std::collections::{HashMap, VecDeque};
use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::Router;
use axum::extract::Request;
use hyper::body::Incoming;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::service::TowerToHyperService;
use tokio::net::{TcpListener, TcpStream};
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;
use tower::ServiceExt;

/// How the server bounds what clients can hold.
#[derive(Clone)]
pub struct ServeOptions {
    /// Connections held at once (idle ones are evicted beyond it, module docs).
    pub max_connections: usize,
    /// Connections one source address may hold at once (module docs); 0: a quarter of
    /// `max_connections`.
    pub max_per_source: usize,
    /// A connection must deliver a complete request head (and finish its TLS handshake)
    /// within this.
    pub header_timeout: Duration,
    /// Serve HTTPS with this configuration.
    pub tls: Option<Arc<tokio_rustls::rustls::ServerConfig>>,
}

impl std::fmt::Debug for ServeOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ServeOptions")
            .field("max_connections", &self.max_connections)
            .field("max_per_source", &self.max_per_source)
            .field("header_timeout", &self.header_timeout)
            .field("tls", &self.tls.is_some())
            .finish()
    }
}

impl Default for ServeOptions {
    fn default() -> Self {
        Self {
            max_connections: 256,
            max_per_source: 0,
            header_timeout: Duration::from_secs(5),
            tls: None,
        }
    }
}

/// What the server counted, for tests and logs.
#[derive(Debug, Default)]
pub struct ServeStats {
    pub accepted: AtomicU64,
    /// Idle connections closed to make room.
    pub evicted: AtomicU64,
    /// New connections closed because every slot was busy with a request.
    pub refused: AtomicU64,
    /// Connections held right now.
    pub open: AtomicU64,
}

/// One held connection: where from, whether it is still idle, and how to close it.
struct Held {
    id: u64,
    source: IpAddr,
    idle: Arc<AtomicBool>,
    close: CancellationToken,
}

/// The held connections, oldest first, and how many each source holds.
#[derive(Default)]
struct Table {
    held: VecDeque<Held>,
    by_source: HashMap<IpAddr, usize>,
    next_id: u64,
}

impl Table {
    /// Makes room for one more connection from `source` under `max` in all and `per_source`
    /// for one address (module docs): `false` when there is none to make.
    fn make_room(
        &mut self,
        source: IpAddr,
        max: usize,
        per_source: usize,
        stats: &ServeStats,
    ) -> bool {
        let held = self.by_source.get(&source).copied().unwrap_or(0);
        let victim = if held >= per_source {
            // its own oldest idle connection, or none
            self.oldest_idle_of(source)
        } else if self.held.len() >= max {
            // the oldest idle connection of the address that holds the most
            let mut holders: Vec<(IpAddr, usize)> =
                self.by_source.iter().map(|(a, n)| (*a, *n)).collect();
            holders.sort_by_key(|h| std::cmp::Reverse(h.1));
            holders
                .iter()
                .find_map(|(address, _)| self.oldest_idle_of(*address))
        } else {
            return true;
        };
        match victim {
            Some(i) => {
                if let Some(h) = self.held.remove(i) {
                    self.forget(h.source);
                    h.close.cancel();
                    stats.evicted.fetch_add(1, Ordering::Relaxed);
                }
                true
            }
            None => false,
        }
    }

    fn oldest_idle_of(&self, source: IpAddr) -> Option<usize> {
        self.held
            .iter()
            .position(|h| h.source == source && h.idle.load(Ordering::Acquire))
    }

    fn insert(&mut self, held: Held) {
        *self.by_source.entry(held.source).or_insert(0) += 1;
        self.held.push_back(held);
    }

    fn forget(&mut self, source: IpAddr) {
        if let Some(n) = self.by_source.get_mut(&source) {
            *n = n.saturating_sub(1);
            if *n == 0 {
                self.by_source.remove(&source);
            }
        }
    }

    fn remove(&mut self, id: u64) {
        if let Some(i) = self.held.iter().position(|h| h.id == id)
            && let Some(h) = self.held.remove(i)
        {
            self.forget(h.source);
        }
    }
}

/// Serves `app` on `listener` until `shutdown` (module docs); the counters in `stats`.
pub async fn serve_bounded(
    listener: TcpListener,
    app: Router,
    options: ServeOptions,
    stats: Arc<ServeStats>,
    shutdown: CancellationToken,
) -> std::io::Result<()> {
    let table = Arc::new(Mutex::new(Table::default()));
    let tracker = TaskTracker::new();
    let acceptor = options.tls.clone().map(tokio_rustls::TlsAcceptor::from);
    let max = options.max_connections.max(1);
    let per_source = match options.max_per_source {
        0 => (max / 4).max(1),
        n => n.min(max),
    };
    loop {
        let accepted = tokio::select! {
            _ = shutdown.cancelled() => break,
            a = listener.accept() => a,
        };
        let (stream, peer) = match accepted {
            Ok(a) => a,
            Err(e) => {
                // out of descriptors (EMFILE) or a connection reset before accept: wait a
                // little instead of spinning, and go on
                tracing::warn!("accepting a connection failed: {e}");
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        stats.accepted.fetch_add(1, Ordering::Relaxed);
        let (id, idle, close) = {
            let mut t = table.lock().unwrap_or_else(|e| e.into_inner());
            if !t.make_room(peer.ip(), max, per_source, &stats) {
                stats.refused.fetch_add(1, Ordering::Relaxed);
                drop(stream);
                continue;
            }
            let id = t.next_id;
            t.next_id += 1;
            let idle = Arc::new(AtomicBool::new(true));
            let close = shutdown.child_token();
            t.insert(Held {
                id,
                source: peer.ip(),
                idle: idle.clone(),
                close: close.clone(),
            });
            (id, idle, close)
        };
        stats.open.fetch_add(1, Ordering::Relaxed);
        let (app, acceptor, table, stats) =
            (app.clone(), acceptor.clone(), table.clone(), stats.clone());
        let header_timeout = options.header_timeout;
        tracker.spawn(async move {
            connection(stream, peer, app, acceptor, header_timeout, idle, close).await;
            table.lock().unwrap_or_else(|e| e.into_inner()).remove(id);
            stats.open.fetch_sub(1, Ordering::Relaxed);
        });
    }
    drop(listener);
    tracker.close();
    tracker.wait().await;
    Ok(())
}

/// One connection: the TLS handshake (bounded), then HTTP/1 until the client is done, the
/// connection is evicted, or shutdown (graceful: the request in flight finishes).
async fn connection(
    stream: TcpStream,
    peer: SocketAddr,
    app: Router,
    acceptor: Option<tokio_rustls::TlsAcceptor>,
    header_timeout: Duration,
    idle: Arc<AtomicBool>,
    close: CancellationToken,
) {
    let _ = stream.set_nodelay(true);
    // a request marks the connection busy (not evicted for a new one) until its response is
    // ready; between requests a kept-alive connection is idle again
    let service = {
        let (busy, done) = (idle.clone(), idle.clone());
        app.map_request(move |request: Request<Incoming>| {
            busy.store(false, Ordering::Release);
            request.map(axum::body::Body::new)
        })
        .map_response(move |response| {
            done.store(true, Ordering::Release);
            response
        })
    };
    let service = TowerToHyperService::new(service);
    let mut http = hyper::server::conn::http1::Builder::new();
    http.timer(TokioTimer::new())
        .header_read_timeout(header_timeout)
        .keep_alive(true);
    match acceptor {
        None => serve_io(http, TokioIo::new(stream), service, &close).await,
        Some(acceptor) => {
            let handshake = tokio::select! {
                _ = close.cancelled() => return,
                h = tokio::time::timeout(header_timeout, acceptor.accept(stream)) => h,
            };
            match handshake {
                Ok(Ok(tls)) => serve_io(http, TokioIo::new(tls), service, &close).await,
                Ok(Err(e)) => tracing::debug!(%peer, "TLS handshake failed: {e}"),
                Err(_) => tracing::debug!(%peer, "TLS handshake timed out"),
            }
        }
    }
}

async fn serve_io<I, S>(
    http: hyper::server::conn::http1::Builder,
    io: TokioIo<I>,
    service: S,
    close: &CancellationToken,
) where
    I: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send + 'static,
    S: hyper::service::Service<Request<Incoming>, Response = axum::response::Response>
        + Send
        + 'static,
    S::Future: Send + 'static,
    S::Error: std::error::Error + Send + Sync + 'static,
{
    let conn = http.serve_connection(io, service);
    tokio::pin!(conn);
    tokio::select! {
        r = conn.as_mut() => {
            if let Err(e) = r {
                tracing::debug!("connection ended: {e}");
            }
        }
        _ = close.cancelled() => {
            conn.as_mut().graceful_shutdown();
            let _ = conn.await;
        }
    }
}

/// The TLS configuration of a server presenting the certificate chain `cert` (PEM) with the
/// private key `key` (PEM): rustls with the ring provider, TLS 1.2 and 1.3, no client
/// certificates (the API authenticates callers by bearer token).
pub fn server_tls(
    cert: &std::path::Path,
    key: &std::path::Path,
) -> Result<Arc<tokio_rustls::rustls::ServerConfig>, String> {
    use tokio_rustls::rustls;
    use tokio_rustls::rustls::pki_types::pem::PemObject;
    use tokio_rustls::rustls::pki_types::{CertificateDer, PrivateKeyDer};
    let chain: Vec<CertificateDer<'static>> = CertificateDer::pem_file_iter(cert)
        .and_then(|certs| certs.collect())
        .map_err(|e| format!("{}: {e}", cert.display()))?;
    if chain.is_empty() {
        return Err(format!("{}: no certificate", cert.display()));
    }
    let private =
        PrivateKeyDer::from_pem_file(key).map_err(|e| format!("{}: {e}", key.display()))?;
    // ring: the provider zenoh's TLS links use too (one provider, no C build of aws-lc)
    #[allow(deprecated)]
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let config = rustls::ServerConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .map_err(|e| e.to_string())?
        .with_no_client_auth()
        .with_single_cert(chain, private)
        .map_err(|e| format!("{} and {}: {e}", cert.display(), key.display()))?;
    Ok(Arc::new(config))
}
