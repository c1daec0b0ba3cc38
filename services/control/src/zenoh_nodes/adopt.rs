//! [`adopt_running`]: the configuration the live nodes run, asked of each node when the service
//! starts without a state file, so that it does not take the network back to version 0.

use std::sync::Arc;
use std::time::Duration;

use diffusion_estimator::Scenario;
use diffusion_proto::Keys;
use zenoh::Session;

use crate::config::Versioned;
use crate::validate::ValidConfig;

/// How long a starting service waits for the nodes to say which configuration they run.
const ADOPT_TIMEOUT: Duration = Duration::from_secs(2);

/// The configuration the live nodes run, asked of each node on `node/<k>/config` (it serves the
/// `NetworkConfig` it switched to; none under version 0): the one most of the answering nodes
/// run, byte for byte (the newer on a tie), so that one node answering with a lie cannot
/// take the numbering over; checked like a PATCH. `None` when no node runs anything but
/// version 0 (or nothing answers, or nothing answers validly). A configuration that gives no
/// telemetry rate runs the network file's, `file_telemetry_hz`.
pub async fn adopt_running(
    session: &Session,
    network: &str,
    scenario: &Arc<Scenario>,
    file_telemetry_hz: f64,
) -> Option<Versioned<ValidConfig>> {
    let keys = Keys::new(network);
    // one query per node: the router's ACL lets a query reach node k only on node k's own
    // key, so a wildcard query would reach none of them on a secured deployment
    let mut asks = tokio::task::JoinSet::new();
    for k in 1..=scenario.nodes() {
        let (session, key) = (session.clone(), keys.node_config(k));
        asks.spawn(async move {
            let replies = session.get(&key).timeout(ADOPT_TIMEOUT).await.ok()?;
            while let Ok(reply) = replies.recv_async().await {
                if let Ok(sample) = reply.into_result()
                    && sample.key_expr().as_str() == key
                {
                    return Some((k, sample.payload().to_bytes().into_owned()));
                }
            }
            None
        });
    }
    let mut answers: std::collections::BTreeMap<usize, Vec<u8>> = Default::default();
    while let Some(answer) = asks.join_next().await {
        if let Ok(Some((k, bytes))) = answer {
            answers.insert(k, bytes);
        }
    }
    let answered = answers.len();
    let mut groups: std::collections::HashMap<&[u8], usize> = Default::default();
    for bytes in answers.values() {
        *groups.entry(bytes.as_slice()).or_default() += 1;
    }
    let mut candidates: Vec<(usize, Versioned<ValidConfig>)> = groups
        .into_iter()
        .filter_map(
            |(bytes, count)| match decode_running(bytes, scenario, file_telemetry_hz) {
                Ok(v) => Some((count, v)),
                Err(e) => {
                    tracing::warn!("a node's running configuration is refused: {e}");
                    None
                }
            },
        )
        .collect();
    candidates.sort_by_key(|(count, v)| (*count, v.version));
    let (count, adopted) = candidates.pop()?;
    tracing::info!(
        version = adopted.version,
        scheme = %adopted.config.scheme(),
        nodes = count,
        answered,
        "no state file: adopted the configuration the live nodes run"
    );
    Some(adopted)
}

/// A node's `NetworkConfig` bytes as a version of this service: decoded and checked like a
/// configuration a node receives, the combination rule recovered from the matrix when one
/// rebuilds it exactly, then validated like a PATCH.
fn decode_running(
    bytes: &[u8],
    scenario: &Arc<Scenario>,
    file_telemetry_hz: f64,
) -> Result<Versioned<ValidConfig>, String> {
    let wire = diffusion_proto::WireConfig::decode(bytes).map_err(|e| e.to_string())?;
    let params = wire.params(&scenario.topology).map_err(|e| e.to_string())?;
    let config = crate::config::NetworkConfig {
        scheme: params.kind(),
        mu: params.mu().to_vec(),
        sigma: params.sigma().to_vec(),
        projection_std: params.projection_std(),
        combination: crate::config::Combination::infer(params.weights(), &scenario.topology),
        // a node that runs the file's rate got no rate from a control service
        telemetry_hz: wire.telemetry_hz.unwrap_or(file_telemetry_hz),
        resilience: params.resilience(),
        revoked: wire.revoked.iter().cloned().collect(),
    };
    let valid = crate::validate::validate(config, scenario).map_err(|e| e.to_string())?;
    Ok(Versioned {
        version: params.version(),
        config: valid,
    })
}
