//! `diagnostics/decimated` and `diagnostics/malformed`: what was not logged, upstream (the
//! inbox) and here, so nothing is dropped silently.

use rerun::Scalars;

use super::Logger;
use crate::entities;

impl Logger {
    /// Tells the logger what was decimated and refused before it (the queue); the totals.
    pub fn set_upstream(&mut self, decimated: u64, malformed: u64) {
        self.upstream = (decimated, malformed);
    }

    /// Everything decimated: upstream (the queue) and thinned.
    pub fn decimated(&self) -> u64 {
        self.upstream.0 + self.stats.thinned
    }

    /// Everything malformed: upstream (undecodable) and refused here.
    pub fn malformed(&self) -> u64 {
        self.upstream.1 + self.stats.refused
    }

    /// Logs `diagnostics/decimated` and `diagnostics/malformed` if they changed.
    pub fn log_diagnostics(&mut self, wall: f64) {
        let now = (self.decimated(), self.malformed());
        if self.diagnostics_logged == Some(now) {
            return;
        }
        self.set_time(self.network.through(), Some(wall));
        let r = self.rec.log(
            entities::DIAGNOSTICS_DECIMATED,
            &Scalars::new([now.0 as f64]),
        );
        let r2 = self.rec.log(
            entities::DIAGNOSTICS_MALFORMED,
            &Scalars::new([now.1 as f64]),
        );
        self.check(r.and(r2));
        self.diagnostics_logged = Some(now);
    }
}
