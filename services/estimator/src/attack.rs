//! Attack models: what a compromised or broken node does, for red-team runs.
//!
//! Why here: the simulator, the in-process harness and a `diffusion node` started for
//! red-team testing must run the *same* attack, so that the resilience they show can be
//! compared number for number. An attacker is a pure function of its iteration, its honest
//! intermediate estimate and `w_o`, with its randomness drawn by random access from its own
//! stream, like every other random number here.
//!
//! Every model but `sensor` replaces what the node *broadcasts* from `start` on; the node
//! keeps its honest estimate for itself, and what it broadcasts goes through its scheme's
//! encoder like any update (a single-bit attacker sends bits):
//! * `falsify`: a state that starts at the honest estimate and moves toward a target `w_a`
//!   (default `-w_o`), closing the fraction `strength` (in `(0, 1]`) of the distance every
//!   iteration (`1`: at `w_a` from `start` on);
//! * `offset`: the honest estimate plus `strength` in every coordinate;
//! * `noise`: the honest estimate plus independent `N(0, strength^2)` per coordinate;
//! * `stuck`: the honest estimate of iteration `start`, forever;
//! * `sensor`: the node follows the protocol, but from `start` on its observation noise has
//!   `strength` times its variance (a broken sensor, not a liar).

use crate::error::ConfigError;
use crate::rng::{Domain, Stream};

/// The attack models (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AttackModel {
    Falsify,
    Offset,
    Noise,
    Stuck,
    Sensor,
}

impl AttackModel {
    pub const ALL: [Self; 5] = [
        Self::Falsify,
        Self::Offset,
        Self::Noise,
        Self::Stuck,
        Self::Sensor,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::Falsify => "falsify",
            Self::Offset => "offset",
            Self::Noise => "noise",
            Self::Stuck => "stuck",
            Self::Sensor => "sensor",
        }
    }

    pub fn parse(name: &str) -> Result<Self, ConfigError> {
        Self::ALL
            .into_iter()
            .find(|m| m.name() == name)
            .ok_or_else(|| {
                ConfigError::out_of_range(
                    "attack.model",
                    "one of falsify, offset, noise, stuck, sensor",
                    format!("`{name}`"),
                )
            })
    }
}

impl std::fmt::Display for AttackModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A checked attack: which nodes, how, from when.
#[derive(Debug, Clone, PartialEq)]
pub struct Attack {
    /// The compromised nodes (0-based, sorted, distinct, not all of the network).
    pub nodes: Vec<usize>,
    pub model: AttackModel,
    /// First iteration of the attack (1-based).
    pub start: u64,
    pub strength: f64,
    /// `falsify`'s `w_a` (`None`: `-w_o`).
    pub target: Option<Vec<f64>>,
}

impl Attack {
    /// Checks an attack on a network of `n` nodes and dimension `m`; `nodes` are 1-based, as
    /// users write them.
    pub fn new(
        nodes: &[usize],
        model: AttackModel,
        start: u64,
        strength: f64,
        target: Option<Vec<f64>>,
        n: usize,
        m: usize,
    ) -> Result<Self, ConfigError> {
        let mut ids: Vec<usize> = Vec::with_capacity(nodes.len());
        for &id in nodes {
            if !(1..=n).contains(&id) {
                return Err(ConfigError::out_of_range(
                    "attack.nodes",
                    "node ids in 1..=N",
                    id,
                ));
            }
            if ids.contains(&(id - 1)) {
                return Err(ConfigError::out_of_range(
                    "attack.nodes",
                    "distinct node ids",
                    format!("{id} twice"),
                ));
            }
            ids.push(id - 1);
        }
        ids.sort_unstable();
        if ids.is_empty() || ids.len() >= n {
            return Err(ConfigError::out_of_range(
                "attack.nodes",
                "at least one node and not all of them",
                format!("{} of {n}", ids.len()),
            ));
        }
        if start == 0 {
            return Err(ConfigError::out_of_range("attack.start", "at least 1", 0));
        }
        let ok = strength.is_finite()
            && match model {
                AttackModel::Falsify => strength > 0.0 && strength <= 1.0,
                AttackModel::Offset | AttackModel::Stuck => true,
                AttackModel::Noise | AttackModel::Sensor => strength > 0.0,
            };
        if !ok {
            let expected = match model {
                AttackModel::Falsify => "in (0, 1] for falsify",
                AttackModel::Noise | AttackModel::Sensor => "positive and finite",
                AttackModel::Offset | AttackModel::Stuck => "finite",
            };
            return Err(ConfigError::out_of_range(
                "attack.strength",
                expected,
                strength,
            ));
        }
        if let Some(t) = &target {
            if model != AttackModel::Falsify {
                return Err(ConfigError::out_of_range(
                    "attack.target",
                    "given only for model = \"falsify\"",
                    model,
                ));
            }
            if t.len() != m {
                return Err(ConfigError::WrongLength {
                    what: "attack.target".into(),
                    expected: m,
                    got: t.len(),
                });
            }
            if let Some(bad) = t.iter().find(|x| !x.is_finite()) {
                return Err(ConfigError::out_of_range("attack.target", "finite", bad));
            }
        }
        Ok(Self {
            nodes: ids,
            model,
            start,
            strength,
            target,
        })
    }

    /// Whether node `k` (0-based) is compromised.
    pub fn attacks(&self, k: usize) -> bool {
        self.nodes.binary_search(&k).is_ok()
    }

    /// The liar node `k` runs (`None` for an honest node, and for `sensor`, whose node does
    /// not lie), under the trial seed `seed`.
    pub fn attacker(&self, seed: u64, k: usize) -> Option<Attacker> {
        (self.attacks(k) && self.model != AttackModel::Sensor).then(|| Attacker::new(self, seed, k))
    }

    /// For a `sensor` attack on node `k`: the first corrupted iteration and the factor of its
    /// noise's standard deviation (`sqrt(strength)`).
    pub fn sensor(&self, k: usize) -> Option<(u64, f64)> {
        (self.attacks(k) && self.model == AttackModel::Sensor)
            .then(|| (self.start, self.strength.sqrt()))
    }
}

/// One lying node: what it broadcasts instead of its honest intermediate estimate.
#[derive(Debug, Clone)]
pub struct Attacker {
    model: AttackModel,
    start: u64,
    strength: f64,
    target: Option<Vec<f64>>,
    /// `falsify`'s moving state, `stuck`'s frozen one (empty until `start`).
    state: Vec<f64>,
    /// The iteration `state` was last moved at.
    at: u64,
    noise: Stream,
}

impl Attacker {
    fn new(attack: &Attack, seed: u64, k: usize) -> Self {
        Self {
            model: attack.model,
            start: attack.start,
            strength: attack.strength,
            target: attack.target.clone(),
            state: Vec::new(),
            at: 0,
            noise: Stream::new(seed, Domain::Attack, k as u64 + 1),
        }
    }

    /// Whether the node lies at iteration `t`.
    pub fn lies_at(&self, t: u64) -> bool {
        t >= self.start
    }

    /// What the node broadcasts at iteration `t`, given its honest intermediate estimate `phi`
    /// and the true `w_o`: written into `out` (length `m`) when it lies (returns `true`), left
    /// alone before `start` (returns `false`: send `phi`). Iterations are taken in order; a
    /// node that restarts mid-attack starts its `falsify` or `stuck` state again from its
    /// estimate of then.
    pub fn broadcast(&mut self, t: u64, phi: &[f64], w_o: &[f64], out: &mut [f64]) -> bool {
        if !self.lies_at(t) {
            return false;
        }
        let m = phi.len();
        match self.model {
            AttackModel::Falsify => {
                if self.state.len() != m {
                    self.state = phi.to_vec();
                }
                if t > self.at {
                    let s = self.strength;
                    for (j, x) in self.state.iter_mut().enumerate() {
                        let w_a = match &self.target {
                            Some(target) => target[j],
                            None => -w_o[j],
                        };
                        *x += s * (w_a - *x);
                    }
                    self.at = t;
                }
                out.copy_from_slice(&self.state);
            }
            AttackModel::Stuck => {
                if self.state.len() != m {
                    self.state = phi.to_vec();
                }
                out.copy_from_slice(&self.state);
            }
            AttackModel::Offset => {
                for (o, p) in out.iter_mut().zip(phi) {
                    *o = p + self.strength;
                }
            }
            AttackModel::Noise => {
                // m inverse-CDF normals per iteration, at a fixed offset: any t can be sought
                self.noise.seek_u64((t - 1).saturating_mul(m as u64));
                for (o, p) in out.iter_mut().zip(phi) {
                    *o = p + self.strength * self.noise.normal();
                }
            }
            AttackModel::Sensor => return false,
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn attack(model: AttackModel, strength: f64) -> Attack {
        Attack::new(&[2], model, 3, strength, None, 4, 2).unwrap()
    }

    #[test]
    fn attacks_are_checked() {
        let bad = [
            (
                Attack::new(&[], AttackModel::Offset, 1, 1.0, None, 4, 2),
                "at least one node",
            ),
            (
                Attack::new(&[1, 2, 3, 4], AttackModel::Offset, 1, 1.0, None, 4, 2),
                "not all",
            ),
            (
                Attack::new(&[5], AttackModel::Offset, 1, 1.0, None, 4, 2),
                "1..=N",
            ),
            (
                Attack::new(&[2, 2], AttackModel::Offset, 1, 1.0, None, 4, 2),
                "distinct",
            ),
            (
                Attack::new(&[2], AttackModel::Offset, 0, 1.0, None, 4, 2),
                "attack.start",
            ),
            (
                Attack::new(&[2], AttackModel::Falsify, 1, 1.5, None, 4, 2),
                "(0, 1]",
            ),
            (
                Attack::new(&[2], AttackModel::Noise, 1, 0.0, None, 4, 2),
                "positive",
            ),
            (
                Attack::new(&[2], AttackModel::Falsify, 1, 1.0, Some(vec![1.0]), 4, 2),
                "expected 2",
            ),
            (
                Attack::new(
                    &[2],
                    AttackModel::Offset,
                    1,
                    1.0,
                    Some(vec![1.0, 1.0]),
                    4,
                    2,
                ),
                "only for",
            ),
        ];
        for (result, want) in bad {
            let e = result.unwrap_err().to_string();
            assert!(e.contains(want), "{e:?} should contain {want:?}");
        }
        assert!(AttackModel::parse("bogus").is_err());
        let a = Attack::new(&[3, 1], AttackModel::Stuck, 1, 0.0, None, 4, 2).unwrap();
        assert_eq!(a.nodes, vec![0, 2]);
        assert!(a.attacks(2) && !a.attacks(1));
    }

    #[test]
    fn each_model_broadcasts_what_it_says() {
        let (w_o, phi, mut out) = ([1.0, -2.0], [0.9, -1.9], [0.0; 2]);
        for model in AttackModel::ALL {
            let a = attack(model, 0.5);
            if model == AttackModel::Sensor {
                assert!(a.attacker(1, 1).is_none());
                assert_eq!(a.sensor(1), Some((3, 0.5f64.sqrt())));
                continue;
            }
            let mut liar = a.attacker(1, 1).unwrap();
            assert!(
                !liar.broadcast(2, &phi, &w_o, &mut out),
                "{model} before start"
            );
            assert!(liar.broadcast(3, &phi, &w_o, &mut out));
            match model {
                AttackModel::Falsify => {
                    // half way from phi to -w_o, then half of the rest
                    let close = |a: [f64; 2], b: [f64; 2]| {
                        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
                    };
                    assert!(close(out, [-0.05, 0.05]), "{out:?}");
                    liar.broadcast(4, &phi, &w_o, &mut out);
                    assert!(close(out, [-0.525, 1.025]), "{out:?}");
                    liar.broadcast(4, &phi, &w_o, &mut out);
                    assert!(close(out, [-0.525, 1.025]), "once per t: {out:?}");
                }
                AttackModel::Offset => assert_eq!(out, [1.4, -1.4]),
                AttackModel::Stuck => {
                    liar.broadcast(9, &[5.0, 5.0], &w_o, &mut out);
                    assert_eq!(out, phi);
                }
                AttackModel::Noise => {
                    let first = out;
                    liar.broadcast(4, &phi, &w_o, &mut out);
                    assert_ne!(out, first);
                    // random access: iteration 3 again is the same draw
                    liar.broadcast(3, &phi, &w_o, &mut out);
                    assert_eq!(out, first);
                    // and another seed is another draw
                    let mut other = a.attacker(2, 1).unwrap();
                    other.broadcast(3, &phi, &w_o, &mut out);
                    assert_ne!(out, first);
                }
                AttackModel::Sensor => unreachable!(),
            }
        }
        assert!(
            attack(AttackModel::Offset, 1.0).attacker(1, 0).is_none(),
            "honest"
        );
    }

    #[test]
    fn falsify_reaches_a_given_target() {
        let a = Attack::new(
            &[1],
            AttackModel::Falsify,
            1,
            1.0,
            Some(vec![3.0, 4.0]),
            3,
            2,
        )
        .unwrap();
        let mut liar = a.attacker(7, 0).unwrap();
        let mut out = [0.0; 2];
        assert!(liar.broadcast(1, &[0.1, 0.2], &[1.0, 1.0], &mut out));
        assert_eq!(out, [3.0, 4.0]);
    }
}
