//! The wire form of a version ([`to_proto`]): the `NetworkConfig` published on and served
//! from `config`.

use diffusion_proto::{pb, scheme_to_proto};

use crate::config::Versioned;
use crate::validate::ValidConfig;

/// The wire form of a version, as published on and served from `config`.
pub fn to_proto(config: &Versioned<ValidConfig>) -> pb::NetworkConfig {
    let c = &config.config;
    // the weights on the graph's links only: every node has the graph
    let links = diffusion_proto::LinkWeights::of(c.weights().matrix(), &c.base().topology);
    pb::NetworkConfig {
        version: config.version,
        nodes: u32::try_from(c.nodes()).unwrap_or(u32::MAX),
        scheme: Some(scheme_to_proto(c.scheme())),
        mu: c.mu().to_vec(),
        sigma: c.sigma().to_vec(),
        projection_std: c.projection_std(),
        self_weights: links.self_weights,
        link_weights: links.links,
        symmetric: links.symmetric,
        telemetry_hz: c.telemetry_hz(),
        resilience: c.config().resilience.is_on().then(|| pb::Resilience {
            exclude: u32::try_from(c.config().resilience.exclude).unwrap_or(u32::MAX),
            window: u32::try_from(c.config().resilience.window).unwrap_or(u32::MAX),
        }),
        revoked: c.config().revoked.iter().cloned().collect(),
    }
}
