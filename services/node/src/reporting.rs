//! When a node publishes its telemetry: at the network's telemetry rate, by the clock, not
//! once per iteration (one report per iteration was most of a node's traffic).
//!
//! Between reports the node's MSD of every iteration goes into a [`MsdTrace`], which the next
//! report carries, so the dashboard still draws every iteration. A report also goes early when
//! the trace is full (a node iterating faster than [`MAX_TRACE`] iterations per period) and
//! after the last iteration.
//!
//! [`MAX_TRACE`]: diffusion_proto::telemetry::MAX_TRACE

use std::time::Duration;

use diffusion_proto::pb;
use diffusion_proto::telemetry::{DEFAULT_TELEMETRY_HZ, MsdTrace, check_telemetry_hz};
use std::time::Instant;

/// The telemetry clock and the trace since the last report.
#[derive(Debug)]
pub(crate) struct Reporting {
    period: Duration,
    next: Instant,
    trace: MsdTrace,
}

/// The period of `hz` reports per second (a rate out of range is the default's: the
/// configuration paths check it before it comes here).
fn period(hz: f64) -> Duration {
    let hz = check_telemetry_hz(hz).unwrap_or(DEFAULT_TELEMETRY_HZ);
    Duration::from_secs_f64(1.0 / hz)
}

impl Reporting {
    /// Reports at `hz` per second, the first one a period after `now`.
    pub fn new(hz: f64, now: Instant) -> Self {
        let period = period(hz);
        Self {
            period,
            next: now + period,
            trace: MsdTrace::default(),
        }
    }

    /// Changes the rate (a configuration switch); the next report is due within the new
    /// period.
    pub fn set_rate(&mut self, hz: f64, now: Instant) {
        let period = period(hz);
        if period != self.period {
            self.period = period;
            self.next = self.next.min(now + period);
        }
    }

    /// Records the MSD of iteration `seq` (when the node knows one).
    pub fn record(&mut self, seq: u64, msd: Option<f64>) {
        if let Some(msd) = msd {
            self.trace.push(seq, msd);
        }
    }

    /// Whether a report is due at `now` (the period passed, or the trace is full).
    pub fn due(&self, now: Instant) -> bool {
        self.trace.is_full() || now >= self.next
    }

    /// Puts the trace into `report` and starts the next period (a period after the one that
    /// ended, or after `now` when the node fell behind: reports do not bunch up).
    pub fn take_into(&mut self, report: &mut pb::Telemetry, now: Instant) {
        self.trace.take_into(report);
        self.next += self.period;
        if self.next <= now {
            self.next = now + self.period;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use diffusion_proto::telemetry::MAX_TRACE;

    #[test]
    fn reports_follow_the_clock_not_the_iterations() {
        let start = Instant::now();
        let mut r = Reporting::new(2.0, start);
        let mut reports = 0;
        // 1000 iterations per second for 5 s
        for t in 1..=5000u64 {
            let now = start + Duration::from_millis(t);
            r.record(t, Some(0.01));
            if r.due(now) {
                let mut report = pb::Telemetry::default();
                r.take_into(&mut report, now);
                assert_eq!(report.msd_trace.len(), 500, "iteration {t}");
                reports += 1;
            }
        }
        assert_eq!(reports, 10);
        // a faster rate takes effect within its own period
        let now = start + Duration::from_millis(5001);
        r.set_rate(100.0, now);
        assert!(!r.due(now));
        assert!(r.due(now + Duration::from_millis(10)));
    }

    #[test]
    fn a_full_trace_is_reported_early() {
        let now = Instant::now();
        let mut r = Reporting::new(1.0, now);
        for t in 1..MAX_TRACE as u64 {
            r.record(t, Some(1.0));
            assert!(!r.due(now));
        }
        r.record(MAX_TRACE as u64, Some(1.0));
        assert!(r.due(now));
    }
}
