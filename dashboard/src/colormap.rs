//! The topology graph's colour scale: a node's MSD in dB to a colour.
//!
//! Piecewise-linear through five stops, blue (the best end of the range) → cyan → green →
//! yellow → red (the worst end), clamped outside the range; grey for a node without an MSD
//! (it does not know `w_o`, or it has not reported yet). A fixed range rather than one fitted to
//! the current values, so that a colour means the same MSD all along the run.

/// RGB stops from best to worst.
const STOPS: [[u8; 3]; 5] = [
    [48, 18, 200],
    [0, 180, 220],
    [40, 200, 80],
    [250, 220, 30],
    [220, 30, 30],
];

/// A node without an MSD.
pub const NO_MSD: [u8; 3] = [150, 150, 150];

/// The colour of `msd_db` on the scale `(best, worst)` (in dB; `best` may be above or below
/// `worst`).
pub fn colour(msd_db: Option<f64>, (best, worst): (f64, f64)) -> [u8; 3] {
    let Some(db) = msd_db.filter(|x| !x.is_nan()) else {
        return NO_MSD;
    };
    let span = worst - best;
    let x = if span == 0.0 || !span.is_finite() {
        0.0
    } else {
        ((db - best) / span).clamp(0.0, 1.0)
    };
    let scaled = x * (STOPS.len() - 1) as f64;
    let i = (scaled.floor() as usize).min(STOPS.len() - 2);
    let f = scaled - i as f64;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    let mix = |j: usize| (a[j] as f64 + (b[j] as f64 - a[j] as f64) * f).round() as u8;
    [mix(0), mix(1), mix(2)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ends_and_clamping() {
        let range = (-60.0, 0.0);
        assert_eq!(colour(Some(-60.0), range), STOPS[0]);
        assert_eq!(colour(Some(-100.0), range), STOPS[0]);
        assert_eq!(colour(Some(0.0), range), STOPS[4]);
        assert_eq!(colour(Some(25.0), range), STOPS[4]);
        assert_eq!(colour(Some(-30.0), range), STOPS[2]);
        assert_eq!(colour(None, range), NO_MSD);
        assert_eq!(colour(Some(f64::NAN), range), NO_MSD);
        assert_eq!(colour(Some(f64::NEG_INFINITY), range), STOPS[0]);
    }
}
