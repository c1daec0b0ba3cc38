//! `GET /metrics`: the Prometheus text exposition format (version 0.0.4), written by hand.
//!
//! A handful of gauges and counters per node does not justify a metrics registry: the values
//! already live in [`NodeLive`], so each scrape renders them directly (nodes sorted by id).

use std::fmt::Write;
use std::time::{SystemTime, UNIX_EPOCH};

use crate::nodes::NodeLive;
use crate::options::{CertificateExpiry, RouterLinkHealth};

/// Seconds since the Unix epoch (negative before it).
fn unix_secs(t: SystemTime) -> i64 {
    match t.duration_since(UNIX_EPOCH) {
        Ok(d) => i64::try_from(d.as_secs()).unwrap_or(i64::MAX),
        Err(e) => -i64::try_from(e.duration().as_secs()).unwrap_or(i64::MAX),
    }
}

/// The content type of the exposition format.
pub const CONTENT_TYPE: &str = "text/plain; version=0.0.4; charset=utf-8";

/// Renders the metrics of configuration `version`, the nodes' live state and, for a client
/// of the routers, its link.
pub fn render(
    version: u64,
    nodes: usize,
    live: &[NodeLive],
    link: Option<&RouterLinkHealth>,
    own: Option<&CertificateExpiry>,
) -> String {
    let mut live: Vec<&NodeLive> = live.iter().collect();
    live.sort_by_key(|n| n.id);
    let mut out = String::new();
    let now = unix_secs(SystemTime::now());
    let expiries: Vec<(String, i64)> = own
        .map(|c| (c.identity.clone(), unix_secs(c.not_after)))
        .into_iter()
        .chain(live.iter().filter_map(|n| {
            let at = i64::try_from(n.certificate_expires_unix?).ok()?;
            Some((format!("node-{}", n.id), at))
        }))
        .collect();
    if !expiries.is_empty() {
        family(
            &mut out,
            "diffusion_identity_expiry_seconds",
            "gauge",
            "Seconds until the identity's certificate expires (negative: expired), this service's and each node's as it reports it; renew within 30 days of 0.",
        );
        for (identity, at) in &expiries {
            out.push_str(&format!(
                "diffusion_identity_expiry_seconds{{identity=\"{identity}\"}} {}\n",
                at.saturating_sub(now)
            ));
        }
    }
    if let Some(link) = link {
        family(
            &mut out,
            "diffusion_control_router_linked",
            "gauge",
            "1 while the control service has a zenoh router link.",
        );
        let up = if link.linked { 1.0 } else { 0.0 };
        sample(&mut out, "diffusion_control_router_linked", None, up);
        family(
            &mut out,
            "diffusion_control_router_link_losses_total",
            "counter",
            "Zenoh router links the control service lost (each was retried).",
        );
        let losses = link.losses as f64;
        sample(
            &mut out,
            "diffusion_control_router_link_losses_total",
            None,
            losses,
        );
    }
    family(
        &mut out,
        "diffusion_config_version",
        "gauge",
        "Configuration version held by the control service.",
    );
    sample(&mut out, "diffusion_config_version", None, version as f64);
    family(
        &mut out,
        "diffusion_nodes",
        "gauge",
        "Number of nodes in the network.",
    );
    sample(&mut out, "diffusion_nodes", None, nodes as f64);
    type Field = fn(&NodeLive) -> Option<f64>;
    let per_node: [(&str, &str, &str, Field); 16] = [
        ("diffusion_node_up", "gauge", "1 if the node is up.", |n| {
            Some(if n.alive { 1.0 } else { 0.0 })
        }),
        (
            "diffusion_node_config_version",
            "gauge",
            "Configuration version the node runs.",
            |n| Some(n.config_version as f64),
        ),
        (
            "diffusion_node_seq",
            "gauge",
            "Latest iteration of the node.",
            |n| Some(n.seq as f64),
        ),
        (
            "diffusion_node_msd",
            "gauge",
            "Squared deviation ||w_o - w_k||^2 reported by the node.",
            |n| n.msd,
        ),
        (
            "diffusion_node_payload_bits_sent_total",
            "counter",
            "Information bits sent.",
            |n| Some(n.payload_bits_sent as f64),
        ),
        (
            "diffusion_node_encoded_bytes_sent_total",
            "counter",
            "Update message bytes published (keyframes included).",
            |n| Some(n.encoded_bytes_sent as f64),
        ),
        (
            "diffusion_node_published_bytes_total",
            "counter",
            "Message payload bytes published: updates, keyframes, telemetry, acks.",
            |n| Some(n.published_bytes as f64),
        ),
        (
            "diffusion_node_published_bytes_per_iteration",
            "gauge",
            "Message payload bytes published per iteration of the node, in total.",
            |n| n.published_bytes_per_iteration,
        ),
        (
            "diffusion_node_exclusions_total",
            "counter",
            "Neighbours the node's resilient combination left out, summed over its iterations.",
            |n| Some(n.exclusions as f64),
        ),
        (
            "diffusion_node_excluded",
            "gauge",
            "Neighbours the node's last combination left out.",
            |n| Some(n.excluded.len() as f64),
        ),
        (
            "diffusion_node_updates_sent_total",
            "counter",
            "Update messages published.",
            |n| Some(n.updates_sent as f64),
        ),
        (
            "diffusion_node_updates_received_total",
            "counter",
            "Neighbour updates received.",
            |n| Some(n.updates_received as f64),
        ),
        (
            "diffusion_node_updates_dropped_total",
            "counter",
            "Neighbour updates dropped (lost, late or over the queue bound).",
            |n| Some(n.updates_dropped as f64),
        ),
        (
            "diffusion_node_updates_rejected_total",
            "counter",
            "Neighbour updates refused by the decoder.",
            |n| Some(n.updates_rejected as f64),
        ),
        (
            "diffusion_node_resyncs_total",
            "counter",
            "Replica resyncs from a neighbour's state.",
            |n| Some(n.resyncs as f64),
        ),
        (
            "diffusion_node_last_seen_seconds",
            "gauge",
            "Seconds since the node was last heard of.",
            |n| Some(n.last_seen_secs),
        ),
    ];
    for (name, kind, help, value) in per_node {
        family(&mut out, name, kind, help);
        for node in &live {
            if let Some(v) = value(node) {
                sample(&mut out, name, Some(node.id), v);
            }
        }
    }
    out
}

fn family(out: &mut String, name: &str, kind: &str, help: &str) {
    let _ = writeln!(out, "# HELP {name} {help}");
    let _ = writeln!(out, "# TYPE {name} {kind}");
}

fn sample(out: &mut String, name: &str, node: Option<usize>, value: f64) {
    let value = if value.is_nan() {
        "NaN".to_string()
    } else if value.is_infinite() {
        if value > 0.0 { "+Inf" } else { "-Inf" }.to_string()
    } else {
        value.to_string()
    };
    match node {
        Some(id) => {
            let _ = writeln!(out, "{name}{{node=\"{id}\"}} {value}");
        }
        None => {
            let _ = writeln!(out, "{name} {value}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exposition() {
        let mut a = NodeLive::new(2);
        a.msd = Some(f64::NAN);
        a.payload_bits_sent = 384;
        let b = NodeLive::new(1);
        let text = render(3, 2, &[a, b], None, None);
        assert!(
            !text.contains("router"),
            "a peer has no router link to report"
        );
        assert!(text.contains("diffusion_config_version 3\n"));
        assert!(text.contains("diffusion_node_msd{node=\"2\"} NaN\n"));
        assert!(!text.contains("diffusion_node_msd{node=\"1\"}"));
        assert!(text.contains("diffusion_node_payload_bits_sent_total{node=\"2\"} 384\n"));
        let first = text.find("diffusion_node_up{node=\"1\"}").unwrap();
        let second = text.find("diffusion_node_up{node=\"2\"}").unwrap();
        assert!(first < second);
        for line in text.lines() {
            assert!(
                line.starts_with('#') || line.split(' ').count() == 2,
                "{line}"
            );
        }
    }

    #[test]
    fn a_client_reports_its_router_link() {
        let lost = RouterLinkHealth {
            linked: false,
            losses: 2,
            problem: Some("no zenoh router link".into()),
        };
        let text = render(1, 0, &[], Some(&lost), None);
        assert!(
            text.contains("diffusion_control_router_linked 0\n"),
            "{text}"
        );
        assert!(
            text.contains("diffusion_control_router_link_losses_total 2\n"),
            "{text}"
        );
    }
}
