//! The figures of resilient diffusion, asserted on the simulator (the networked nodes run the
//! same core; the harness tests compare them with these).
//!
//! Every comparison runs on common random numbers (the same trial seeds with and without the
//! attack), and the steady state is the mean of the linear MSD over the last 10 % of
//! iterations and over the trials, so a 1 dB bound is far above the noise of the estimate
//! (about 0.05 dB at these trial counts).

use diffusion_estimator::Scenario;
use diffusion_estimator::attack::{Attack, AttackModel};
use diffusion_estimator::resilience::Resilience;
use diffusion_estimator::sim::{SimOutput, simulate, summarize};

/// Trials of the paper-network figures.
const TRIALS: u64 = 16;

/// The honest nodes' steady state (dB) of scheme `s`.
fn honest(out: &SimOutput, s: usize) -> f64 {
    summarize(&out.honest_msd[s]).steady_state_msd_db
}

fn run(scenario: &Scenario, attack: Option<Attack>) -> SimOutput {
    let mut s = scenario.clone();
    s.attack = attack;
    simulate(&s, &|_| {})
}

fn paper() -> Scenario {
    let mut s = Scenario::resilience();
    s.trials = TRIALS;
    s
}

/// Paper network, one `falsify` attacker, `F = 1`, `W = 100`, each of the four schemes and
/// every choice of the attacking node: resilient honest nodes within 1 dB of the same scheme
/// without any attack, and the attack costs the plain scheme at least 10 dB.
#[test]
fn one_falsify_attacker_anywhere_is_shrugged_off() {
    let s = paper();
    let base = run(&s, None);
    let template = s.attack.clone().expect("the built-in has an attack");
    let mut worst_resilient: f64 = f64::NEG_INFINITY;
    let mut least_damage: f64 = f64::INFINITY;
    for node in 1..=s.nodes() {
        let attack = Attack::new(
            &[node],
            AttackModel::Falsify,
            template.start,
            template.strength,
            None,
            s.nodes(),
            s.dimension(),
        )
        .unwrap();
        let out = run(&s, Some(attack));
        // schemes come in pairs: plain, then resilient
        for pair in 0..s.schemes.len() / 2 {
            let (plain, resilient) = (2 * pair, 2 * pair + 1);
            let reference = honest(&base, plain);
            let attacked = honest(&out, plain) - reference;
            let defended = honest(&out, resilient) - reference;
            println!(
                "attacker {node}: {:<28} no attack {reference:7.2} dB, attacked {:+6.2} dB, resilient {:+5.2} dB, attacker links excluded {:.4}, honest links excluded {:.4}",
                s.schemes[plain].label,
                attacked,
                defended,
                out.exclusions[resilient].attacker_fraction().unwrap(),
                out.exclusions[resilient].honest_fraction().unwrap(),
            );
            assert!(
                attacked >= 10.0,
                "attacker {node} costs {} only {attacked:.2} dB",
                s.schemes[plain].label
            );
            assert!(
                defended <= 1.0,
                "attacker {node}: resilient {} is {defended:.2} dB above no attack",
                s.schemes[plain].label
            );
            assert!(
                out.exclusions[plain].attacker_links == 0,
                "plain excludes nothing"
            );
            worst_resilient = worst_resilient.max(defended);
            least_damage = least_damage.min(attacked);
        }
    }
    println!(
        "worst resilient: {worst_resilient:+.2} dB; least damage without: {least_damage:+.2} dB"
    );
}

/// No attack: resilience on costs at most 0.5 dB of steady state and converges within 1 dB
/// of its steady state in at most 1.5 times the iterations.
#[test]
fn resilience_without_an_attack_costs_little() {
    let s = paper();
    let out = run(&s, None);
    for pair in 0..s.schemes.len() / 2 {
        let (plain, resilient) = (2 * pair, 2 * pair + 1);
        let (a, b) = (summarize(&out.msd[plain]), summarize(&out.msd[resilient]));
        let (ta, tb) = (
            a.iterations_to_within_1db.unwrap(),
            b.iterations_to_within_1db.unwrap(),
        );
        println!(
            "{:<28} off {:.2} dB in {ta} it, on {:.2} dB in {tb} it, honest links excluded {:.4}",
            s.schemes[plain].label,
            a.steady_state_msd_db,
            b.steady_state_msd_db,
            out.exclusions[resilient].honest_fraction().unwrap()
        );
        assert!(b.steady_state_msd_db - a.steady_state_msd_db <= 0.5);
        assert!(tb as f64 <= 1.5 * ta as f64, "{tb} against {ta}");
        assert_eq!(
            out.honest_msd[plain], out.msd[plain],
            "no attack: honest = all"
        );
    }
}

/// A broken sensor (noise variance times 1000) on any one node: the resilient honest nodes
/// within 1 dB of the run without the fault.
#[test]
fn a_broken_sensor_is_left_out() {
    let s = paper();
    let base = run(&s, None);
    for node in 1..=s.nodes() {
        let attack = Attack::new(
            &[node],
            AttackModel::Sensor,
            1,
            1000.0,
            None,
            s.nodes(),
            s.dimension(),
        )
        .unwrap();
        let out = run(&s, Some(attack));
        for pair in 0..s.schemes.len() / 2 {
            let (plain, resilient) = (2 * pair, 2 * pair + 1);
            let reference = honest(&base, plain);
            let defended = honest(&out, resilient) - reference;
            println!(
                "sensor {node}: {:<28} plain {:+6.2} dB, resilient {defended:+5.2} dB",
                s.schemes[plain].label,
                honest(&out, plain) - reference
            );
            assert!(defended <= 1.0, "sensor {node}: {defended:.2} dB");
        }
    }
}

/// Every model on node 3, the hub of the paper network (the worst place: its data is lost to
/// the honest nodes once it is left out, which alone costs the single-bit scheme about 1 dB,
/// as the falsify figures show): the resilient scheme never does worse than the plain one and
/// stays within 1.25 dB of no attack.
#[test]
fn every_attack_model_is_handled() {
    let s = paper();
    let base = run(&s, None);
    for (model, strength) in [
        (AttackModel::Offset, 1.0),
        (AttackModel::Noise, 1.0),
        (AttackModel::Stuck, 0.0),
        (AttackModel::Falsify, 0.01),
    ] {
        // stuck from the first iteration: a node that never learns
        let start = if model == AttackModel::Stuck { 1 } else { 500 };
        let attack =
            Attack::new(&[3], model, start, strength, None, s.nodes(), s.dimension()).unwrap();
        let out = run(&s, Some(attack));
        for pair in 0..s.schemes.len() / 2 {
            let (plain, resilient) = (2 * pair, 2 * pair + 1);
            let reference = honest(&base, plain);
            let defended = honest(&out, resilient) - reference;
            println!(
                "{model} {strength}: {:<28} plain {:+6.2} dB, resilient {defended:+5.2} dB",
                s.schemes[plain].label,
                honest(&out, plain) - reference
            );
            let undefended = honest(&out, plain) - reference;
            assert!(
                defended <= undefended + 0.1,
                "{model}: {defended:.2} against {undefended:.2} dB"
            );
            assert!(defended <= 1.25, "{model}: {defended:.2} dB");
        }
    }
}

/// 100-node random geometric network (`m = 10`), 4 attackers placed so that no honest node
/// has more than one among its neighbours, `F = 1`: honest nodes within 1 dB of no attack.
#[test]
fn a_large_network_with_four_attackers() {
    let mut s = Scenario::frontier_rgg();
    s.trials = 4;
    s.schemes.retain(|spec| {
        [
            "full",
            "reduced-dim-r1",
            "adaptive-single-bit",
            "quantized-differential-b2",
        ]
        .contains(&spec.label.as_str())
    });
    assert_eq!(s.schemes.len(), 4);
    let plain = s.schemes.clone();
    for spec in &plain {
        let mut r = spec.clone();
        r.label = format!("{}+resilient", spec.label);
        r.resilience = Resilience {
            exclude: 1,
            window: 100,
        };
        s.schemes.push(r);
    }
    // the attackers: by degree, each at least three hops from the others (no common neighbour)
    let t = &s.topology;
    let mut by_degree: Vec<usize> = (0..s.nodes()).collect();
    by_degree.sort_by_key(|&k| std::cmp::Reverse(t.neighbours(k).len()));
    let mut attackers: Vec<usize> = Vec::new();
    for k in by_degree {
        let near = |a: usize| {
            a == k || t.are_linked(a, k) || t.neighbours(a).iter().any(|&b| t.are_linked(b, k))
        };
        if attackers.len() < 4 && !attackers.iter().any(|&a| near(a)) {
            attackers.push(k);
        }
    }
    assert_eq!(attackers.len(), 4);
    for k in 0..s.nodes() {
        let among = t
            .neighbours(k)
            .iter()
            .filter(|b| attackers.contains(b))
            .count();
        assert!(
            attackers.contains(&k) || among <= 1,
            "node {} sees {among}",
            k + 1
        );
    }
    let ids: Vec<usize> = attackers.iter().map(|k| k + 1).collect();
    let honest_degrees = (0..s.nodes())
        .filter(|k| !attackers.contains(k))
        .map(|k| (k, t.neighbours(k).len()));
    Resilience {
        exclude: 1,
        window: 100,
    }
    .check(honest_degrees)
    .expect("F = 1 is valid on this graph");
    let attack = Attack::new(
        &ids,
        AttackModel::Falsify,
        500,
        1.0,
        None,
        s.nodes(),
        s.dimension(),
    )
    .unwrap();
    let base = run(&s, None);
    let out = run(&s, Some(attack));
    let n = plain.len();
    for (i, spec) in plain.iter().enumerate() {
        let reference = honest(&base, i);
        let attacked = honest(&out, i) - reference;
        let defended = honest(&out, n + i) - reference;
        println!(
            "rgg-100, attackers {ids:?}: {:<28} no attack {reference:7.2} dB, attacked {attacked:+6.2} dB, resilient {defended:+5.2} dB",
            spec.label
        );
        assert!(attacked >= 10.0, "{}: {attacked:.2}", spec.label);
        assert!(defended <= 1.0, "{}: {defended:.2}", spec.label);
    }
}
