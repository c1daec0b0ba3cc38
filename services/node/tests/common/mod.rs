//! What the node tests share: zenoh sessions on loopback TCP in a clique (multicast off, free
//! ports retried on collision), closed with a bound.

#![allow(dead_code)] // each test binary uses a part

use std::time::Duration;

/// `n` sessions in a loopback TCP clique, multicast off (ports retried on collision).
pub async fn sessions(n: usize) -> Vec<zenoh::Session> {
    diffusion_node::loopback::clique(n)
        .await
        .expect("a loopback clique")
        .0
}

pub async fn close(sessions: Vec<zenoh::Session>) {
    for s in sessions {
        let _ = tokio::time::timeout(Duration::from_secs(5), s.close()).await;
    }
}
