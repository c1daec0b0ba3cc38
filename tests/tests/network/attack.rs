//! Red team over zenoh: one node of the paper network runs each attack model (through its
//! scheme's encoder, as `diffusion node --red-team-attack` does) and the honest nodes run the
//! resilient combination. In lockstep the networked nodes compute exactly what the simulator
//! computes for the same seed, so the honest nodes' MSD is the simulator's figure (not merely
//! within 1 dB of it), and every neighbour of the attacker has left it out by the end.

use std::sync::Arc;
use std::time::Duration;

use diffusion_estimator::Scenario;
use diffusion_estimator::attack::{Attack, AttackModel};
use diffusion_estimator::sim::{Trial, db};
use diffusion_harness::{Harness, HarnessConfig, scheme_index};
use diffusion_node::Mode;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_attack_model_over_zenoh_equals_the_simulator_and_is_left_out() {
    let _serial = diffusion_harness::one_at_a_time().await;
    let (seed, iterations, attacker) = (4, 600, 3);
    let label = "adaptive-single-bit+resilient";
    for (model, strength) in [
        (AttackModel::Falsify, 1.0),
        (AttackModel::Offset, 1.0),
        // N(0, 1) per coordinate hardly moves a 1-bit replica (the simulator: +0.8 dB without
        // any defence); N(0, 25) does
        (AttackModel::Noise, 5.0),
        (AttackModel::Stuck, 0.0),
        (AttackModel::Sensor, 1000.0),
    ] {
        let mut scenario = Scenario::resilience();
        // stuck from the first iteration: a node that never learns (stuck at iteration 100,
        // half converged, it costs little and is left out only now and then)
        let start = if model == AttackModel::Stuck { 1 } else { 100 };
        scenario.attack =
            Some(Attack::new(&[attacker], model, start, strength, None, 7, 6).unwrap());
        let scenario = Arc::new(scenario);
        let scheme = scheme_index(&scenario, label).expect("a scheme of the scenario");
        let mut trial = Trial::new(&scenario, seed);
        trial.run(iterations);
        let mut config =
            HarnessConfig::new(format!("attack-{model}"), scenario.clone(), scheme, seed);
        config.mode = Mode::Lockstep;
        config.iterations = Some(iterations);
        config.red_team = true;
        let harness = Harness::start(config).await.expect("harness starts");
        harness
            .wait_finished(Duration::from_secs(60))
            .await
            .expect("every node does its rounds");
        let reports = harness.stop().await.expect("clean stop");
        let target = trial.target();
        let mut honest = 0.0;
        for r in &reports {
            assert_eq!(r.iterations, iterations);
            assert_eq!(
                &r.estimate[..],
                trial.network(scheme).estimate(r.index),
                "{model}: node {}",
                r.index + 1
            );
            assert_eq!(r.compromised, r.index + 1 == attacker, "{model}");
            if r.index + 1 != attacker {
                honest += r
                    .estimate
                    .iter()
                    .zip(target)
                    .map(|(a, b)| (a - b).powi(2))
                    .sum::<f64>();
            }
            if scenario.topology.are_linked(r.index, attacker - 1) {
                assert!(
                    r.excluded.contains(&(attacker - 1)),
                    "{model}: node {} still combines with the attacker ({:?})",
                    r.index + 1,
                    r.excluded
                );
                assert!(r.counters.exclusions > 0);
            }
        }
        let honest_db = db(honest / 6.0);
        let simulated = db(trial.honest_msd(scheme));
        println!(
            "{model}: honest nodes at {honest_db:.2} dB over zenoh, {simulated:.2} dB simulated"
        );
        assert!((honest_db - simulated).abs() < 1e-9, "{model}");
    }
}
