//! The measurements of `netbench`: the warm-up, then per repeat the ping-pong, every scheme in
//! lockstep for N and 2N rounds and, with `--tls`, every scheme over a plaintext and a TLS router.

use std::path::Path;
use std::sync::Arc;

use anyhow::Result;
use diffusion_estimator::Scenario;

use crate::args::Args;
use crate::{lockstep, pingpong, routed};

/// The lockstep figures of one scheme in one repeat.
#[derive(Debug, Clone)]
pub(crate) struct SchemeRepeat {
    pub(crate) single: lockstep::Run,
    pub(crate) double: lockstep::Run,
}

impl SchemeRepeat {
    /// `N / (wall(2N) - wall(N))` of this repeat; `None` when the noise made the difference
    /// non-positive.
    pub(crate) fn wall_diff_rate(&self) -> Option<f64> {
        let d = self.double.wall.as_secs_f64() - self.single.wall.as_secs_f64();
        (d > 0.0).then(|| (self.double.rounds - self.single.rounds) as f64 / d)
    }
}

/// The figures of one repeat: the ping-pong, then every scheme.
pub(crate) struct Repeat {
    pub(crate) ping: pingpong::PingPong,
    pub(crate) schemes: Vec<SchemeRepeat>,
    /// With `--tls`, per scheme: `(plaintext, TLS)` over a router, 2N rounds each.
    pub(crate) routed: Vec<(lockstep::Run, lockstep::Run)>,
}

/// The warm-up (not counted), then the `--repeat` repeats of every measurement.
pub(crate) async fn measure(
    args: &Args,
    scenario: &Arc<Scenario>,
    schemes: &[usize],
    sessions: &[zenoh::Session],
    pair: &[zenoh::Session],
    certs: Option<&Path>,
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
