//! Telemetry at its own rate, with the MSD at every iteration.
//!
//! A node publishes a telemetry report a few times per second (the network's telemetry rate),
//! not once per iteration: one report per iteration was most of what a node put on the LAN
//! (about 130 bytes against 7 for a single-bit update). What the dashboard needs per
//! iteration, the node's MSD, travels in the report as a trace of the iterations since the
//! previous one: the MSD in units of [`TRACE_STEP_DB`], delta-coded, as packed `sint32`
//! (zigzag varints), about one byte per iteration. Each report stands alone (its first value
//! is relative to 0), so a lost report loses only its own iterations.
//!
//! [`MsdTrace`] builds a trace on the node; [`msd_series`] checks and expands a received one
//! (bounded length, consistent `first_seq`, values within the dB range), for the dashboard,
//! the harness and anyone else who reads telemetry.

use crate::WireError;
use crate::pb;

/// The telemetry rate of a network whose configuration does not give one, in reports per
/// second per node.
pub const DEFAULT_TELEMETRY_HZ: f64 = 2.0;
/// The telemetry rates a configuration may give, in reports per second: at least one per
/// second, so that a report comes well within the 2 s after which the dashboard and a
/// neighbour (for a batched node) take a silent node for gone.
pub const TELEMETRY_HZ_RANGE: std::ops::RangeInclusive<f64> = 1.0..=1000.0;
/// The resolution of the MSD trace, in dB.
pub const TRACE_STEP_DB: f64 = 0.05;
/// Iterations one report covers at most: a node that iterates faster than its telemetry rate
/// allows reports early when its trace is full (4096 iterations, about 4 kB).
pub const MAX_TRACE: usize = 4096;
/// The MSD range the trace represents, in dB (an MSD of 0 is the floor).
pub const TRACE_RANGE_DB: f64 = 400.0;

/// The largest |q| a trace value may take.
const MAX_Q: i64 = (TRACE_RANGE_DB / TRACE_STEP_DB) as i64;

/// `msd` (linear, non-negative) in trace units, clamped to the trace's range.
pub fn quantize(msd: f64) -> i32 {
    let db = diffusion_estimator::sim::db(msd);
    let q = if db.is_nan() {
        0.0
    } else {
        (db / TRACE_STEP_DB).round()
    };
    q.clamp(-(MAX_Q as f64), MAX_Q as f64) as i32
}

/// The linear MSD of trace value `q`.
pub fn dequantize(q: i64) -> f64 {
    10f64.powf(q as f64 * TRACE_STEP_DB / 10.0)
}

/// Checks a telemetry rate from a configuration: finite and within [`TELEMETRY_HZ_RANGE`].
pub fn check_telemetry_hz(hz: f64) -> Result<f64, WireError> {
    if hz.is_finite() && TELEMETRY_HZ_RANGE.contains(&hz) {
        Ok(hz)
    } else {
        Err(WireError::TelemetryRate(hz.to_string()))
    }
}

/// The MSD trace of the iterations since the last report (the node's side).
#[derive(Debug, Clone, Default)]
pub struct MsdTrace {
    first_seq: u64,
    last_q: i32,
    deltas: Vec<i32>,
}

impl MsdTrace {
    /// Adds the MSD of iteration `seq`. A `seq` that does not follow the last one starts the
    /// trace again at `seq` (the values before it cannot be placed).
    pub fn push(&mut self, seq: u64, msd: f64) {
        let next = self.first_seq.saturating_add(self.deltas.len() as u64);
        if self.deltas.is_empty() || seq != next {
            self.deltas.clear();
            self.first_seq = seq;
            self.last_q = 0;
        }
        let q = quantize(msd);
        self.deltas.push(q - self.last_q);
        self.last_q = q;
    }

    /// Iterations held.
    pub fn len(&self) -> usize {
        self.deltas.len()
    }

    pub fn is_empty(&self) -> bool {
        self.deltas.is_empty()
    }

    /// Whether a report must go now ([`MAX_TRACE`] iterations held).
    pub fn is_full(&self) -> bool {
        self.deltas.len() >= MAX_TRACE
    }

    /// Moves the trace into `report` (its `first_seq` and `msd_trace`) and starts an empty one.
    pub fn take_into(&mut self, report: &mut pb::Telemetry) {
        report.first_seq = if self.deltas.is_empty() {
            0
        } else {
            self.first_seq
        };
        report.msd_trace = std::mem::take(&mut self.deltas);
        self.last_q = 0;
    }
}

/// The `(iteration, MSD)` points a report carries, oldest first: its trace expanded, the last
/// point being the report's exact `msd` when the trace ends at its `seq`; a report without a
/// trace gives its `(seq, msd)` alone (or nothing, without an MSD). Refused: a trace longer
/// than [`MAX_TRACE`], one that does not end at `seq` or starts at 0, values outside
/// ±[`TRACE_RANGE_DB`], a non-finite or negative `msd`.
pub fn msd_series(t: &pb::Telemetry) -> Result<Vec<(u64, f64)>, WireError> {
    if let Some(msd) = t.msd
        && !(msd.is_finite() && msd >= 0.0)
    {
        return Err(WireError::NotFinite);
    }
    if t.msd_trace.is_empty() {
        return Ok(t.msd.map(|m| vec![(t.seq, m)]).unwrap_or_default());
    }
    let len = t.msd_trace.len();
    if len > MAX_TRACE {
        return Err(WireError::Trace(format!(
            "{len} iterations, more than the limit of {MAX_TRACE}"
        )));
    }
    let last = t
        .first_seq
        .checked_add(len as u64 - 1)
        .filter(|_| t.first_seq >= 1);
    if last != Some(t.seq) {
        return Err(WireError::Trace(format!(
            "{len} iterations from {} do not end at the report's iteration {}",
            t.first_seq, t.seq
        )));
    }
    let mut q: i64 = 0;
    let mut out = Vec::with_capacity(len);
    for (i, &d) in t.msd_trace.iter().enumerate() {
        q += i64::from(d);
        if q.abs() > MAX_Q {
            return Err(WireError::Trace(format!(
                "value {i} is beyond ±{TRACE_RANGE_DB} dB"
            )));
        }
        out.push((t.first_seq + i as u64, dequantize(q)));
    }
    if let (Some(msd), Some(last)) = (t.msd, out.last_mut()) {
        last.1 = msd;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(seq: u64, msd: Option<f64>, trace: &mut MsdTrace) -> pb::Telemetry {
        let mut t = pb::Telemetry {
            sender: 1,
            seq,
            msd,
            ..Default::default()
        };
        trace.take_into(&mut t);
        t
    }

    /// A trace round-trips within half a step of the dB value, ends on the exact MSD, and
    /// costs about a byte per iteration for a converging node.
    #[test]
    fn a_trace_expands_to_every_iteration_within_half_a_step() {
        let mut trace = MsdTrace::default();
        let msd = |t: u64| 10f64.powf(-(t as f64) / 100.0) * (1.0 + 0.3 * (t as f64).sin());
        for t in 1..=1000 {
            trace.push(t, msd(t));
        }
        let t = report(1000, Some(msd(1000)), &mut trace);
        assert!(trace.is_empty(), "taken");
        let bytes = prost::encoding::sint32::encoded_len_packed(15, &t.msd_trace);
        let series = msd_series(&t).unwrap();
        assert_eq!(series.len(), 1000);
        for (i, &(seq, value)) in series.iter().enumerate() {
            assert_eq!(seq, i as u64 + 1);
            let err = (10.0 * value.log10() - 10.0 * msd(seq).log10()).abs();
            assert!(
                err <= TRACE_STEP_DB / 2.0 + 1e-9,
                "iteration {seq}: {err} dB off"
            );
        }
        assert_eq!(series[999].1, msd(1000), "the last point is the exact MSD");
        // 0.1 dB steps per iteration and 1.2 dB wobbles: one byte each, the first two
        assert!(bytes <= 1000 + 8, "{bytes} bytes for 1000 iterations");
    }

    #[test]
    fn reports_stand_alone_and_a_gap_restarts_the_trace() {
        let mut trace = MsdTrace::default();
        for t in 1..=10 {
            trace.push(t, 0.01);
        }
        let a = report(10, Some(0.01), &mut trace);
        for t in 11..=20 {
            trace.push(t, 0.01);
        }
        let b = report(20, Some(0.01), &mut trace);
        assert_eq!((a.first_seq, b.first_seq), (1, 11));
        // b alone (a lost): still -20 dB
        let s = msd_series(&b).unwrap();
        assert!((10.0 * s[0].1.log10() + 20.0).abs() < 1e-9);
        // a gap in the pushes: the trace starts again where it resumed
        trace.push(21, 0.5);
        trace.push(25, 0.5);
        trace.push(26, 0.5);
        let c = report(26, Some(0.5), &mut trace);
        assert_eq!((c.first_seq, c.msd_trace.len()), (25, 2));
        assert_eq!(msd_series(&c).unwrap().len(), 2);
    }

    #[test]
    fn an_msd_of_zero_is_the_floor_and_infinity_is_clamped() {
        assert_eq!(quantize(0.0), -(MAX_Q as i32));
        assert_eq!(quantize(f64::INFINITY), MAX_Q as i32);
        assert_eq!(quantize(1.0), 0);
    }

    /// Well-formed lies: a trace that claims more iterations than allowed, one that does not
    /// end at its report, one starting at 0, and values that run away are refused with a
    /// typed error, never a panic or an overflow.
    #[test]
    fn hostile_traces_are_refused() {
        let base = pb::Telemetry {
            sender: 2,
            seq: 100,
            first_seq: 91,
            msd_trace: vec![0; 10],
            ..Default::default()
        };
        assert_eq!(msd_series(&base).unwrap().len(), 10);
        let mut long = base.clone();
        long.msd_trace = vec![0; MAX_TRACE + 1];
        long.seq = 10_000;
        long.first_seq = 10_000 - MAX_TRACE as u64;
        assert!(matches!(msd_series(&long), Err(WireError::Trace(_))));
        let mut off = base.clone();
        off.first_seq = 90;
        assert!(matches!(msd_series(&off), Err(WireError::Trace(_))));
        let mut zero = base.clone();
        zero.seq = 9;
        zero.first_seq = 0;
        assert!(matches!(msd_series(&zero), Err(WireError::Trace(_))));
        let mut huge = base.clone();
        huge.first_seq = u64::MAX;
        huge.seq = u64::MAX;
        assert!(matches!(msd_series(&huge), Err(WireError::Trace(_))));
        let mut runaway = base.clone();
        runaway.msd_trace = vec![i32::MAX; 10];
        assert!(matches!(msd_series(&runaway), Err(WireError::Trace(_))));
        let mut nan = base;
        nan.msd = Some(f64::NAN);
        assert_eq!(msd_series(&nan), Err(WireError::NotFinite));
    }

    #[test]
    fn telemetry_rates_are_bounded() {
        assert!(check_telemetry_hz(DEFAULT_TELEMETRY_HZ).is_ok());
        for bad in [0.0, 0.5, 1000.5, f64::NAN, f64::INFINITY, -1.0] {
            assert!(check_telemetry_hz(bad).is_err(), "{bad}");
        }
    }
}
