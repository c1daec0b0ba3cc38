//! `netbench`: networked benchmarks of diffusion-net, all measured in one process and one run
//! (this machine is shared and its speed drifts, so every figure that is compared is measured
//! beside its baseline):
//!
//! 1. lockstep rounds per second of the paper's 7-node network, one zenoh session per node on
//!    loopback TCP (a clique, multicast off), each node running `diffusion_node::run_node`.
//!    The rounds are timed from the inside by a subscriber to the nodes' telemetry (published
//!    after every round): from every node past round 1 to every node past the last round, so
//!    the startup (each node waits for its neighbours' liveliness) and the final linger are
//!    left out. Cross-check from the outside: every scheme runs `N` and `2N` rounds and
//!    `N / (wall(2N) - wall(N))` cancels the startup (of the least disturbed runs: the
//!    difference of one repeat's two walls is too noisy on its own);
//! 2. zenoh's own round trip on the same setup (sequential ping-pong, small payload), the
//!    baseline of the ratio `lockstep rounds/s ÷ ping-pong round trips/s`;
//! 3. encoded bytes per update of every scheme of paper-fig3 and paper-fig4, on real payloads
//!    of `NodeCore` at real seq values, with and without the periodic keyframes.
//!
//! 4. with `--tls`, the price of transport security: every scheme in lockstep over a router
//!    with the nodes its clients, plaintext TCP against what a secured deployment runs (mutual
//!    TLS with each node's certificate, the router enforcing the network's ACL), paired in
//!    each repeat (the order alternates), `TLS rounds/s ÷ plaintext rounds/s`.
//!
//! Each of the `R` repeats measures the ping-pong and then every scheme, so the figures of one
//! repeat are paired; the summary gives the best of the `R` repeats (the fastest, the least
//! disturbed by the machine) and their ratio, and the median over the repeats of the paired
//! ratios.

mod bytes;
mod lockstep;
mod net;
mod pingpong;
mod routed;

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Parser;
use diffusion_estimator::Scenario;
use serde_json::{Value, json};

#[derive(Debug, Parser)]
#[command(
    name = "netbench",
    about = "Lockstep rounds/s of the paper network over zenoh against zenoh's ping-pong, and encoded bytes per update"
)]
struct Args {
    /// Lockstep rounds N: every scheme runs N and 2N rounds, rate = N / (wall(2N) - wall(N)).
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..))]
    rounds: u64,
    /// Repeats of the whole measurement (ping-pong, then every scheme); best and median reported.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..))]
    repeat: u64,
    /// Schemes of paper-fig3 to run in lockstep (labels, comma-separated).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "full,reduced-dim-r1,single-bit-sign,single-bit-projection"
    )]
    schemes: Vec<String>,
    /// Sequential ping-pong round trips per repeat.
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(1..))]
    pings: u64,
    /// Ping payload in bytes (12: a single-bit update).
    #[arg(long, default_value_t = 12, value_parser = clap::value_parser!(u64).range(8..=65536))]
    ping_bytes: u64,
    /// Iterations (seq 1..=T) over which the encoded bytes are averaged.
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(1..))]
    bytes_iterations: u64,
    /// Keyframe period of the stateful schemes for the amortised bytes (the node's default).
    #[arg(long, default_value_t = 100)]
    keyframe_every: u64,
    /// Trial seed of the scenarios.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Also run every scheme over a router, plaintext and mutual TLS + ACL, and report the
    /// ratio of their rounds/s (each repeat pairs the two).
    #[arg(long)]
    tls: bool,
    /// Also write every figure as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// How the nodes reach zenoh: `per-node`, one peer session per node in a TCP clique (one
    /// process per node, as deployed), or `shared`, every node on one session (what `diffusion
    /// run` does in-process: zenoh delivers between them without TCP, and routes everything
    /// to outside clients).
    #[arg(long, value_enum, default_value_t = Sessions::PerNode)]
    sessions: Sessions,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Sessions {
    PerNode,
    Shared,
}

/// The lockstep figures of one scheme in one repeat.
#[derive(Debug, Clone)]
struct SchemeRepeat {
    single: lockstep::Run,
    double: lockstep::Run,
}

impl SchemeRepeat {
    /// `N / (wall(2N) - wall(N))` of this repeat; `None` when the noise made the difference
    /// non-positive.
    fn wall_diff_rate(&self) -> Option<f64> {
        let d = self.double.wall.as_secs_f64() - self.single.wall.as_secs_f64();
        (d > 0.0).then(|| (self.double.rounds - self.single.rounds) as f64 / d)
    }
}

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

struct Repeat {
    ping: pingpong::PingPong,
    schemes: Vec<SchemeRepeat>,
    /// With `--tls`, per scheme: `(plaintext, TLS)` over a router, 2N rounds each.
    routed: Vec<(lockstep::Run, lockstep::Run)>,
}

fn median(mut v: Vec<f64>) -> Option<f64> {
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

fn best(v: &[f64]) -> Option<f64> {
    v.iter().copied().max_by(f64::total_cmp)
}

fn fmt_opt(x: Option<f64>, f: impl Fn(f64) -> String) -> String {
    x.map_or_else(|| "n/a".to_string(), f)
}

fn micros(d: Duration) -> f64 {
    d.as_secs_f64() * 1e6
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> ExitCode {
    let args = Args::parse();
    let fig3 = Arc::new(Scenario::paper_fig3());
    // bad input exits with 2, like the other binaries of the project
    let schemes = match resolve(&fig3, &args.schemes) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(2);
        }
    };
    match run(args, fig3, schemes).await {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// The indices of the schemes labelled `labels` in `scenario`.
fn resolve(scenario: &Scenario, labels: &[String]) -> Result<Vec<usize>> {
    labels
        .iter()
        .map(|label| {
            let Some(i) = scenario.schemes.iter().position(|s| &s.label == label) else {
                bail!(
                    "unknown scheme {label:?} (paper-fig3 has {})",
                    scenario.labels().join(", ")
                );
            };
            Ok(i)
        })
        .collect()
}

async fn run(args: Args, fig3: Arc<Scenario>, schemes: Vec<usize>) -> Result<()> {
    let fig4 = Scenario::paper_fig4();

    // 3. bytes: no network, deterministic, done first
    let mut rows = Vec::new();
    let mut seen = Vec::new();
    for scenario in [&*fig3, &fig4] {
        for (i, s) in scenario.schemes.iter().enumerate() {
            if seen.contains(&s.label) {
                continue;
            }
            seen.push(s.label.clone());
            rows.push(
                bytes::measure(
                    scenario,
                    i,
                    args.seed,
                    args.bytes_iterations,
                    args.keyframe_every,
                )
                .with_context(|| format!("bytes of {}", s.label))?,
            );
        }
    }
    // the order of docs/algorithms.md's table: full, reduced-dim r = 1.., single-bit, then nothing sent
    let rank = |label: &str| {
        [
            "full",
            "reduced-dim",
            "single-bit-sign",
            "single-bit-projection",
        ]
        .iter()
        .position(|p| label.starts_with(p))
        .unwrap_or(4)
    };
    rows.sort_by_key(|r| (rank(&r.label), r.payload_bits));

    // 1 and 2: the network
    let n = fig3.nodes();
    eprintln!("netbench: opening {n} + 2 zenoh sessions on loopback");
    let sessions = net::clique(n).await?;
    let pair_sessions = match net::clique(2).await {
        Ok(s) => s,
        Err(e) => {
            net::close_all(sessions).await;
            return Err(e);
        }
    };
    let certs = if args.tls {
        let dir = std::env::temp_dir().join(format!("netbench-certs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        diffusion_security::generate(&dir, &diffusion_security::CertOptions::new(n, "netbench"))
            .context("generating the benchmark's certificates")?;
        Some(dir)
    } else {
        None
    };
    // shared: every node on the first session of the clique (the others idle)
    let node_sessions = match args.sessions {
        Sessions::PerNode => sessions.clone(),
        Sessions::Shared => vec![sessions[0].clone(); n],
    };
    let measured = measure(
        &args,
        &fig3,
        &schemes,
        &node_sessions,
        &pair_sessions,
        certs.as_deref(),
    )
    .await;
    if let Some(dir) = &certs {
        let _ = std::fs::remove_dir_all(dir);
    }
    net::close_all(sessions).await;
    net::close_all(pair_sessions).await;
    let repeats = measured?;

    let report = report(&args, &fig3, &schemes, &repeats, &rows);
    if let Some(path) = &args.json {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        std::fs::write(path, serde_json::to_string_pretty(&report)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
        eprintln!("netbench: wrote {}", path.display());
    }
    Ok(())
}

async fn measure(
    args: &Args,
    scenario: &Arc<Scenario>,
    schemes: &[usize],
    sessions: &[zenoh::Session],
    pair: &[zenoh::Session],
    certs: Option<&std::path::Path>,
) -> Result<Vec<Repeat>> {
    let stamp = std::process::id();
    let mut ping = pingpong::Pair::declare(
        &pair[0],
        &pair[1],
        &format!("netbench/{stamp}"),
        args.ping_bytes as usize,
    )
    .await?;
    // warm-up, not counted: connections, allocations, caches
    ping.measure(args.pings.min(1000)).await?;
    if let Some(&s) = schemes.first() {
        eprintln!("netbench: warm-up lockstep run");
        lockstep::run(
            sessions,
            scenario,
            s,
            args.seed,
            args.rounds.min(100),
            &format!("netbench-{stamp}-warmup"),
        )
        .await?;
    }
    let mut repeats = Vec::new();
    for r in 1..=args.repeat {
        eprintln!("netbench: repeat {r}/{}: ping-pong", args.repeat);
        let p = ping.measure(args.pings).await?;
        let mut per_scheme = Vec::new();
        for &s in schemes {
            let label = &scenario.schemes[s].label;
            let mut runs = Vec::new();
            for rounds in [args.rounds, 2 * args.rounds] {
                eprintln!(
                    "netbench: repeat {r}/{}: {label}, {rounds} rounds",
                    args.repeat
                );
                let network = format!("netbench-{stamp}-r{r}-{label}-{rounds}");
                runs.push(lockstep::run(sessions, scenario, s, args.seed, rounds, &network).await?);
            }
            let double = runs.pop().expect("two runs");
            let single = runs.pop().expect("two runs");
            per_scheme.push(SchemeRepeat { single, double });
        }
        let mut routed = Vec::new();
        if let Some(dir) = certs {
            for &s in schemes {
                let label = &scenario.schemes[s].label;
                let rounds = 2 * args.rounds;
                // alternate which goes first, so that a drift of the machine favours neither
                let order = if r % 2 == 1 {
                    [false, true]
                } else {
                    [true, false]
                };
                let (mut plain, mut tls) = (None, None);
                for secured in order {
                    let what = if secured { "tls" } else { "tcp" };
                    eprintln!(
                        "netbench: repeat {r}/{}: {label} over a {what} router, {rounds} rounds",
                        args.repeat
                    );
                    let network = format!("netbench-{stamp}-r{r}-{label}-routed-{what}");
                    let deployment =
                        routed::open(scenario.nodes(), &network, secured.then_some(dir)).await?;
                    let run = lockstep::run(
                        &deployment.clients,
                        scenario,
                        s,
                        args.seed,
                        rounds,
                        &network,
                    )
                    .await;
                    deployment.close().await;
                    let run = run?;
                    if secured {
                        tls = Some(run);
                    } else {
                        plain = Some(run);
                    }
                }
                routed.push((plain.expect("ran"), tls.expect("ran")));
            }
        }
        repeats.push(Repeat {
            ping: p,
            schemes: per_scheme,
            routed,
        });
    }
    Ok(repeats)
}

/// Prints the tables and returns the JSON document.
fn report(
    args: &Args,
    scenario: &Scenario,
    schemes: &[usize],
    repeats: &[Repeat],
    rows: &[bytes::Bytes],
) -> Value {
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
    let mut scheme_json = serde_json::Map::new();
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
            raw.push(json!({
                "repeat": i + 1,
                "wall_secs_n": wall_n,
                "wall_secs_2n": wall_2n,
                "telemetry_rounds_per_sec": obs,
                "wall_diff_rounds_per_sec": diff,
                "resyncs": resyncs,
                "updates_dropped": sr.single.updates_dropped + sr.double.updates_dropped,
                "encoded_bytes_sent_2n": sr.double.encoded_bytes_sent,
                "ping_pong_round_trips_per_sec": x.ping.rate(),
                "ratio_to_ping_pong": ratio,
            }));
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
            json!({
                "best_rounds_per_sec": row.best,
                "median_rounds_per_sec": row.median,
                "wall_diff_rounds_per_sec_of_min_walls": row.min_wall_diff,
                "median_wall_diff_rounds_per_sec": row.median_wall_diff,
                "median_secs_to_all_past_round_1": row.to_first_secs,
                "median_secs_after_all_past_last_round": row.after_last_secs,
                "ratio_best_to_best_ping_pong": row.ratio,
                "median_paired_ratio": row.paired,
                "repeats": raw,
            }),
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
    let mut bytes_json = serde_json::Map::new();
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
            json!({
                "sent": b.sent,
                "stateful": b.stateful,
                "payload_bits": b.payload_bits,
                "updates": b.updates,
                "mean_bytes": b.sent.then_some(b.mean),
                "min_bytes": b.sent.then_some(b.min),
                "max_bytes": b.sent.then_some(b.max),
                "keyframe_message_mean_bytes": b.keyframe_mean,
                "amortised_bytes_with_keyframes": b.sent.then_some(b.amortised),
            }),
        );
    }

    let tls_json = tls_report(scenario, schemes, repeats, n_rounds);

    json!({
        "tls": tls_json,
        "settings": {
            "scenario": scenario.name,
            "nodes": scenario.nodes(),
            "sessions": match args.sessions {
                Sessions::PerNode => "per-node",
                Sessions::Shared => "shared",
            },
            "rounds_n": n_rounds,
            "rounds_2n": 2 * n_rounds,
            "repeats": r,
            "pings": args.pings,
            "ping_bytes": args.ping_bytes,
            "bytes_iterations": args.bytes_iterations,
            "keyframe_every": args.keyframe_every,
            "seed": args.seed,
            "method": "rounds/s = (2N-1) rounds timed inside the 2N run by a telemetry subscriber (startup and linger excluded); wall diff = N / (wall(2N) - wall(N)); best = fastest of the repeats; paired ratio = per repeat, telemetry rounds/s ÷ that repeat's ping-pong rt/s",
        },
        "ping_pong": {
            "best_round_trips_per_sec": ping_best,
            "median_round_trips_per_sec": ping_median,
            "repeats": repeats.iter().map(|x| json!({
                "round_trips_per_sec": x.ping.rate(),
                "round_trips": x.ping.round_trips,
                "lost": x.ping.lost,
                "median_micros": micros(x.ping.median),
                "p99_micros": micros(x.ping.p99),
                "payload_bytes": x.ping.payload_bytes,
            })).collect::<Vec<_>>(),
        },
        "lockstep": scheme_json,
        "bytes_per_update": bytes_json,
    })
}

/// With `--tls`: the routed plaintext and TLS runs, their paired ratios (`Null` without).
fn tls_report(scenario: &Scenario, schemes: &[usize], repeats: &[Repeat], n_rounds: u64) -> Value {
    if repeats.iter().all(|x| x.routed.is_empty()) {
        return Value::Null;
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
    let mut out = serde_json::Map::new();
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
            raw.push(json!({
                "repeat": i + 1,
                "plaintext_rounds_per_sec": p,
                "tls_rounds_per_sec": t,
                "ratio": ratio,
                "resyncs": plain.resyncs + tls.resyncs,
            }));
        }
        let row = (
            label.clone(),
            best(&plain_rates),
            best(&tls_rates),
            median(ratios),
        );
        out.insert(
            label.clone(),
            json!({
                "best_plaintext_rounds_per_sec": row.1,
                "best_tls_rounds_per_sec": row.2,
                "ratio_best_tls_to_best_plaintext": row.1.zip(row.2).map(|(p, t)| t / p),
                "median_paired_ratio": row.3,
                "repeats": raw,
            }),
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
    Value::Object(out)
}
