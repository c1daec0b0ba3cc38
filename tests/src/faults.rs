//! Fault injection for in-process runs: drop a fraction of the updates on chosen links, cut
//! links altogether, or freeze a node (a hung process: its session and liveliness token stay,
//! but it neither iterates nor answers anything new). The coin for "drop update `seq` on link
//! `from → to`" is a hash of the three, so a faulty run is repeatable. A node given these
//! [`Faults`] as its [`Hooks`] consults them on every update it receives and every resync it
//! asks for (one uncontended lock each). Here, not in the node crate, so that production
//! builds carry none of it ([`diffusion_node::Hooks`]).

use std::collections::{HashMap, HashSet};
use std::sync::RwLock;

use diffusion_node::Hooks;

/// Faults shared by the nodes of one process. Node ids are 0-based here, like the core's.
#[derive(Debug, Default)]
pub struct Faults {
    inner: RwLock<Inner>,
}

#[derive(Debug, Default)]
struct Inner {
    /// Fraction of updates dropped on every link.
    all: f64,
    /// Fraction dropped on link `(from, to)`; overrides `all`.
    links: HashMap<(usize, usize), f64>,
    /// Links cut in both directions: no update and no resync crosses them.
    cut: HashSet<(usize, usize)>,
    /// Frozen nodes.
    frozen: HashSet<usize>,
}

fn pair(a: usize, b: usize) -> (usize, usize) {
    (a.min(b), a.max(b))
}

impl Faults {
    /// Drops `fraction` of the updates on every link.
    pub fn set_drop_all(&self, fraction: f64) {
        self.write().all = fraction;
    }

    /// Drops `fraction` of the updates that `from` sends to `to`.
    pub fn set_drop(&self, from: usize, to: usize, fraction: f64) {
        self.write().links.insert((from, to), fraction);
    }

    /// Cuts the link between `a` and `b` (both directions, resync included).
    pub fn cut(&self, a: usize, b: usize) {
        self.write().cut.insert(pair(a, b));
    }

    /// Heals a cut link.
    pub fn heal(&self, a: usize, b: usize) {
        self.write().cut.remove(&pair(a, b));
    }

    /// Whether the link between `a` and `b` is cut.
    pub fn is_cut(&self, a: usize, b: usize) -> bool {
        self.read().cut.contains(&pair(a, b))
    }

    /// Freezes node `k`: between two iterations it stops and waits, taking in nothing (no
    /// update, no configuration), until [`thaw`](Self::thaw); what arrives meanwhile queues
    /// (bounded) as it would for a process that hangs.
    pub fn freeze(&self, k: usize) {
        self.write().frozen.insert(k);
    }

    pub fn thaw(&self, k: usize) {
        self.write().frozen.remove(&k);
    }

    pub fn is_frozen(&self, k: usize) -> bool {
        self.read().frozen.contains(&k)
    }

    /// Whether update `seq` of `from` is lost on its way to `to`.
    pub fn drops(&self, from: usize, to: usize, seq: u64) -> bool {
        let inner = self.read();
        if inner.cut.contains(&pair(from, to)) {
            return true;
        }
        let fraction = inner.links.get(&(from, to)).copied().unwrap_or(inner.all);
        fraction > 0.0 && coin(from, to, seq) < fraction
    }

    fn read(&self) -> std::sync::RwLockReadGuard<'_, Inner> {
        self.inner.read().unwrap_or_else(|e| e.into_inner())
    }

    fn write(&self) -> std::sync::RwLockWriteGuard<'_, Inner> {
        self.inner.write().unwrap_or_else(|e| e.into_inner())
    }
}

impl Hooks for Faults {
    fn drops(&self, from: usize, to: usize, seq: u64) -> bool {
        Faults::drops(self, from, to, seq)
    }

    fn is_cut(&self, a: usize, b: usize) -> bool {
        Faults::is_cut(self, a, b)
    }

    fn is_frozen(&self, k: usize) -> bool {
        Faults::is_frozen(self, k)
    }
}

/// A uniform number in [0, 1) from `(from, to, seq)`: SplitMix64 of their mix.
fn coin(from: usize, to: usize, seq: u64) -> f64 {
    let mut z = (from as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (to as u64).wrapping_mul(0xD1B5_4A32_D192_ED03)
        ^ seq.wrapping_add(0x632B_E59B_D9B4_E019);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drop_fractions_are_met_and_repeatable() {
        let faults = Faults::default();
        assert!(!(1..1000).any(|t| faults.drops(0, 1, t)));
        faults.set_drop_all(0.1);
        let lost = (1..=100_000).filter(|&t| faults.drops(0, 1, t)).count();
        assert!((9_500..10_500).contains(&lost), "{lost}");
        let again = (1..=100_000).filter(|&t| faults.drops(0, 1, t)).count();
        assert_eq!(lost, again);
        faults.set_drop(2, 3, 0.0);
        assert!(!(1..1000).any(|t| faults.drops(2, 3, t)));
    }

    #[test]
    fn a_cut_link_drops_everything_both_ways_until_healed() {
        let faults = Faults::default();
        faults.cut(4, 2);
        assert!(faults.is_cut(2, 4));
        assert!((1..100).all(|t| faults.drops(2, 4, t) && faults.drops(4, 2, t)));
        assert!(!faults.drops(2, 3, 1));
        faults.heal(2, 4);
        assert!(!faults.drops(4, 2, 1));
    }

    #[test]
    fn freezing_is_per_node_until_thawed() {
        let faults = Faults::default();
        faults.freeze(3);
        assert!(faults.is_frozen(3) && !faults.is_frozen(2));
        faults.thaw(3);
        assert!(!faults.is_frozen(3));
    }
}
