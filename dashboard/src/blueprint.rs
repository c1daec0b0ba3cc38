//! The default layout, sent from Rust with the recording so that every sink (spawned viewer,
//! served web viewer, `.rrd` file) opens on the same dashboard:
//!
//! ```text
//! ┌──────────────────────────── network MSD (dB) ────────────────────────────┐
//! ├───────────────────────────── node MSD (dB) ──────────────────────────────┤
//! ├──── estimates ─────┬── payload bits / node-iteration ──┬─ drops, resyncs ─┤
//! ├───────── topology (graph) ───────────┬─────── events, exclusions ─────────┤
//! └──────────────────────────────────────┴───────────────────────────────────┘
//! ```
//!
//! Rerun's entity filters have no mid-path wildcard, so the per-node views list `nodes/<k>/…`
//! for every node of the scenario.
//!
//! From [`LARGE_NETWORK`] nodes on, one line per node reads as none (100 overlapping MSD
//! lines, 600 estimate lines): the node MSD view shows the spread instead (10th percentile,
//! median, 90th percentile, worst: `network/msd_spread/*`), the estimates view the network's
//! mean estimate, and the events view names the worst few nodes (`network/worst`). Every
//! node's own series are still logged: select one in the entity tree, or hover a node of the
//! topology, which stays coloured by MSD.

use rerun::blueprint::{
    Blueprint, ContainerLike, GraphView, Horizontal, TextLogView, TimeSeriesView, Vertical,
};

use crate::entities::{self, LARGE_NETWORK};

fn include(path: &str) -> String {
    format!("+ /{path}")
}

fn per_node(nodes: usize, path: impl Fn(usize) -> String) -> Vec<String> {
    (1..=nodes).map(|k| include(&path(k))).collect()
}

/// The dashboard layout for a network of `nodes` nodes.
pub fn default_blueprint(nodes: usize) -> Blueprint {
    let network =
        TimeSeriesView::new("network MSD (dB)").with_contents([include(entities::NETWORK_MSD_DB)]);
    let large = nodes >= LARGE_NETWORK;
    let node_msd = if large {
        TimeSeriesView::new(format!(
            "node MSD (dB) of {nodes} nodes: 10th percentile, median, 90th percentile, worst"
        ))
        .with_contents([include("network/msd_spread/**")])
    } else {
        TimeSeriesView::new("node MSD (dB)").with_contents(per_node(nodes, entities::node_msd_db))
    };
    let estimates = if large {
        TimeSeriesView::new("estimates: mean of w_k over the nodes")
            .with_contents([include(entities::NETWORK_ESTIMATE_MEAN)])
    } else {
        TimeSeriesView::new("estimates w_k").with_contents(per_node(nodes, entities::node_estimate))
    };
    let bits = TimeSeriesView::new("payload bits / node-iteration")
        .with_contents(per_node(nodes, entities::node_payload_bits));
    let mut faults = per_node(nodes, entities::node_updates_dropped);
    faults.extend(per_node(nodes, entities::node_updates_rejected));
    faults.extend(per_node(nodes, entities::node_resyncs));
    faults.push(include("diagnostics/**"));
    let faults =
        TimeSeriesView::new("drops, rejections, resyncs, decimation").with_contents(faults);
    let topology = GraphView::new("topology").with_contents([include(entities::NETWORK_TOPOLOGY)]);
    // configuration and node events, and which neighbours each node leaves out
    let mut events = vec![include("events/**"), include(entities::NETWORK_WORST)];
    events.extend(per_node(nodes, entities::node_excluded));
    let events = TextLogView::new("events, exclusions").with_contents(events);
    let rows: [ContainerLike; 4] = [
        network.into(),
        node_msd.into(),
        Horizontal::new([estimates.into(), bits.into(), faults.into()]).into(),
        Horizontal::new([topology.into(), events.into()]).into(),
    ];
    Blueprint::new(Vertical::new(rows).with_row_shares([3.0, 3.0, 3.0, 3.0])).with_auto_views(false)
}
