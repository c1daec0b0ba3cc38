//! Revoked nodes: which nodes an operator has shut out of the network, and whether the network
//! that is left still cooperates.
//!
//! Why a rule of its own: revoking a node removes it from every neighbour's combination for
//! good (its updates, state and telemetry are dropped), which is the same for the estimate as
//! a neighbour that never comes back. A set that takes every neighbour of some honest node
//! leaves that node estimating alone: that is refused, wherever a configuration is checked
//! (the control API and every node), with the node and its neighbours named. A node left with
//! a single honest neighbour still cooperates; the resilient combination may then leave that
//! one out too when it scores clearly worse than the node's own estimate, which is the
//! non-cooperative estimate and never a wrong one.

use thiserror::Error;

use crate::topology::Topology;

/// Why a revoked set was refused (node ids 1-based, as users see them).
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum RevocationError {
    #[error("node {0} is not a node of this network")]
    UnknownNode(usize),
    #[error(
        "revoking {revoked:?} leaves node {node} with no neighbour to cooperate with (its neighbours are {neighbours:?}): revoke fewer, or revoke node {node} too"
    )]
    Isolated {
        node: usize,
        neighbours: Vec<usize>,
        revoked: Vec<usize>,
    },
}

/// Checks a revoked set (0-based node indices) against the graph: every node it does not
/// revoke keeps at least one neighbour it does not revoke. A graph of one node has nothing to
/// cooperate with either way and only refuses unknown nodes.
pub fn check(topology: &Topology, revoked: &[usize]) -> Result<(), RevocationError> {
    let n = topology.len();
    if let Some(&k) = revoked.iter().find(|&&k| k >= n) {
        return Err(RevocationError::UnknownNode(k + 1));
    }
    let is_revoked = |k: usize| revoked.contains(&k);
    for node in (0..n).filter(|&k| !is_revoked(k)) {
        let neighbours = topology.neighbours(node);
        if !neighbours.is_empty() && neighbours.iter().all(|&j| is_revoked(j)) {
            let mut ids: Vec<usize> = revoked.iter().map(|k| k + 1).collect();
            ids.sort_unstable();
            ids.dedup();
            return Err(RevocationError::Isolated {
                node: node + 1,
                neighbours: neighbours.iter().map(|j| j + 1).collect(),
                revoked: ids,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_set_that_isolates_an_honest_node_is_refused() {
        let t = Topology::paper();
        // node 3 (index 2): nodes 1, 2 and 5 keep other neighbours
        assert_eq!(check(&t, &[2]), Ok(()));
        assert_eq!(check(&t, &[]), Ok(()));
        // nodes 2 and 3 are all of node 1's neighbours
        assert_eq!(
            check(&t, &[1, 2]),
            Err(RevocationError::Isolated {
                node: 1,
                neighbours: vec![2, 3],
                revoked: vec![2, 3],
            })
        );
        // ... unless node 1 is revoked as well
        assert_eq!(check(&t, &[0, 1, 2]), Ok(()));
        assert_eq!(check(&t, &[7]), Err(RevocationError::UnknownNode(8)));
        let e = check(&t, &[2, 1]).unwrap_err().to_string();
        assert!(e.contains("node 1") && e.contains("[2, 3]"), "{e}");
    }
}
