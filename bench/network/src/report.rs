//! The tables `netbench` prints and the JSON document it writes: the ping-pong, every scheme
//! in lockstep and its summary, the encoded bytes per update (the `--tls` part is its own module).

use std::collections::BTreeMap;

use diffusion_estimator::Scenario;

use crate::args::{Args, Sessions};
use crate::bytes::Bytes;
use crate::json::{
    BytesPerUpdate, LockstepRepeat, LockstepScheme, PingPongRepeat, PingPongSummary, Report,
    Settings,
};
use crate::measure::Repeat;
use crate::stats::{best, fmt_opt, median, micros};
use crate::tls_report::tls_report;

/// The summary of one scheme.
struct Row {
    label: String,
    /// Telemetry-timed rounds/s: fastest repeat, median.
    best: Option<f64>,
    median: Option<f64>,
    /// `N / (min wall(2N) - min wall(N))`.
    min_wall_diff: Option<f64>,
    median_wall_diff: Option<f64>,
    /// Median over all runs: from spawning the nodes to all past round 1, and from all past
    /// the last round to the last report.
    to_first_secs: Option<f64>,
    after_last_secs: Option<f64>,
    /// `best / best ping-pong`.
    ratio: Option<f64>,
    /// Median over the repeats of `rounds/s / that repeat's ping-pong rt/s`.
    paired: Option<f64>,
}

/// Prints the tables and returns the JSON document.
pub(crate) fn report(
    args: &Args,
    scenario: &Scenario,
    schemes: &[usize],
    repeats: &[Repeat],
    rows: &[Bytes],
) -> Report {
    let (n_rounds, r) = (args.rounds, repeats.len());
    let ping_rates: Vec<f64> = repeats.iter().map(|x| x.ping.rate()).collect();
    let (ping_best, ping_median) = (best(&ping_rates), median(ping_rates.clone()));

    println!(
        "netbench: paper-fig3 network ({} nodes, {} edges), {}, multicast off",
        scenario.nodes(),
        (0..scenario.nodes())
            .map(|i| scenario.topology.neighbours(i).len())
            .sum::<usize>()
            / 2,
        match args.sessions {
            Sessions::PerNode => "one zenoh peer session per node, TCP clique on loopback",
            Sessions::Shared => "every node on one zenoh session (in-process delivery)",
        }
    );
    println!(
        "{r} repeats; each: ping-pong, then every scheme for N = {n_rounds} and 2N = {} rounds; best = fastest of the {r} repeats",
        2 * n_rounds
    );
    println!();
    println!(
        "zenoh ping-pong: {} sequential round trips of a {}-byte payload (default QoS, pong from a subscriber callback)",
        args.pings, args.ping_bytes
    );
    println!(
        "{:>6}  {:>10}  {:>10}  {:>10}  {:>5}",
        "repeat", "rt/s", "median µs", "p99 µs", "lost"
    );
    for (i, x) in repeats.iter().enumerate() {
        println!(
            "{:>6}  {:>10.0}  {:>10.1}  {:>10.1}  {:>5}",
            i + 1,
            x.ping.rate(),
            micros(x.ping.median),
            micros(x.ping.p99),
            x.ping.lost
        );
    }
    println!(
        "{:>6}  {:>10}   median {}",
        "best",
        fmt_opt(ping_best, |v| format!("{v:.0}")),
        fmt_opt(ping_median, |v| format!("{v:.0}"))
    );
    println!();
    println!(
        "lockstep rounds/s, two estimates: telemetry = 2N-1 rounds timed inside the 2N run by a telemetry subscriber (all nodes past round 1 → all nodes past round 2N; startup and linger excluded); wall diff = N / (wall(2N) - wall(N))"
    );
    println!(
        "{:<22} {:>6} {:>9} {:>9} {:>10} {:>10} {:>8} {:>8}",
        "scheme", "repeat", "wall N s", "wall 2N s", "telemetry", "wall diff", "resyncs", "÷ pp"
    );
    let mut scheme_json = BTreeMap::new();
    let mut summary = Vec::new();
    for (j, &s) in schemes.iter().enumerate() {
        let label = &scenario.schemes[s].label;
        let (mut observed, mut diffs, mut paired, mut raw) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let (mut min_n, mut min_2n) = (f64::INFINITY, f64::INFINITY);
        let (mut to_first, mut after_last) = (Vec::new(), Vec::new());
        for (i, x) in repeats.iter().enumerate() {
            let sr = &x.schemes[j];
            let (wall_n, wall_2n) = (sr.single.wall.as_secs_f64(), sr.double.wall.as_secs_f64());
            min_n = min_n.min(wall_n);
            min_2n = min_2n.min(wall_2n);
            for run in [&sr.single, &sr.double] {
                to_first.extend(run.to_first.map(|d| d.as_secs_f64()));
                after_last.extend(run.after_last.map(|d| d.as_secs_f64()));
            }
            let obs = sr.double.observed_rate();
            let diff = sr.wall_diff_rate();
            let ratio = obs.map(|v| v / x.ping.rate());
            observed.extend(obs);
            diffs.extend(diff);
            paired.extend(ratio);
            let resyncs = sr.single.resyncs + sr.double.resyncs;
            println!(
                "{:<22} {:>6} {:>9.3} {:>9.3} {:>10} {:>10} {:>8} {:>8}",
                label,
                i + 1,
                wall_n,
                wall_2n,
                fmt_opt(obs, |v| format!("{v:.0}")),
                fmt_opt(diff, |v| format!("{v:.0}")),
                resyncs,
                fmt_opt(ratio, |v| format!("{v:.3}")),
            );
            raw.push(LockstepRepeat {
                repeat: i + 1,
                wall_secs_n: wall_n,
                wall_secs_2n: wall_2n,
                telemetry_rounds_per_sec: obs,
                wall_diff_rounds_per_sec: diff,
                resyncs,
                updates_dropped: sr.single.updates_dropped + sr.double.updates_dropped,
                encoded_bytes_sent_2n: sr.double.encoded_bytes_sent,
                ping_pong_round_trips_per_sec: x.ping.rate(),
                ratio_to_ping_pong: ratio,
            });
        }
        // the least disturbed run of each length: N / (min wall(2N) - min wall(N))
        let d = min_2n - min_n;
        let min_diff = (d > 0.0).then(|| n_rounds as f64 / d);
        let row = Row {
            label: label.clone(),
            best: best(&observed),
            median: median(observed.clone()),
            min_wall_diff: min_diff,
            median_wall_diff: median(diffs),
            to_first_secs: median(to_first),
            after_last_secs: median(after_last),
            ratio: best(&observed).zip(ping_best).map(|(a, p)| a / p),
            paired: median(paired),
        };
        scheme_json.insert(
            label.clone(),
            LockstepScheme {
                best_rounds_per_sec: row.best,
                median_rounds_per_sec: row.median,
                wall_diff_rounds_per_sec_of_min_walls: row.min_wall_diff,
                median_wall_diff_rounds_per_sec: row.median_wall_diff,
                median_secs_to_all_past_round_1: row.to_first_secs,
                median_secs_after_all_past_last_round: row.after_last_secs,
                ratio_best_to_best_ping_pong: row.ratio,
                median_paired_ratio: row.paired,
                repeats: raw,
            },
        );
        summary.push(row);
    }
    println!();
    println!(
        "summary: best = fastest of {r} repeats (telemetry-timed); ping-pong best {} rt/s = {} µs per round trip",
        fmt_opt(ping_best, |v| format!("{v:.0}")),
        fmt_opt(ping_best, |v| format!("{:.1}", 1e6 / v))
    );
    println!(
        "{:<22} {:>9} {:>9} {:>9} {:>11} {:>10} {:>8} {:>7} {:>12} {:>11}",
        "scheme",
        "best r/s",
        "median",
        "µs/round",
        "wall diff*",
        "median wd",
        "startup",
        "linger",
        "best÷best pp",
        "median pair"
    );
    for row in &summary {
        let f0 = |x: Option<f64>| fmt_opt(x, |v| format!("{v:.0}"));
        let f3 = |x: Option<f64>| fmt_opt(x, |v| format!("{v:.3}"));
        println!(
            "{:<22} {:>9} {:>9} {:>9} {:>11} {:>10} {:>8} {:>7} {:>12} {:>11}",
            row.label,
            f0(row.best),
            f0(row.median),
            fmt_opt(row.best, |v| format!("{:.1}", 1e6 / v)),
            f0(row.min_wall_diff),
            f0(row.median_wall_diff),
            fmt_opt(row.to_first_secs, |v| format!("{:.0} ms", v * 1e3)),
            fmt_opt(row.after_last_secs, |v| format!("{:.0} ms", v * 1e3)),
            f3(row.ratio),
            f3(row.paired),
        );
    }
    println!(
        "* wall diff = N / (min wall(2N) - min wall(N)) over the repeats; startup = spawn → all nodes past round 1 (liveliness wait + round 1), linger = all past the last round → all reports (medians over all runs)"
    );

    let bytes_per_update = bytes_report(args, scenario, rows);
    let tls = tls_report(scenario, schemes, repeats, n_rounds);

    Report {
        tls,
        settings: Settings {
            scenario: scenario.name.clone(),
            nodes: scenario.nodes(),
            sessions: match args.sessions {
                Sessions::PerNode => "per-node",
                Sessions::Shared => "shared",
            },
            rounds_n: n_rounds,
            rounds_2n: 2 * n_rounds,
            repeats: r,
            pings: args.pings,
            ping_bytes: args.ping_bytes,
            bytes_iterations: args.bytes_iterations,
            keyframe_every: args.keyframe_every,
            seed: args.seed,
            method: Settings::METHOD,
        },
        ping_pong: PingPongSummary {
            best_round_trips_per_sec: ping_best,
            median_round_trips_per_sec: ping_median,
            repeats: repeats
                .iter()
                .map(|x| PingPongRepeat {
                    round_trips_per_sec: x.ping.rate(),
                    round_trips: x.ping.round_trips,
                    lost: x.ping.lost,
                    median_micros: micros(x.ping.median),
                    p99_micros: micros(x.ping.p99),
                    payload_bytes: x.ping.payload_bytes,
                })
                .collect(),
        },
        lockstep: scheme_json,
        bytes_per_update,
    }
}

/// Prints the table of the encoded bytes per update and returns its records, by label.
fn bytes_report(
    args: &Args,
    scenario: &Scenario,
    rows: &[Bytes],
) -> BTreeMap<String, BytesPerUpdate> {
    println!();
    println!(
        "encoded bytes per update (protobuf WireUpdate, config_version 0, mean over {} nodes × seq 1..={}; zenoh framing not included)",
        scenario.nodes(),
        args.bytes_iterations
    );
    println!(
        "{:<22} {:>7} {:>10} {:>9} {:>13} {:>16}",
        "scheme",
        "bits",
        "bytes",
        "min-max",
        "keyframe msg",
        format!("amortised /{}", args.keyframe_every)
    );
    let mut bytes_json = BTreeMap::new();
    for b in rows {
        if b.sent {
            println!(
                "{:<22} {:>7} {:>10.3} {:>9} {:>13} {:>16.3}",
                b.label,
                b.payload_bits,
                b.mean,
                format!("{}-{}", b.min, b.max),
                fmt_opt(b.keyframe_mean, |v| format!("{v:.2}")),
                b.amortised
            );
        } else {
            println!("{:<22} {:>7} {:>10}", b.label, 0, "not sent");
        }
        bytes_json.insert(
            b.label.clone(),
            BytesPerUpdate {
                sent: b.sent,
                stateful: b.stateful,
                payload_bits: b.payload_bits,
                updates: b.updates,
                mean_bytes: b.sent.then_some(b.mean),
                min_bytes: b.sent.then_some(b.min),
                max_bytes: b.sent.then_some(b.max),
                keyframe_message_mean_bytes: b.keyframe_mean,
                amortised_bytes_with_keyframes: b.sent.then_some(b.amortised),
            },
        );
    }
    bytes_json
}
