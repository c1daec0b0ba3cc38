//! The paper's experiment against the theory and against its own qualitative claims.
//! These run thousands of trial-iterations: run them with `--release` (the README's command).

use diffusion_estimator::Scenario;
use diffusion_estimator::analysis::analyze_scheme;
use diffusion_estimator::sim::{db, simulate, summarize};

/// Simulated steady-state MSD of `full` and `no-cooperation` agrees with the theory.
#[test]
fn steady_state_matches_theory() {
    let mut s = Scenario::paper_fig3();
    s.schemes
        .retain(|spec| spec.label == "full" || spec.label == "no-cooperation");
    s.iterations = 4000;
    s.trials = 200;
    let out = simulate(&s, &|_| {});
    for (spec, curve) in s.schemes.iter().zip(&out.msd) {
        let theory = analyze_scheme(&s.weights, &s.data, spec)
            .theory_steady_state_msd_db
            .unwrap();
        let sim = summarize(curve).steady_state_msd_db;
        println!(
            "{}: simulated {sim:.3} dB, theory {theory:.3} dB",
            spec.label
        );
        assert!(
            (sim - theory).abs() < 0.5,
            "{}: simulated {sim} dB vs theory {theory} dB",
            spec.label
        );
    }
}

/// Fig. 4: the more dimensions kept, the faster reduced-dim approaches full diffusion.
#[test]
fn more_dimensions_converge_faster() {
    let mut s = Scenario::paper_fig4();
    s.iterations = 400;
    s.trials = 100;
    let out = simulate(&s, &|_| {});
    let at_100: Vec<f64> = out.msd.iter().map(|c| db(c[99])).collect();
    println!("MSD at iteration 100: {at_100:?}");
    // columns: full, r1..r6
    for r in 1..6 {
        assert!(
            at_100[r + 1] < at_100[r] - 0.3,
            "r{} ({}) not below r{} ({})",
            r + 1,
            at_100[r + 1],
            r,
            at_100[r]
        );
    }
    assert!(
        at_100[0] <= at_100[6] + 0.3,
        "full ({}) should lead r6 ({})",
        at_100[0],
        at_100[6]
    );
}

/// Fig. 3: full, reduced-dim and single-bit-projection beat no-cooperation early on, and the
/// paper's settings leave no-cooperation lower at the end (docs/algorithms.md: report what you
/// measure). single-bit-sign with sigma = 0.01 is *slower* than no-cooperation early on (its
/// replicas move about 1e-3 per iteration), contrary to the paper's text.
#[test]
fn fig3_shape() {
    let mut s = Scenario::paper_fig3();
    s.iterations = 3000;
    s.trials = 60;
    let out = simulate(&s, &|_| {});
    let idx = |label: &str| out.labels.iter().position(|l| l == label).unwrap();
    let at = |label: &str, t: usize| db(out.msd[idx(label)][t - 1]);
    for label in ["full", "reduced-dim-r1", "single-bit-projection"] {
        assert!(at(label, 300) < at("no-cooperation", 300), "{label} at 300");
    }
    assert!(at("full", 200) < at("reduced-dim-r1", 200));
    assert!(at("no-cooperation", 3000) < at("full", 3000));
    assert!(at("single-bit-sign", 300) > at("no-cooperation", 300));
    assert!(at("single-bit-sign", 3000) < at("single-bit-sign", 300) - 5.0);
}
