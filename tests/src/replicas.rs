//! Whether what a node holds of each neighbour equals that neighbour's own snapshot at the
//! same seq: the node's inspection (through its [`Inspector`], given to it in its [`Hooks`]
//! with the shared [`Faults`]) against the sender's `state` queryable.

use std::sync::Arc;
use std::time::Duration;

use diffusion_node::{Hooks, Inspection};
use diffusion_proto::Snapshot;

use crate::{Faults, Harness, HarnessError, Inspector};

/// What one node of the harness is given as its [`Hooks`]: the faults every node consults,
/// and its own inspector.
#[derive(Debug)]
pub(crate) struct NodeHooks {
    pub faults: Arc<Faults>,
    pub inspector: Arc<Inspector>,
}

impl Hooks for NodeHooks {
    fn drops(&self, from: usize, to: usize, seq: u64) -> bool {
        self.faults.drops(from, to, seq)
    }

    fn is_cut(&self, a: usize, b: usize) -> bool {
        self.faults.is_cut(a, b)
    }

    fn is_frozen(&self, k: usize) -> bool {
        self.faults.is_frozen(k)
    }

    fn inspect(&self, _k: usize, inspect: &dyn Fn() -> Inspection) {
        self.inspector.serve(inspect);
    }
}

/// How a node's replicas compare with their senders' snapshots ([`Harness::check_replicas`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReplicaCheck {
    /// 0-based.
    pub node: usize,
    /// Its iteration when inspected.
    pub iteration: u64,
    /// Replicas compared with the sender's snapshot at the same seq, and found equal.
    pub equal: usize,
    /// Replicas that differ from the sender's snapshot at the same seq: `(neighbour, seq)`.
    /// A replica that is not waiting for a resync must never differ.
    pub mismatches: Vec<(usize, u64)>,
    /// Replicas waiting for a resync (not comparable now).
    pub behind: Vec<usize>,
    /// Neighbours not counted in the combination (gone or silent).
    pub not_live: Vec<usize>,
    /// Replicas whose sender did not serve the snapshot at their seq (none applied yet, or
    /// too old for its history of snapshots, or it is unreachable).
    pub unavailable: Vec<usize>,
}

impl ReplicaCheck {
    /// Every replica was compared and equals its sender's snapshot.
    pub fn agrees(&self) -> bool {
        self.mismatches.is_empty()
            && self.behind.is_empty()
            && self.not_live.is_empty()
            && self.unavailable.is_empty()
    }
}

impl Harness {
    /// Node `k`'s state between two steps of its loop: its replicas of its neighbours.
    pub async fn inspect(&self, k: usize, timeout: Duration) -> Result<Inspection, HarnessError> {
        self.check_index(k)?;
        if !self.is_running(k) || self.is_finished(k) {
            return Err(HarnessError::WrongState {
                index: k,
                state: "not running",
            });
        }
        let rx = self.slots[k].inspector.request();
        match tokio::time::timeout(timeout, rx).await {
            Ok(Ok(inspection)) => Ok(inspection),
            _ => Err(HarnessError::Inspect {
                index: k,
                waited: timeout,
            }),
        }
    }

    /// Compares each of node `k`'s replicas with its sender's snapshot at the seq the replica
    /// applied last, fetched from the sender's `state` queryable (`?seq=s`) by the observer.
    /// The sender keeps its last 64 snapshots, so this works while the receiver is less than
    /// 64 updates behind (otherwise the replica is counted as unavailable).
    pub async fn check_replicas(
        &self,
        k: usize,
        timeout: Duration,
    ) -> Result<ReplicaCheck, HarnessError> {
        let inspection = self.inspect(k, timeout).await?;
        let observer = self.observer.as_ref().ok_or(HarnessError::WrongState {
            index: k,
            state: "stopped",
        })?;
        let mut check = ReplicaCheck {
            node: k,
            iteration: inspection.iteration,
            ..ReplicaCheck::default()
        };
        for r in inspection.replicas {
            if !r.live {
                check.not_live.push(r.neighbour);
                continue;
            }
            if r.behind {
                check.behind.push(r.neighbour);
                continue;
            }
            let snapshot = if r.applied == 0 {
                None
            } else {
                let selector = format!("{}?seq={}", self.keys.state(r.neighbour + 1), r.applied);
                let mut found = None;
                if let Ok(replies) = observer.get(&selector).timeout(timeout).await {
                    while let Ok(reply) = replies.recv_async().await {
                        if let Ok(sample) = reply.into_result()
                            && let Ok(s) = Snapshot::decode(&sample.payload().to_bytes())
                            && s.sender as usize == r.neighbour + 1
                            && s.seq == r.applied
                        {
                            found = Some(s);
                            break;
                        }
                    }
                }
                found
            };
            match snapshot {
                None => check.unavailable.push(r.neighbour),
                Some(s) if s.replica == r.replica => check.equal += 1,
                Some(_) => check.mismatches.push((r.neighbour, r.applied)),
            }
        }
        Ok(check)
    }

    /// Checks the replicas of `nodes` until every one agrees with its sender, or a mismatch
    /// is found, or `timeout`: the last checks either way (see [`ReplicaCheck::agrees`]).
    pub async fn wait_replicas_agree(
        &self,
        nodes: &[usize],
        timeout: Duration,
    ) -> Result<Vec<ReplicaCheck>, HarnessError> {
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            let mut checks = Vec::with_capacity(nodes.len());
            for &k in nodes {
                checks.push(self.check_replicas(k, Duration::from_secs(2)).await?);
            }
            let mismatch = checks.iter().any(|c| !c.mismatches.is_empty());
            if mismatch
                || checks.iter().all(ReplicaCheck::agrees)
                || tokio::time::Instant::now() >= deadline
            {
                return Ok(checks);
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_replica_check_agrees_only_when_everything_was_compared_and_equal() {
        let ok = ReplicaCheck {
            equal: 3,
            ..ReplicaCheck::default()
        };
        assert!(ok.agrees());
        for bad in [
            ReplicaCheck {
                mismatches: vec![(1, 4)],
                ..ok.clone()
            },
            ReplicaCheck {
                behind: vec![1],
                ..ok.clone()
            },
            ReplicaCheck {
                not_live: vec![1],
                ..ok.clone()
            },
            ReplicaCheck {
                unavailable: vec![1],
                ..ok.clone()
            },
        ] {
            assert!(!bad.agrees(), "{bad:?}");
        }
    }
}
