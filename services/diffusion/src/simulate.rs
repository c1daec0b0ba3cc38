//! `diffusion simulate`: Monte-Carlo runs of a scenario, with a progress bar, and the three
//! output files of the contract (docs/contract.md): `msd.csv`, `summary.json`, `msd.png`, plus
//! `msd_vs_bits.png` (MSD against the payload bits a node sent: the frontier). When the
//! scenario has a `full` scheme, every scheme's summary also says how many iterations and bits
//! it needs to come within 1 dB of `full`'s steady state. Under an `[attack]`, the curves,
//! the plots and the frontier are the honest nodes' (the compromised nodes' own estimates say
//! nothing of the defence), and the summary gives both.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use diffusion_estimator::analysis::{SchemeAnalysis, analyze_scheme};
use diffusion_estimator::scheme::{SchemeKind, SchemeLevel};
use diffusion_estimator::sim::{
    SimOutput, cumulative_payload_bits, db, iterations_to_within_1db_of, simulate, summarize,
};
use diffusion_estimator::{ConfigError, Scenario};
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::BTreeMap;

use crate::summary::{
    AttackSummary, ExclusionsSummary, ResilienceSummary, SchemeSummary, Summary, ToFull, finite,
};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Built-in scenario (paper-fig3, paper-fig4, frontier, frontier-tracking, frontier-rgg,
    /// resilience) or a scenario TOML file.
    #[arg(long, default_value = "paper-fig3")]
    scenario: String,
    /// Iterations per trial (default: the scenario's).
    #[arg(long)]
    iterations: Option<u64>,
    /// Monte-Carlo trials (default: the scenario's).
    #[arg(long)]
    trials: Option<u64>,
    /// Seed of trial 0; trial r uses seed + r (default: the scenario's).
    #[arg(long)]
    seed: Option<u64>,
    /// Output directory (default: out/<scenario name>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// No progress bar and no table on stdout.
    #[arg(long)]
    quiet: bool,
}

pub fn run(args: Args) -> Result<()> {
    let mut scenario = Scenario::load(&args.scenario)?;
    if let Some(t) = args.iterations {
        if t == 0 {
            return Err(ConfigError::out_of_range("--iterations", "at least 1", 0).into());
        }
        scenario.iterations = t;
    }
    if let Some(r) = args.trials {
        if r == 0 {
            return Err(ConfigError::out_of_range("--trials", "at least 1", 0).into());
        }
        scenario.trials = r;
    }
    if let Some(s) = args.seed {
        scenario.seed = s;
    }
    let out = args
        .out
        .unwrap_or_else(|| Path::new("out").join(&scenario.name));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;

    let analyses: Vec<SchemeAnalysis> = scenario
        .schemes
        .iter()
        .map(|spec| analyze_scheme(&scenario.weights, &scenario.data, spec))
        .collect();
    for (spec, a) in scenario.schemes.iter().zip(&analyses) {
        if !a.mean_stable {
            eprintln!(
                "warning: {} is not mean-stable (spectral radius {:.4}); its MSD may diverge",
                spec.label, a.spectral_radius
            );
        }
    }

    let total = scenario.trials * scenario.iterations;
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total)
    };
    bar.set_style(
        ProgressStyle::with_template("{spinner} {msg} [{bar:30}] {percent}% ({eta} left)")?
            .progress_chars("=> "),
    );
    bar.set_message(format!(
        "simulating {} ({} trials)",
        scenario.name, scenario.trials
    ));
    let pool = {
        let mut b = rayon::ThreadPoolBuilder::new();
        if let Some(n) = args.threads {
            b = b.num_threads(n);
        }
        b.build().context("cannot start worker threads")?
    };
    let started = Instant::now();
    let output = pool.install(|| simulate(&scenario, &|k| bar.inc(k)));
    let seconds = started.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let (output, all_nodes) = honest_view(&scenario, output);

    write_csv(&out.join("msd.csv"), &output)?;
    let summary = summary(&scenario, &analyses, &output, &all_nodes);
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_string_pretty(&summary)? + "\n",
    )
    .with_context(|| format!("cannot write {}", out.join("summary.json").display()))?;
    let title = match &scenario.attack {
        Some(_) => format!("{} (honest nodes)", scenario.name),
        None => scenario.name.clone(),
    };
    crate::plot::msd_png(&out.join("msd.png"), &title, &output)?;
    let bits: Vec<Vec<f64>> = scenario
        .schemes
        .iter()
        .map(|spec| {
            (1..=output.iterations)
                .map(|t| cumulative_payload_bits(spec.kind, scenario.dimension(), t) as f64)
                .collect()
        })
        .collect();
    crate::plot::msd_vs_bits_png(
        &out.join("msd_vs_bits.png"),
        &title,
        &output,
        &bits,
        full_steady_state(&scenario, &output),
    )?;

    let node_iterations = scenario.nodes() as f64 * total as f64 * scenario.schemes.len() as f64;
    if !args.quiet {
        print!("{}", table(&scenario, &summary));
        println!(
            "wrote {}/{{msd.csv,summary.json,msd.png,msd_vs_bits.png}}",
            out.display()
        );
    }
    eprintln!(
        "simulated {node_iterations:.0} node-iterations in {seconds:.2} s ({:.3e} node-iterations/s)",
        node_iterations / seconds
    );
    Ok(())
}

/// What the outputs show: the honest nodes' curves (the network's without an attack), and the
/// network's curves over every node beside them.
fn honest_view(scenario: &Scenario, mut output: SimOutput) -> (SimOutput, Vec<Vec<f64>>) {
    if scenario.attack.is_none() {
        let all = output.msd.clone();
        return (output, all);
    }
    let all = std::mem::replace(&mut output.msd, output.honest_msd.clone());
    (output, all)
}

fn write_csv(path: &Path, output: &SimOutput) -> Result<()> {
    let mut text =
        String::with_capacity(output.iterations as usize * 16 * (output.labels.len() + 1));
    text.push_str("iteration");
    for label in &output.labels {
        text.push(',');
        text.push_str(label);
    }
    text.push('\n');
    for t in 0..output.iterations as usize {
        let _ = write!(text, "{}", t + 1);
        for curve in &output.msd {
            let _ = write!(text, ",{:.6}", db(curve[t]));
        }
        text.push('\n');
    }
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// The steady state (dB) of the scenario's first `full` scheme, the frontier's reference.
fn full_steady_state(scenario: &Scenario, output: &SimOutput) -> Option<f64> {
    scenario
        .schemes
        .iter()
        .zip(&output.msd)
        .find(|(spec, _)| spec.kind == SchemeKind::Full)
        .map(|(_, curve)| summarize(curve).steady_state_msd_db)
        .filter(|x| x.is_finite())
}

/// `summary.json`. `output` holds the honest nodes' curves, `all_nodes` the network's.
fn summary(
    scenario: &Scenario,
    analyses: &[SchemeAnalysis],
    output: &SimOutput,
    all_nodes: &[Vec<f64>],
) -> Summary {
    let m = scenario.dimension();
    let full = full_steady_state(scenario, output);
    let full_iterations = scenario
        .schemes
        .iter()
        .zip(&output.msd)
        .find(|(spec, _)| spec.kind == SchemeKind::Full)
        .and_then(|(_, curve)| full.and_then(|level| iterations_to_within_1db_of(curve, level)));
    let mut schemes = BTreeMap::new();
    for (i, ((spec, curve), a)) in scenario
        .schemes
        .iter()
        .zip(&output.msd)
        .zip(analyses)
        .enumerate()
    {
        let honest = summarize(curve);
        let s = summarize(&all_nodes[i]);
        let level = SchemeLevel::of(spec.kind);
        let to_full = full.map(|level_db| {
            let t = iterations_to_within_1db_of(curve, level_db);
            ToFull {
                iterations_to_within_1db_of_full: t,
                payload_bits_to_within_1db_of_full: t
                    .map(|t| cumulative_payload_bits(spec.kind, m, t)),
                iterations_relative_to_full: t
                    .zip(full_iterations)
                    .map(|(t, f)| t as f64 / f.max(1) as f64),
            }
        });
        let resilient = spec.resilience.is_on();
        let e = &output.exclusions[i];
        let entry = SchemeSummary {
            scheme: spec.kind.name(),
            payload_bits_per_node_iteration: spec.kind.payload_bits(m),
            messages_per_node_iteration: spec.kind.messages_per_iteration(),
            steady_state_msd_db: finite(s.steady_state_msd_db),
            honest_steady_state_msd_db: finite(honest.steady_state_msd_db),
            final_msd_db: finite(s.final_msd_db),
            iterations_to_within_1db_of_steady_state: s.iterations_to_within_1db,
            mean_stable: a.mean_stable,
            spectral_radius: a.spectral_radius,
            mu: spec.mu.clone(),
            sigma: spec.sigma.clone(),
            projection_std: spec.projection_std,
            r: level.r,
            bits: level.bits,
            coords: level.coords,
            batch: level.batch,
            to_full,
            resilience: resilient.then(|| ResilienceSummary {
                exclude: spec.resilience.exclude,
                window: spec.resilience.window,
                margin: spec.resilience.margin(),
            }),
            exclusions: resilient.then(|| ExclusionsSummary {
                attacker_links_excluded: e.attacker_fraction(),
                honest_links_excluded: e.honest_fraction(),
                attacker_links: e.attacker_links,
                honest_links: e.honest_links,
            }),
            // the theory models every neighbour honest and every one combined
            theory_steady_state_msd_db: a
                .theory_steady_state_msd_db
                .filter(|_| scenario.attack.is_none() && !resilient),
        };
        schemes.insert(spec.label.clone(), entry);
    }
    Summary {
        scenario: scenario.name.clone(),
        attack: scenario.attack.as_ref().map(|a| AttackSummary {
            nodes: a.nodes.iter().map(|k| k + 1).collect(),
            model: a.model.name(),
            start: a.start,
            strength: a.strength,
            target: a.target.clone(),
        }),
        nodes: scenario.nodes(),
        dimension: scenario.dimension(),
        iterations: output.iterations,
        trials: output.trials,
        seed: scenario.seed,
        steady_state_window: Summary::STEADY_STATE_WINDOW,
        honest_nodes: Summary::HONEST_NODES,
        full_steady_state_msd_db: full,
        within_1db_of_full: Summary::WITHIN_1DB_OF_FULL,
        schemes,
    }
}

/// The summary as a table, schemes in scenario order.
fn table(scenario: &Scenario, summary: &Summary) -> String {
    let mut s = format!(
        "{:<36} {:>10} {:>12} {:>14} {:>10} {:>16} {:>14}\n",
        "scheme",
        "bits/iter",
        if scenario.attack.is_some() {
            "honest (dB)"
        } else {
            "steady (dB)"
        },
        "within 1 dB at",
        "theory",
        "to full+1dB (it)",
        "bits by then"
    );
    let num = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.2}"));
    let count = |v: Option<u64>| v.map_or("-".to_string(), |x| x.to_string());
    for label in scenario.labels() {
        let Some(e) = summary.schemes.get(&label) else {
            continue;
        };
        let steady = if scenario.attack.is_some() {
            e.honest_steady_state_msd_db
        } else {
            e.steady_state_msd_db
        };
        let to_full = e.to_full.as_ref();
        let _ = writeln!(
            s,
            "{:<36} {:>10} {:>12} {:>14} {:>10} {:>16} {:>14}",
            label,
            e.payload_bits_per_node_iteration,
            num(steady),
            count(e.iterations_to_within_1db_of_steady_state),
            num(e.theory_steady_state_msd_db),
            count(to_full.and_then(|f| f.iterations_to_within_1db_of_full)),
            count(to_full.and_then(|f| f.payload_bits_to_within_1db_of_full)),
        );
    }
    s
}
