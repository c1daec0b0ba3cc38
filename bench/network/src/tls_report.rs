//! The `--tls` part of the report: the table of the routed plaintext and TLS runs of every
//! scheme, paired per repeat, and its records of the JSON document.

use std::collections::BTreeMap;

use diffusion_estimator::Scenario;

use crate::json::{TlsRepeat, TlsScheme};
use crate::measure::Repeat;
use crate::stats::{best, fmt_opt, median};

/// With `--tls`: the routed plaintext and TLS runs, their paired ratios (`None` without).
pub(crate) fn tls_report(
    scenario: &Scenario,
    schemes: &[usize],
    repeats: &[Repeat],
    n_rounds: u64,
) -> Option<BTreeMap<String, TlsScheme>> {
    if repeats.iter().all(|x| x.routed.is_empty()) {
        return None;
    }
    println!();
    println!(
        "transport security: {} lockstep rounds over one router, every node its client; plaintext TCP vs mutual TLS with the ACL (telemetry-timed, paired per repeat)",
        2 * n_rounds
    );
    println!(
        "{:<22} {:>6} {:>12} {:>10} {:>11}",
        "scheme", "repeat", "plaintext r/s", "TLS r/s", "TLS ÷ plain"
    );
    let mut out = BTreeMap::new();
    let mut summary = Vec::new();
    for (j, &s) in schemes.iter().enumerate() {
        let label = &scenario.schemes[s].label;
        let (mut plain_rates, mut tls_rates, mut ratios, mut raw) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for (i, x) in repeats.iter().enumerate() {
            let Some((plain, tls)) = x.routed.get(j) else {
                continue;
            };
            let (p, t) = (plain.observed_rate(), tls.observed_rate());
            let ratio = p.zip(t).map(|(p, t)| t / p);
            plain_rates.extend(p);
            tls_rates.extend(t);
            ratios.extend(ratio);
            println!(
                "{:<22} {:>6} {:>12} {:>10} {:>11}",
                label,
                i + 1,
                fmt_opt(p, |v| format!("{v:.0}")),
                fmt_opt(t, |v| format!("{v:.0}")),
                fmt_opt(ratio, |v| format!("{v:.3}")),
            );
            raw.push(TlsRepeat {
                repeat: i + 1,
                plaintext_rounds_per_sec: p,
                tls_rounds_per_sec: t,
                ratio,
                resyncs: plain.resyncs + tls.resyncs,
            });
        }
        let row = (
            label.clone(),
            best(&plain_rates),
            best(&tls_rates),
            median(ratios),
        );
        out.insert(
            label.clone(),
            TlsScheme {
                best_plaintext_rounds_per_sec: row.1,
                best_tls_rounds_per_sec: row.2,
                ratio_best_tls_to_best_plaintext: row.1.zip(row.2).map(|(p, t)| t / p),
                median_paired_ratio: row.3,
                repeats: raw,
            },
        );
        summary.push(row);
    }
    println!(
        "{:<22} {:>12} {:>10} {:>12} {:>12}",
        "summary", "best plain", "best TLS", "best÷best", "median pair"
    );
    for (label, p, t, m) in &summary {
        println!(
            "{:<22} {:>12} {:>10} {:>12} {:>12}",
            label,
            fmt_opt(*p, |v| format!("{v:.0}")),
            fmt_opt(*t, |v| format!("{v:.0}")),
            fmt_opt(p.zip(*t).map(|(p, t)| t / p), |v| format!("{v:.3}")),
            fmt_opt(*m, |v| format!("{v:.3}")),
        );
    }
    Some(out)
}
