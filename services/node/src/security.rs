//! A zenoh configuration made secure for one identity: mutual TLS with its certificate, TLS
//! only, and (for the router) the access-control list generated from the network file.
//!
//! Why clients of a router and not a peer mesh: zenoh enforces `access_control` on each link
//! of the process that holds it, here the router's. Two peers linked to each other exchange
//! messages over a link no ACL sees, so a node could publish another's updates to its peers
//! unchecked. With every service a client of the router, every message crosses a link the
//! router checks against the certificate's common name.
//!
//! Zenoh retries or fails without saying why when a certificate is wrong (the reason is only
//! in a TLS warning of the other side), so a service checks its own files first and says in
//! one line what is wrong, and a client checks after opening that it has a router.

use std::path::Path;
use std::time::{Duration, SystemTime};

use diffusion_security::{
    Identity, Role, RouterName, check_identity, tls_files, zenoh_tls_inserts,
};

use crate::config::{ConfigFileError, ZenohSection};

fn insert(config: &mut zenoh::Config, key: &str, value: &str) -> Result<(), ConfigFileError> {
    config
        .insert_json5(key, value)
        .map_err(|e| ConfigFileError::Zenoh(format!("{key}: {e}")))
}

fn refuse(message: String) -> ConfigFileError {
    ConfigFileError::Security(message)
}

/// What a router's ACL covers: the network's prefix, its nodes and its routers.
#[derive(Debug, Clone, Copy)]
pub struct Deployment<'a> {
    pub network: &'a str,
    pub nodes: usize,
    /// The named routers (`router-<name>`); empty: the one unnamed `router`.
    pub routers: &'a [RouterName],
}

/// Makes `config` (built from `section`) the secured configuration of `who` with the
/// certificates in `dir` (module docs); `deployment` shapes the router's ACL.
pub fn secure(
    config: &mut zenoh::Config,
    section: &ZenohSection,
    dir: &Path,
    who: &Identity,
    deployment: Deployment<'_>,
) -> Result<(), ConfigFileError> {
    let files = tls_files(dir, who);
    check_identity(&files, who, SystemTime::now()).map_err(|e| refuse(e.to_string()))?;
    let router = who.is_router();
    let mode = if router { "router" } else { "client" };
    if let Some(m) = &section.mode
        && m != mode
    {
        return Err(refuse(format!(
            "zenoh.mode = \"{m}\" with [security]: {who} must be a {mode} (the router's ACL is enforced per link; peers linked to each other would bypass it)"
        )));
    }
    if let Some(e) = section
        .listen
        .iter()
        .chain(&section.connect)
        .find(|e| !e.starts_with("tls/"))
    {
        return Err(refuse(format!(
            "endpoint `{e}` with [security]: only tls/ endpoints carry the certificates"
        )));
    }
    if !router && section.connect.is_empty() && section.config_file.is_none() {
        return Err(refuse(format!(
            "{who} has no router to connect to: set [zenoh] connect = [\"tls/<router>:7447\"]"
        )));
    }
    insert(config, "mode", &format!("\"{mode}\""))?;
    // a lost link (a client's to its router, a router's to another) is retried at most 2 s
    // apart (crate::router_link)
    for (key, value) in crate::router_link::retry_settings() {
        insert(config, key, &value)?;
    }
    let role = if router { Role::Router } else { Role::Client };
    for (key, value) in zenoh_tls_inserts(&files, role) {
        insert(config, &key, &value)?;
    }
    if router {
        // zenoh's own bounds on sessions being opened (after the TLS handshake, which the
        // patched link bounds per source: vendor/README.md)
        for (key, value) in [
            ("transport/unicast/accept_timeout", "5000"),
            ("transport/unicast/accept_pending", "100"),
        ] {
            insert(config, key, value)?;
        }
        let acl = diffusion_security::access_control(
            deployment.network,
            deployment.nodes,
            deployment.routers,
        )
        .to_string();
        insert(config, "access_control", &acl)?;
    }
    Ok(())
}

/// How long a TLS listener of a router gives a connection to finish its handshake: a flood of
/// stalled handshakes holds a source's slots (at most 16 each, vendor/README.md) this long.
pub const TLS_HANDSHAKE_TIMEOUT_MS: u64 = 3000;

/// `endpoint` with the listener's TLS handshake bound ([`TLS_HANDSHAKE_TIMEOUT_MS`]) unless it
/// sets one itself (zenoh's endpoint configuration, after `#`).
pub fn bounded_listen_endpoint(endpoint: &str) -> String {
    if !endpoint.starts_with("tls/") || endpoint.contains("tls_handshake_timeout_ms") {
        return endpoint.to_string();
    }
    let sep = if endpoint.contains('#') { ";" } else { "#" };
    format!("{endpoint}{sep}tls_handshake_timeout_ms={TLS_HANDSHAKE_TIMEOUT_MS}")
}

/// The whole zenoh configuration of `who` on one machine or LAN without scouting: the router
/// listening on `listen`, or a client connecting to `connect`, made secure by [`secure`]
/// (what the in-process harness and the benchmarks open, as the services do).
pub fn secured_config(
    dir: &Path,
    who: &Identity,
    deployment: Deployment<'_>,
    listen: &[String],
    connect: &[String],
) -> Result<zenoh::Config, ConfigFileError> {
    let router = who.is_router();
    let section = ZenohSection {
        mode: Some(if router { "router" } else { "client" }.into()),
        listen: listen.iter().map(|e| bounded_listen_endpoint(e)).collect(),
        connect: connect.to_vec(),
        multicast_scouting: Some(false),
        config_file: None,
    };
    let mut config = section.zenoh_config()?;
    for (key, value) in [
        ("scouting/gossip/enabled", "false"),
        ("open/return_conditions/connect_scouted", "false"),
    ] {
        insert(&mut config, key, value)?;
    }
    secure(&mut config, &section, dir, who, deployment)?;
    Ok(config)
}

/// After opening a client session: waits until it has a router, else says so in one line
/// (`None` when it has one). The router's refusal of a certificate never reaches the client.
pub async fn await_router(session: &zenoh::Session, within: Duration) -> Option<String> {
    let deadline = tokio::time::Instant::now() + within;
    loop {
        if session.info().routers_zid().await.next().is_some() {
            return None;
        }
        if tokio::time::Instant::now() >= deadline {
            return Some(format!(
                "no link to a zenoh router within {} s: is it running, reachable, and does it trust this certificate's CA?",
                within.as_secs()
            ));
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// How long before its certificate expires a service starts warning (and `/metrics` readers
/// should renew).
pub const EXPIRY_WARNING: Duration = Duration::from_secs(30 * 24 * 3600);

/// When `who`'s certificate in `dir` expires (`None` when its files do not check: the
/// service refuses to start then anyway).
pub fn certificate_expiry(dir: &Path, who: &Identity) -> Option<SystemTime> {
    check_identity(&tls_files(dir, who), who, SystemTime::now())
        .ok()
        .map(|info| info.not_after)
}

/// The warning for `who`'s certificate expiring at `not_after`, when that is within
/// [`EXPIRY_WARNING`] of `now`.
pub fn expiry_warning(who: &Identity, not_after: SystemTime, now: SystemTime) -> Option<String> {
    let left = not_after.duration_since(now).unwrap_or(Duration::ZERO);
    (left <= EXPIRY_WARNING).then(|| {
        format!(
            "the certificate of {who} expires in {} days ({}): renew it (diffusion certs renew) and restart this service",
            left.as_secs() / 86_400,
            diffusion_security::format_utc(not_after)
        )
    })
}

/// Warns (at start, then once a day until `cancel`) while `who`'s certificate expires within
/// [`EXPIRY_WARNING`]: a service that runs for months without a restart still says so.
pub async fn watch_expiry(
    who: Identity,
    not_after: SystemTime,
    cancel: tokio_util::sync::CancellationToken,
) {
    loop {
        if let Some(warning) = expiry_warning(&who, not_after, SystemTime::now()) {
            tracing::warn!("{warning}");
        }
        tokio::select! {
            _ = cancel.cancelled() => return,
            _ = tokio::time::sleep(Duration::from_secs(24 * 3600)) => {}
        }
    }
}

#[cfg(test)]
mod expiry_tests {
    use super::*;

    #[test]
    fn a_warning_comes_30_days_before_expiry() {
        let now = SystemTime::UNIX_EPOCH + Duration::from_secs(1_800_000_000);
        let day = Duration::from_secs(86_400);
        assert_eq!(
            expiry_warning(&Identity::Node(3), now + 31 * day, now),
            None
        );
        let w = expiry_warning(&Identity::Node(3), now + 12 * day, now).expect("within 30 days");
        assert!(w.contains("node-3") && w.contains("12 days"), "{w}");
        let w = expiry_warning(&Identity::Control, now - day, now).expect("expired");
        assert!(w.contains("0 days"), "{w}");
    }
}
