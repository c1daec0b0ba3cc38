//! `diffusion analyze`: mean stability and theory of every scheme of a scenario.

use anyhow::Result;
use diffusion_estimator::Scenario;
use diffusion_estimator::analysis::analyze_scheme;
use serde_json::{Map, Value, json};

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

/// The analysis of every scheme, keyed by label.
pub fn report(scenario: &Scenario) -> Value {
    let mut schemes = Map::new();
    for spec in &scenario.schemes {
        let a = analyze_scheme(&scenario.weights, &scenario.data, spec);
        schemes.insert(
            spec.label.clone(),
            serde_json::to_value(a).unwrap_or(Value::Null),
        );
    }
    json!({
        "scenario": scenario.name,
        "nodes": scenario.nodes(),
        "dimension": scenario.dimension(),
        "schemes": schemes,
    })
}
