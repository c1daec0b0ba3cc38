//! The combination step: `w_i` from `phi_i` and the live neighbours' replicas, with the weights
//! renormalized over the ones counted and each replica scaled to its reconstruction of `phi_k`
//! (the [`node`](super) docs, "Transitional combination"); and the resilient combination,
//! which scores the replicas and leaves out the worst ([`crate::resilience`]).
//!
//! Separate from the rest of the iteration because it is the one place replicas are mixed, and
//! it must compute exactly what the simulator's network computes, bit for bit.

use super::NodeCore;
use super::replica::Neighbour;
use crate::resilience::{NeighbourCosts, Resilience};
use crate::scheme::{SchemeKind, dot, kernel};

impl NodeCore {
    /// The neighbours (0-based ids) the last combination left out.
    pub fn excluded(&self) -> impl Iterator<Item = usize> + '_ {
        self.excluded.iter().map(|&j| self.neighbours[j].index)
    }

    /// The current version's resilient combination.
    pub fn resilience(&self) -> Resilience {
        self.current.resilience
    }

    /// The combination step of the current iteration: `w_i` from `phi_i` and the replicas of
    /// the live neighbours. With every neighbour live the weights are exactly the
    /// configuration's; otherwise they are renormalized to sum to one over the live ones.
    /// While neighbours' replicas are in other schemes than the node's, see the module docs
    /// ("Transitional combination").
    pub fn combine(&mut self) {
        if self.current.kind == SchemeKind::NoCooperation {
            self.w.copy_from_slice(&self.phi);
            return;
        }
        if self.current.resilience.is_on() {
            self.combine_resilient();
            return;
        }
        self.costs = None;
        self.excluded.clear();
        let weighted = |n: &&Neighbour| n.weight > 0.0;
        let counted = |n: &&Neighbour| n.live && n.replica.kind().cooperates();
        let all_counted = self.neighbours.iter().filter(weighted).all(|n| counted(&n));
        let self_weight = self.current.self_weight;
        let live_sum: f64 = self_weight
            + self
                .neighbours
                .iter()
                .filter(weighted)
                .filter(counted)
                .map(|n| n.weight)
                .sum::<f64>();
        let scale = if all_counted || live_sum <= 0.0 {
            1.0
        } else {
            1.0 / live_sum
        };
        let norm = self.projection_norm();
        let lambda_ii = self_weight * scale;
        self.w
            .iter_mut()
            .zip(&self.phi)
            .for_each(|(wj, pj)| *wj = lambda_ii * *pj);
        for n in self.neighbours.iter().filter(weighted).filter(counted) {
            let s = replica_scale(n, norm);
            kernel::axpy::<0, f64>(s * (n.weight * scale), n.replica.estimate(), &mut self.w);
        }
    }

    /// `||phi_i||` when a replica is a `single-bit-projection` unit direction (it is scaled by
    /// it in the combination), 1 otherwise.
    fn projection_norm(&self) -> f64 {
        if self
            .neighbours
            .iter()
            .any(|n| n.replica.kind() == SchemeKind::SingleBitProjection)
        {
            dot(&self.phi, &self.phi).sqrt()
        } else {
            1.0
        }
    }

    /// The resilient combination ([`crate::resilience`]), computed exactly as the simulator's
    /// network computes it: every neighbour's replica and the node's own estimate from before
    /// this iteration are scored on this iteration's sample; the `F` worst live neighbours
    /// among those scoring worse than the node by more than the margin are left out; the
    /// others share the weights renormalized over them.
    fn combine_resilient(&mut self) {
        let Resilience { exclude, window } = self.current.resilience;
        let m = self.m;
        let degree = self.neighbours.len();
        if self
            .costs
            .as_ref()
            .is_none_or(|c| c.window() != window || c.len() != degree + 1)
        {
            self.costs = Some(NeighbourCosts::new(degree + 1, window));
        }
        let norm = self.projection_norm();
        self.scored.clear();
        for n in &self.neighbours {
            let s = replica_scale(n, norm);
            self.scored
                .extend(n.replica.estimate().iter().map(|a| s * a));
        }
        self.scored.extend_from_slice(&self.w);
        let Some(costs) = self.costs.as_mut() else {
            return;
        };
        costs.record(&self.u, self.last_d, self.scored.chunks_exact(m));
        let costs: &NeighbourCosts = costs;
        let bar = costs.cost(degree) * self.current.resilience.margin();
        let neighbours = &self.neighbours;
        let usable = |j: usize| {
            let n = &neighbours[j];
            n.weight > 0.0 && n.live && n.replica.kind().cooperates()
        };
        costs.worst(
            exclude,
            |j| j < degree && usable(j) && costs.cost(j) > bar,
            &mut self.excluded,
        );
        self.counters.exclusions += self.excluded.len() as u64;
        let kept = |j: usize| usable(j) && !self.excluded.contains(&j);
        let self_weight = self.current.self_weight;
        let total = self_weight
            + (0..degree)
                .filter(|&j| kept(j))
                .map(|j| neighbours[j].weight)
                .sum::<f64>();
        let lambda_ii = self_weight / total;
        self.w
            .iter_mut()
            .zip(&self.phi)
            .for_each(|(wj, pj)| *wj = lambda_ii * *pj);
        for (j, n) in neighbours.iter().enumerate() {
            if !kept(j) {
                continue;
            }
            let s = replica_scale(n, norm);
            kernel::axpy::<0, f64>(s * (n.weight / total), n.replica.estimate(), &mut self.w);
        }
    }
}

/// What neighbour `n`'s replica is multiplied by in the combination: `norm` (`||phi_i||`, from
/// [`NodeCore::projection_norm`]) for a `single-bit-projection` replica (a unit direction), 1
/// otherwise.
fn replica_scale(n: &Neighbour, norm: f64) -> f64 {
    if n.replica.kind() == SchemeKind::SingleBitProjection {
        norm
    } else {
        1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::node::NodeParams;
    use crate::node::tests::lockstep;
    use crate::scenario::Scenario;
    use crate::scheme::Decoder;

    /// A node whose neighbour is down combines with the weights renormalized over the live
    /// ones, and with the exact configured weights again once it is back.
    #[test]
    fn dead_neighbour_is_renormalized_away() {
        let scenario = Scenario::paper_fig3();
        let full = 1;
        let nodes = lockstep(&scenario, full, 9, 150, |_, _, _| true);
        let mut node = nodes[0].clone(); // node 1: neighbours 2 and 3
        let exact = node.estimate().to_vec();
        node.set_live(1, false);
        node.combine();
        let l11 = scenario.weights.self_weight(0);
        let l13 = scenario.weights.matrix()[(0, 2)];
        let a3 = node
            .neighbours
            .iter()
            .find(|n| n.index == 2)
            .unwrap()
            .replica
            .estimate()
            .to_vec();
        for ((w, phi), a) in node.estimate().iter().zip(&node.phi).zip(&a3) {
            let want = (l11 * phi + l13 * a) / (l11 + l13);
            assert!((w - want).abs() < 1e-12, "{w} vs {want}");
        }
        node.set_live(1, true);
        node.combine();
        assert_eq!(node.estimate(), &exact[..]);
    }

    /// While neighbours' replicas are in other schemes, each contributes its reconstruction
    /// of `phi_k` (unit single-bit-projection replicas scaled by `||phi_i||`), replicas in
    /// `no-cooperation` are left out with the weights renormalized, and nothing is NaN.
    #[test]
    #[allow(clippy::needless_range_loop)] // the formulas index every vector by j
    fn transitional_combination_mixes_schemes() {
        let scenario = Scenario::paper_fig3();
        let nodes = lockstep(&scenario, 1, 9, 100, |_, _, _| true);
        // node 1 (neighbours 2 and 3) switches to single-bit-projection; its replicas are full
        let mut node = nodes[0].clone();
        node.add_config(&NodeParams::from_scenario(&scenario, 4, 1))
            .unwrap();
        node.switch_to(1).unwrap();
        assert_eq!(node.kind(), SchemeKind::SingleBitProjection);
        node.combine();
        let l11 = scenario.weights.self_weight(0);
        let (l12, l13) = (
            scenario.weights.matrix()[(0, 1)],
            scenario.weights.matrix()[(0, 2)],
        );
        let a2 = node.replica(1).unwrap().to_vec();
        let a3 = node.replica(2).unwrap().to_vec();
        for j in 0..6 {
            let want = l11 * node.phi[j] + l12 * a2[j] + l13 * a3[j];
            assert!((node.estimate()[j] - want).abs() < 1e-12);
        }
        // neighbour 2's replica turns single-bit-projection: a unit vector, scaled
        let unit: Vec<f64> = (0..6).map(|j| if j == 1 { 1.0 } else { 0.0 }).collect();
        let slot = node.slot(1).unwrap();
        node.neighbours[slot].replica = Decoder::new(SchemeKind::SingleBitProjection, 6, 0.5);
        node.neighbours[slot].replica.set_estimate(&unit);
        node.combine();
        let norm = dot(&node.phi, &node.phi).sqrt();
        for j in 0..6 {
            let want = l11 * node.phi[j] + l12 * norm * unit[j] + l13 * a3[j];
            assert!((node.estimate()[j] - want).abs() < 1e-12);
        }
        // neighbour 3's replica in no-cooperation: left out, weights renormalized
        let slot = node.slot(2).unwrap();
        node.neighbours[slot].replica = Decoder::new(SchemeKind::NoCooperation, 6, 0.5);
        node.combine();
        for j in 0..6 {
            let want = (l11 * node.phi[j] + l12 * norm * unit[j]) / (l11 + l12);
            assert!((node.estimate()[j] - want).abs() < 1e-12);
        }
        // a zero phi with unit replicas: finite (zero-scaled), not NaN
        node.phi.iter_mut().for_each(|x| *x = 0.0);
        node.combine();
        assert!(node.estimate().iter().all(|x| x.is_finite()));
    }
}
