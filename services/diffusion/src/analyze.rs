//! `diffusion analyze`: mean stability and theory of every scheme of a scenario.

use std::collections::BTreeMap;

use anyhow::Result;
use diffusion_estimator::Scenario;
use diffusion_estimator::analysis::{SchemeAnalysis, analyze_scheme};
use serde::Serialize;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Built-in scenario (paper-fig3, paper-fig4, frontier, frontier-tracking, frontier-rgg,
    /// resilience) or
    /// a scenario TOML file.
    #[arg(long, default_value = "paper-fig3")]
    scenario: String,
}

pub fn run(args: Args) -> Result<()> {
    let scenario = Scenario::load(&args.scenario)?;
    println!("{}", serde_json::to_string_pretty(&report(&scenario))?);
    Ok(())
}

/// What `diffusion analyze` prints.
#[derive(Debug, Serialize)]
pub struct Report {
    pub scenario: String,
    pub nodes: usize,
    pub dimension: usize,
    /// By scheme label.
    pub schemes: BTreeMap<String, SchemeAnalysis>,
}

/// The analysis of every scheme, keyed by label.
pub fn report(scenario: &Scenario) -> Report {
    Report {
        scenario: scenario.name.clone(),
        nodes: scenario.nodes(),
        dimension: scenario.dimension(),
        schemes: scenario
            .schemes
            .iter()
            .map(|spec| {
                let a = analyze_scheme(&scenario.weights, &scenario.data, spec);
                (spec.label.clone(), a)
            })
            .collect(),
    }
}
