//! The statistics and number formats of the tables and the JSON: the median and the best of
//! the repeats, an optional figure as text, a duration in microseconds.

use std::time::Duration;

pub(crate) fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    })
}

pub(crate) fn best(v: &[f64]) -> Option<f64> {
    v.iter().copied().max_by(f64::total_cmp)
}

pub(crate) fn fmt_opt(x: Option<f64>, f: impl Fn(f64) -> String) -> String {
    x.map_or_else(|| "n/a".to_string(), f)
}

pub(crate) fn micros(d: Duration) -> f64 {
    d.as_secs_f64() * 1e6
}
