//! Network graphs: who can talk to whom.
//!
//! A [`Topology`] is an undirected, connected graph without self-loops; it can only be built
//! through constructors that check this, so every other module may rely on it. Node ids are
//! 0-based inside the code and 1-based wherever a user sees them (errors, files, APIs).

use crate::error::ConfigError;
use crate::rng::{Domain, Stream};

/// An undirected connected graph on nodes `0..n`.
#[derive(Debug, Clone, PartialEq)]
pub struct Topology {
    /// Sorted neighbour lists (without the node itself).
    neighbours: Vec<Vec<usize>>,
    /// Node positions in the unit square, when the graph has a geometry (for drawing).
    positions: Option<Vec<[f64; 2]>>,
}

impl Topology {
    /// From an explicit edge list with 1-based node ids. Duplicate edges are merged.
    pub fn from_edges(nodes: usize, edges: &[[usize; 2]]) -> Result<Self, ConfigError> {
        if nodes == 0 {
            return Err(ConfigError::out_of_range("topology nodes", "at least 1", 0));
        }
        let mut neighbours = vec![Vec::new(); nodes];
        for &[a, b] in edges {
            if a == 0 || b == 0 || a > nodes || b > nodes {
                return Err(ConfigError::EdgeOutOfRange { a, b, nodes });
            }
            if a == b {
                return Err(ConfigError::SelfLoop(a));
            }
            neighbours[a - 1].push(b - 1);
            neighbours[b - 1].push(a - 1);
        }
        Self::checked(neighbours, None)
    }

    /// The paper's 7-node network (docs/algorithms.md, "The paper's numerical example"): edges 1–2, 1–3, 2–3, 2–4, 3–5, 4–5, 4–6, 5–7, 6–7.
    pub fn paper() -> Self {
        const EDGES: [[usize; 2]; 9] = [
            [1, 2],
            [1, 3],
            [2, 3],
            [2, 4],
            [3, 5],
            [4, 5],
            [4, 6],
            [5, 7],
            [6, 7],
        ];
        Self::from_edges(7, &EDGES).expect("the paper topology is valid")
    }

    /// A ring of `nodes` nodes (a single edge for 2 nodes, a single node for 1).
    pub fn ring(nodes: usize) -> Result<Self, ConfigError> {
        let edges: Vec<[usize; 2]> = match nodes {
            0 | 1 => Vec::new(),
            2 => vec![[1, 2]],
            n => (1..=n).map(|i| [i, i % n + 1]).collect(),
        };
        Self::from_edges(nodes, &edges)
    }

    /// A `rows x cols` grid, 4-neighbourhood, nodes numbered row by row.
    pub fn grid(rows: usize, cols: usize) -> Result<Self, ConfigError> {
        let id = |r: usize, c: usize| r * cols + c + 1;
        let mut edges = Vec::new();
        for r in 0..rows {
            for c in 0..cols {
                if c + 1 < cols {
                    edges.push([id(r, c), id(r, c + 1)]);
                }
                if r + 1 < rows {
                    edges.push([id(r, c), id(r + 1, c)]);
                }
            }
        }
        let mut t = Self::from_edges(rows * cols, &edges)?;
        let scale = |k: usize, n: usize| {
            if n > 1 {
                k as f64 / (n - 1) as f64
            } else {
                0.5
            }
        };
        t.positions = Some(
            (0..rows * cols)
                .map(|k| [scale(k % cols, cols), scale(k / cols, rows)])
                .collect(),
        );
        Ok(t)
    }

    /// A random geometric graph: `nodes` points uniform in the unit square (drawn from
    /// `seed`, see [`crate::rng`]: domain 4, stream 0, x then y per node), linked when closer
    /// than `radius`. Fails if the draw is disconnected.
    pub fn random_geometric(nodes: usize, radius: f64, seed: u64) -> Result<Self, ConfigError> {
        if !(radius.is_finite() && radius > 0.0) {
            return Err(ConfigError::out_of_range(
                "random-geometric radius",
                "positive",
                radius,
            ));
        }
        if nodes == 0 {
            return Err(ConfigError::out_of_range("topology nodes", "at least 1", 0));
        }
        let mut stream = Stream::new(seed, Domain::Topology, 0);
        let pos: Vec<[f64; 2]> = (0..nodes)
            .map(|_| [stream.uniform(), stream.uniform()])
            .collect();
        let r2 = radius * radius;
        // Bucket the points into cells of side `radius` so the neighbour search stays linear.
        let cells = ((1.0 / radius).floor() as usize).clamp(1, 4096);
        let cell_of = |p: [f64; 2]| {
            let cx = ((p[0] * cells as f64) as usize).min(cells - 1);
            let cy = ((p[1] * cells as f64) as usize).min(cells - 1);
            (cx, cy)
        };
        let mut buckets = vec![Vec::new(); cells * cells];
        for (k, &p) in pos.iter().enumerate() {
            let (cx, cy) = cell_of(p);
            buckets[cy * cells + cx].push(k);
        }
        let mut neighbours = vec![Vec::new(); nodes];
        for (k, &p) in pos.iter().enumerate() {
            let (cx, cy) = cell_of(p);
            for ny in cy.saturating_sub(1)..=(cy + 1).min(cells - 1) {
                for nx in cx.saturating_sub(1)..=(cx + 1).min(cells - 1) {
                    for &l in &buckets[ny * cells + nx] {
                        let q = pos[l];
                        let d2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2);
                        if l != k && d2 < r2 {
                            neighbours[k].push(l);
                        }
                    }
                }
            }
        }
        Self::checked(neighbours, Some(pos))
    }

    fn checked(
        mut neighbours: Vec<Vec<usize>>,
        positions: Option<Vec<[f64; 2]>>,
    ) -> Result<Self, ConfigError> {
        for list in &mut neighbours {
            list.sort_unstable();
            list.dedup();
        }
        let t = Self {
            neighbours,
            positions,
        };
        let (components, first_unreached) = t.components();
        if components > 1 {
            return Err(ConfigError::Disconnected {
                components,
                first_unreached: first_unreached + 1,
            });
        }
        Ok(t)
    }

    /// Number of connected components and the smallest node not reachable from node 0.
    fn components(&self) -> (usize, usize) {
        let n = self.len();
        let mut seen = vec![false; n];
        let mut count = 0;
        let mut first_unreached = 0;
        for start in 0..n {
            if seen[start] {
                continue;
            }
            if count == 1 {
                first_unreached = start;
            }
            count += 1;
            let mut stack = vec![start];
            seen[start] = true;
            while let Some(k) = stack.pop() {
                for &l in &self.neighbours[k] {
                    if !seen[l] {
                        seen[l] = true;
                        stack.push(l);
                    }
                }
            }
        }
        (count, first_unreached)
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.neighbours.len()
    }

    pub fn is_empty(&self) -> bool {
        self.neighbours.is_empty()
    }

    /// Neighbours of `k` (0-based, sorted, without `k`).
    pub fn neighbours(&self, k: usize) -> &[usize] {
        &self.neighbours[k]
    }

    /// `n_k = |N_k|`: the size of the closed neighbourhood (neighbours plus the node itself),
    /// the degree convention of the Metropolis rules.
    pub fn closed_degree(&self, k: usize) -> usize {
        self.neighbours[k].len() + 1
    }

    pub fn are_linked(&self, a: usize, b: usize) -> bool {
        self.neighbours[a].binary_search(&b).is_ok()
    }

    /// Undirected edges `(a, b)` with `a < b`, 0-based, sorted.
    pub fn edges(&self) -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        for (a, list) in self.neighbours.iter().enumerate() {
            out.extend(list.iter().filter(|&&b| b > a).map(|&b| (a, b)));
        }
        out
    }

    /// Positions in the unit square, when the graph was built with a geometry.
    pub fn positions(&self) -> Option<&[[f64; 2]]> {
        self.positions.as_deref()
    }

    /// Mean number of neighbours per node.
    pub fn mean_degree(&self) -> f64 {
        self.neighbours.iter().map(Vec::len).sum::<usize>() as f64 / self.len() as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_topology_degrees() {
        let t = Topology::paper();
        let degrees: Vec<usize> = (0..7).map(|k| t.neighbours(k).len()).collect();
        assert_eq!(degrees, vec![2, 3, 3, 3, 3, 2, 2]);
        assert_eq!(t.edges().len(), 9);
        assert!(t.are_linked(0, 1) && !t.are_linked(0, 3));
    }

    #[test]
    fn disconnected_is_rejected() {
        let err = Topology::from_edges(4, &[[1, 2], [3, 4]]).unwrap_err();
        assert_eq!(
            err,
            ConfigError::Disconnected {
                components: 2,
                first_unreached: 3
            }
        );
        assert!(matches!(
            Topology::from_edges(3, &[[1, 4]]),
            Err(ConfigError::EdgeOutOfRange { .. })
        ));
        assert!(matches!(
            Topology::from_edges(3, &[[2, 2]]),
            Err(ConfigError::SelfLoop(2))
        ));
    }

    #[test]
    fn ring_and_grid() {
        let r = Topology::ring(5).unwrap();
        assert!((0..5).all(|k| r.neighbours(k).len() == 2));
        let g = Topology::grid(3, 4).unwrap();
        assert_eq!(g.edges().len(), 3 * 3 + 2 * 4);
        assert_eq!(g.neighbours(5), &[1, 4, 6, 9]);
    }

    #[test]
    fn random_geometric_matches_brute_force() {
        let t = Topology::random_geometric(300, 0.12, 3).unwrap();
        let pos = t.positions().unwrap();
        for a in 0..300 {
            for b in 0..300 {
                let d2 = (pos[a][0] - pos[b][0]).powi(2) + (pos[a][1] - pos[b][1]).powi(2);
                assert_eq!(a != b && d2 < 0.0144, t.are_linked(a, b));
            }
        }
        assert!(matches!(
            Topology::random_geometric(300, 0.01, 3),
            Err(ConfigError::Disconnected { .. })
        ));
    }
}
