//! One cancellation tree for the long-running subcommands: Ctrl-C or SIGTERM cancels the root
//! token; every task holds a child of it and stops cleanly.

use tokio_util::sync::CancellationToken;

/// A token cancelled on the first Ctrl-C or SIGTERM.
pub fn on_signal() -> CancellationToken {
    let token = CancellationToken::new();
    let cancel = token.clone();
    tokio::spawn(async move {
        let ctrl_c = tokio::signal::ctrl_c();
        #[cfg(unix)]
        {
            use tokio::signal::unix::{SignalKind, signal};
            match signal(SignalKind::terminate()) {
                Ok(mut term) => {
                    tokio::select! {
                        _ = ctrl_c => {}
                        _ = term.recv() => {}
                    }
                }
                Err(_) => {
                    let _ = ctrl_c.await;
                }
            }
        }
        #[cfg(not(unix))]
        {
            let _ = ctrl_c.await;
        }
        tracing::info!("shutting down");
        cancel.cancel();
    });
    token
}

/// The multi-thread runtime zenoh needs (it panics on the current-thread one).
pub fn runtime() -> std::io::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
}

/// Logs to stderr; `RUST_LOG` overrides the default level (`info` for our crates, `warn` for
/// the others).
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| {
        tracing_subscriber::EnvFilter::new("warn,diffusion=info,diffusion_node=info")
    });
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

/// Closes a zenoh session, bounded: under loss `close()` can block for ~10 s.
pub async fn close(session: zenoh::Session) {
    let _ = tokio::time::timeout(std::time::Duration::from_secs(3), session.close()).await;
}

/// With a certificate: warns at start, then once a day until `shutdown`, while it expires
/// within 30 days ([`diffusion_node::security::watch_expiry`]).
pub fn watch_expiry(
    who: diffusion_security::Identity,
    expires: Option<std::time::SystemTime>,
    shutdown: &CancellationToken,
) {
    if let Some(not_after) = expires {
        tokio::spawn(diffusion_node::security::watch_expiry(
            who,
            not_after,
            shutdown.clone(),
        ));
    }
}
