//! The compromised nodes of an attacked network: their liars, one per trial lane, and what
//! each node broadcasts; kept apart so the plain network never touches them.

use crate::attack::{Attack, Attacker};
use crate::lanes::Real;

/// The compromised nodes of a network: their liars (one per lane) and the honest mask.
#[derive(Debug, Clone)]
pub(super) struct Compromised<R: Real> {
    pub(super) start: u64,
    pub(super) honest: Vec<bool>,
    pub(super) honest_count: usize,
    /// Per node, its index among the liars (a `sensor` node is compromised but no liar).
    slot: Vec<Option<usize>>,
    liars: Vec<Vec<Attacker>>,
    /// What each liar broadcasts this iteration (`m` per liar).
    lies: Vec<R>,
    /// One lane of `phi`, of `w_o` and of the lie.
    lane: [Vec<f64>; 3],
}

impl<R: Real> Compromised<R> {
    pub(super) fn new(attack: &Attack, seeds: &[u64], nodes: usize, m: usize) -> Self {
        let honest: Vec<bool> = (0..nodes).map(|k| !attack.attacks(k)).collect();
        let mut slot = vec![None; nodes];
        let mut liars = Vec::new();
        for (k, s) in slot.iter_mut().enumerate() {
            let lanes: Option<Vec<Attacker>> =
                seeds.iter().map(|&seed| attack.attacker(seed, k)).collect();
            if let Some(lanes) = lanes {
                *s = Some(liars.len());
                liars.push(lanes);
            }
        }
        Self {
            start: attack.start,
            honest_count: honest.iter().filter(|&&h| h).count(),
            honest,
            slot,
            lies: vec![R::splat(0.0); liars.len() * m],
            liars,
            lane: std::array::from_fn(|_| vec![0.0; m]),
        }
    }

    /// What node `k` broadcasts at iteration `t`: its `phi`, or its lie.
    fn send<'a>(&'a mut self, k: usize, t: u64, phi: &'a [R], target: &[R]) -> &'a [R] {
        let Some(i) = self.slot[k] else {
            return phi;
        };
        let m = phi.len();
        let Self {
            liars, lies, lane, ..
        } = self;
        let [phi_b, target_b, lie_b] = lane;
        let lie = &mut lies[i * m..(i + 1) * m];
        for (b, liar) in liars[i].iter_mut().enumerate() {
            for j in 0..m {
                phi_b[j] = phi[j].lane(b);
                target_b[j] = target[j].lane(b);
            }
            let out: &[f64] = if liar.broadcast(t, phi_b, target_b, lie_b) {
                lie_b
            } else {
                phi_b
            };
            for (x, &v) in lie.iter_mut().zip(out) {
                x.set_lane(b, v);
            }
        }
        lie
    }
}

/// What node `k` broadcasts: its `phi`, or the lie of a compromised node.
#[inline(always)]
pub(super) fn send<'a, R: Real>(
    compromised: &'a mut Option<Box<Compromised<R>>>,
    k: usize,
    t: u64,
    phi: &'a [R],
    target: &[R],
) -> &'a [R] {
    match compromised {
        Some(c) => c.send(k, t, phi, target),
        None => phi,
    }
}
