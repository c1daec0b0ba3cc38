//! The projections `C(t)` a node needs, cached: [`ProjectionCache`] keyed on everything that
//! shapes one (`t`, rows, std, gain), two slots.
//!
//! Separate because it is shared by the node's own encoding and its decoding of every
//! neighbour's update of the round, and its keying (while neighbours are on other versions) is
//! a correctness matter of its own, tested on its own.

use crate::projection::{Projection, ProjectionSource};
use crate::scheme::SchemeKind;

/// Which projection a cache slot holds: everything that shapes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct ProjectionKey {
    t: u64,
    rows: usize,
    std_bits: u64,
    with_gain: bool,
}

/// The projections of the iterations a node is handling, keyed on `(t, rows, std, gain)`: the
/// node's own update and its neighbours' updates of a round share one, and while versions
/// differ (a neighbour still on another scheme or std) the second slot holds the other.
#[derive(Debug, Clone)]
pub(super) struct ProjectionCache {
    source: ProjectionSource,
    g: Vec<f64>,
    none: Projection,
    slots: [(Option<ProjectionKey>, Projection); 2],
    recent: usize,
}

impl ProjectionCache {
    pub(super) fn new(seed: u64) -> Self {
        Self {
            source: ProjectionSource::new(seed),
            g: Vec::new(),
            none: Projection::none(),
            slots: [(None, Projection::none()), (None, Projection::none())],
            recent: 0,
        }
    }

    /// The projection of iteration `t` for `kind` with entries of std `std`.
    pub(super) fn get(&mut self, t: u64, kind: SchemeKind, std: f64, m: usize) -> &Projection {
        let rows = kind.projection_rows();
        if rows == 0 {
            self.none.set_iteration(t);
            return &self.none;
        }
        let key = Some(ProjectionKey {
            t,
            rows,
            std_bits: std.to_bits(),
            with_gain: matches!(kind, SchemeKind::ReducedDim { .. }),
        });
        let slot = if self.slots[self.recent].0 == key {
            self.recent
        } else if self.slots[1 - self.recent].0 == key {
            1 - self.recent
        } else {
            let victim = 1 - self.recent;
            self.source.fill_standard(t, rows, m, &mut self.g);
            let with_gain = matches!(kind, SchemeKind::ReducedDim { .. });
            self.slots[victim]
                .1
                .refill(&self.g, rows, m, std, with_gain);
            self.slots[victim].1.set_iteration(t);
            self.slots[victim].0 = key;
            victim
        };
        self.recent = slot;
        &self.slots[slot].1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The projection cache serves the node's own and its neighbours' projections of one `t`
    /// by shape and std, whatever the order they are asked in.
    #[test]
    fn projection_cache_keys_on_shape_and_std() {
        let m = 6;
        let direct = |t: u64, kind: SchemeKind, std: f64| {
            let rows = kind.projection_rows();
            let mut g = Vec::new();
            ProjectionSource::new(3).fill_standard(t, rows, m, &mut g);
            let p = Projection::from_standard(
                &g,
                rows,
                m,
                std,
                matches!(kind, SchemeKind::ReducedDim { .. }),
            );
            (p.matrix(), p.gain_matrix())
        };
        let mut cache = ProjectionCache::new(3);
        let asks = [
            (5, SchemeKind::ReducedDim { r: 2 }, 0.5),
            (5, SchemeKind::SingleBitSign, 0.1),
            (5, SchemeKind::ReducedDim { r: 2 }, 0.5),
            (5, SchemeKind::ReducedDim { r: 3 }, 0.5),
            (5, SchemeKind::SingleBitProjection, 0.1),
            (5, SchemeKind::SingleBitSign, 0.5),
            (6, SchemeKind::SingleBitSign, 0.5),
            (5, SchemeKind::ReducedDim { r: 2 }, 0.5),
        ];
        for (t, kind, std) in asks {
            let p = cache.get(t, kind, std, m);
            let want = direct(t, kind, std);
            assert_eq!((p.matrix(), p.gain_matrix()), want, "{t} {kind} {std}");
        }
    }
}
