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
//!   the oldest idle one (a legitimate client sends its request right after connecting, an
//!   idle flood is what gets evicted), and when every connection is busy with a request the
//!   new one is closed at once. Memory and descriptors stay bounded whatever arrives.
//! - **a deadline for the request head** ([`ServeOptions::header_timeout`]), and for the TLS
//!   handshake: a client that trickles bytes (slowloris) is closed.
//! - **TLS** (rustls, ring) when [`ServeOptions::tls`] is set: the deployment's certificate.
//! - **graceful shutdown**: on `shutdown`, no new connection; the ones in flight finish their
//!   request (each bounded by the router's request timeout) and close.

use std::collections::VecDeque;
use std::net::SocketAddr;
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
            .field("header_timeout", &self.header_timeout)
            .field("tls", &self.tls.is_some())
            .finish()
    }
}

impl Default for ServeOptions {
    fn default() -> Self {
        Self {
            max_connections: 256,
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

/// One held connection: whether it is still idle, and how to close it.
struct Held {
    id: u64,
    idle: Arc<AtomicBool>,
    close: CancellationToken,
}

/// The held connections, oldest first.
#[derive(Default)]
struct Table {
    held: VecDeque<Held>,
    next_id: u64,
}

impl Table {
    /// Makes room for one more connection under `max`: `false` when every one is busy.
    fn make_room(&mut self, max: usize, stats: &ServeStats) -> bool {
        if self.held.len() < max {
            return true;
        }
        match self
            .held
            .iter()
            .position(|h| h.idle.load(Ordering::Acquire))
        {
            Some(i) => {
                if let Some(h) = self.held.remove(i) {
                    h.close.cancel();
                    stats.evicted.fetch_add(1, Ordering::Relaxed);
                }
                true
            }
            None => false,
        }
    }

    fn remove(&mut self, id: u64) {
        if let Some(i) = self.held.iter().position(|h| h.id == id) {
            self.held.remove(i);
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
            if !t.make_room(max, &stats) {
                stats.refused.fetch_add(1, Ordering::Relaxed);
                drop(stream);
                continue;
            }
            let id = t.next_id;
            t.next_id += 1;
            let idle = Arc::new(AtomicBool::new(true));
            let close = shutdown.child_token();
            t.held.push_back(Held {
                id,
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
