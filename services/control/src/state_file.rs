//! The control service's durable configuration: the version it runs, on disk, so that a
//! restart comes back to it instead of the network file's version 0.
//!
//! Why: the nodes keep running version N while the control service restarts (`restart:
//! unless-stopped`). Coming back on version 0 it showed the file's scheme in
//! `GET /v1/network`, built the next PATCH on it (a PATCH of `mu` alone silently reverted the
//! scheme), and handed version 0 to a node that restarted later while its neighbours ran N.
//!
//! **When it is written.** Every accepted version is written *before* it becomes current and
//! before it is distributed ([`crate::ControlState::change`]); a change whose version cannot
//! be written is refused (503 `state_unwritable`) and changes nothing. At start the service
//! loads the file; without one it writes its initial version, so that an unwritable state
//! directory is a start error, not a surprise at the first PATCH.
//!
//! **How.** JSON (a person can read it), in the API's own forms: the scheme as in `PATCH`
//! (`{"name": "reduced-dim", "r": 2}`), per-node `mu` and `sigma`, and the combination rule
//! as it was given (so `GET` shows `scaled-metropolis`, not 49 numbers, after a restart).
//! The bytes go to a temporary file in the same directory, which is synced, renamed over
//! the old file, and the directory synced: a crash leaves the old version or the new one,
//! never half of one. Loading validates like a PATCH (same function), so a file edited by
//! hand into an unstable configuration is refused too. A file that cannot be read, does not
//! parse, is for another network or fails validation is an error naming the file, and
//! nothing in it is overwritten.

use std::collections::BTreeSet;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use diffusion_estimator::Scenario;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::config::{Combination, NetworkConfig, ResilienceBody, SchemeBody, Versioned};
use crate::validate::{self, ValidConfig};

/// The format written; a file of another format is refused.
pub const FORMAT: u32 = 1;

/// Why the state file cannot be used. Every message names the file.
#[derive(Debug, Error)]
pub enum StateFileError {
    #[error("control state file {path}: cannot read it: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "control state file {path}: not a control state file ({reason}); it is left as it is: fix it, or move it away to start from the network file"
    )]
    Corrupt { path: PathBuf, reason: String },
    #[error(
        "control state file {path}: it is for network `{found}` with {found_nodes} nodes, this service runs `{expected}` with {expected_nodes}; it is left as it is"
    )]
    OtherNetwork {
        path: PathBuf,
        found: String,
        found_nodes: usize,
        expected: String,
        expected_nodes: usize,
    },
    #[error("control state file {path}: cannot write it: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// The file's contents.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct OnDisk {
    format: u32,
    network: String,
    nodes: usize,
    version: u64,
    scheme: SchemeBody,
    mu: Vec<f64>,
    sigma: Vec<f64>,
    projection_std: f64,
    combination: Combination,
    /// Absent in files written before the telemetry rate was part of a version (then the
    /// network file's rate, which those versions ran).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    telemetry_hz: Option<f64>,
    /// Absent in files written before the resilient combination (then off).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    resilience: Option<ResilienceBody>,
    /// Absent in files written before revocation, or when nothing is revoked.
    #[serde(default, skip_serializing_if = "BTreeSet::is_empty")]
    revoked: BTreeSet<String>,
}

/// Where the control service keeps its configuration, and for which network.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StateFile {
    path: PathBuf,
    network: String,
}

impl StateFile {
    /// The state file at `path` of network `network`.
    pub fn new(path: impl Into<PathBuf>, network: impl Into<String>) -> Self {
        Self {
            path: path.into(),
            network: network.into(),
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The stored version, validated against `scenario`; `None` when there is no file. A file
    /// written before the telemetry rate was part of a version runs `file_telemetry_hz`, the
    /// network file's.
    pub fn load(
        &self,
        scenario: &Arc<Scenario>,
        file_telemetry_hz: f64,
    ) -> Result<Option<Versioned<ValidConfig>>, StateFileError> {
        let text = match fs::read_to_string(&self.path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => {
                return Err(StateFileError::Read {
                    path: self.path.clone(),
                    source,
                });
            }
        };
        let corrupt = |reason: String| StateFileError::Corrupt {
            path: self.path.clone(),
            reason,
        };
        let disk: OnDisk = serde_json::from_str(&text).map_err(|e| corrupt(e.to_string()))?;
        if disk.format != FORMAT {
            return Err(corrupt(format!(
                "format {}, this version reads format {FORMAT}",
                disk.format
            )));
        }
        if disk.network != self.network || disk.nodes != scenario.nodes() {
            return Err(StateFileError::OtherNetwork {
                path: self.path.clone(),
                found: disk.network,
                found_nodes: disk.nodes,
                expected: self.network.clone(),
                expected_nodes: scenario.nodes(),
            });
        }
        let scheme = disk.scheme.kind().map_err(|e| corrupt(e.to_string()))?;
        let config = NetworkConfig {
            scheme,
            mu: disk.mu,
            sigma: disk.sigma,
            projection_std: disk.projection_std,
            combination: disk.combination,
            telemetry_hz: disk.telemetry_hz.unwrap_or(file_telemetry_hz),
            resilience: disk
                .resilience
                .map_or_else(Default::default, |r| r.resilience()),
            revoked: disk.revoked,
        };
        let config = validate::validate(config, scenario)
            .map_err(|e| corrupt(format!("version {}: {e}", disk.version)))?;
        Ok(Some(Versioned {
            version: disk.version,
            config,
        }))
    }

    /// Writes `v` in place of what the file held, atomically (module docs).
    pub fn save(&self, v: &Versioned<ValidConfig>) -> Result<(), StateFileError> {
        let c = v.config.config();
        let disk = OnDisk {
            format: FORMAT,
            network: self.network.clone(),
            nodes: v.config.nodes(),
            version: v.version,
            scheme: SchemeBody::of(c.scheme),
            mu: c.mu.clone(),
            sigma: c.sigma.clone(),
            projection_std: c.projection_std,
            combination: c.combination.clone(),
            telemetry_hz: Some(c.telemetry_hz),
            resilience: c
                .resilience
                .is_on()
                .then(|| ResilienceBody::of(c.resilience)),
            revoked: c.revoked.clone(),
        };
        let mut text = serde_json::to_string_pretty(&disk).map_err(|e| StateFileError::Write {
            path: self.path.clone(),
            source: std::io::Error::other(e),
        })?;
        text.push('\n');
        write_atomic(&self.path, text.as_bytes()).map_err(|source| StateFileError::Write {
            path: self.path.clone(),
            source,
        })
    }
}

/// `contents` to `path` through a synced temporary file in the same directory, a rename and
/// a sync of the directory.
fn write_atomic(path: &Path, contents: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp"));
    let written = (|| {
        let mut file = fs::File::create(&tmp)?;
        file.write_all(contents)?;
        file.sync_all()?;
        fs::rename(&tmp, path)
    })();
    if let Err(e) = written {
        let _ = fs::remove_file(&tmp);
        return Err(e);
    }
    // the rename is durable once the directory is
    fs::File::open(&dir)?.sync_all()
}

#[cfg(test)]
mod tests {
    use super::*;
    use diffusion_estimator::scheme::SchemeKind;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("diffusion-state-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        d
    }

    fn paper() -> (Arc<Scenario>, Versioned<ValidConfig>) {
        let scenario = Arc::new(Scenario::paper_fig3());
        let config = validate::initial(&scenario, 1).unwrap(); // full, mu 0.3
        (scenario, Versioned { version: 0, config })
    }

    #[test]
    fn a_saved_version_loads_back_as_it_was_given() {
        let d = dir("roundtrip");
        let (scenario, v0) = paper();
        let file = StateFile::new(d.join("control.json"), "paper");
        assert!(
            file.load(&scenario, diffusion_proto::telemetry::DEFAULT_TELEMETRY_HZ)
                .unwrap()
                .is_none()
        );
        let mut c = v0.config.config().clone();
        c.scheme = SchemeKind::ReducedDim { r: 2 };
        c.mu[2] = 0.05;
        let v7 = Versioned {
            version: 7,
            config: validate::validate(c.clone(), &scenario).unwrap(),
        };
        file.save(&v7).unwrap();
        let back = file
            .load(&scenario, diffusion_proto::telemetry::DEFAULT_TELEMETRY_HZ)
            .unwrap()
            .expect("stored");
        assert_eq!(back.version, 7);
        assert_eq!(back.config.config(), &c);
        assert_eq!(back.config.weights().matrix(), v7.config.weights().matrix());
        // the rule as given, not its matrix
        let text = fs::read_to_string(file.path()).unwrap();
        assert!(text.contains("scaled-metropolis"), "{text}");
        // no temporary file is left beside it
        let names: Vec<_> = fs::read_dir(&d)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("control.json")]);
        let _ = fs::remove_dir_all(&d);
    }

    #[test]
    fn a_bad_file_is_named_and_left_alone() {
        let d = dir("bad");
        let (scenario, v0) = paper();
        let path = d.join("control.json");
        let file = StateFile::new(&path, "paper");
        file.save(&v0).unwrap();
        let good = fs::read_to_string(&path).unwrap();
        let cases = [
            (
                good[..good.len() / 2].to_string(),
                "not a control state file",
            ),
            ("{}".to_string(), "not a control state file"),
            (good.replace("\"format\": 1", "\"format\": 9"), "format 9"),
            (good.replace("\"paper\"", "\"other\""), "network `other`"),
            (good.replace("0.3,", "5.0,"), "version 0"),
            (
                good.replace("\"version\": 0", "\"version\": 0, \"x\": 1"),
                "unknown field",
            ),
        ];
        for (text, expected) in cases {
            fs::write(&path, &text).unwrap();
            let e = file
                .load(&scenario, diffusion_proto::telemetry::DEFAULT_TELEMETRY_HZ)
                .expect_err(expected)
                .to_string();
            assert!(e.contains(expected), "{expected}: {e}");
            assert!(e.contains(&path.display().to_string()), "{e}");
            assert_eq!(fs::read_to_string(&path).unwrap(), text, "overwritten");
        }
        let _ = fs::remove_dir_all(&d);
    }

    #[cfg(unix)]
    #[test]
    fn an_unwritable_directory_is_an_error_naming_the_file() {
        use std::os::unix::fs::PermissionsExt;
        let d = dir("unwritable");
        let (_, v0) = paper();
        let path = d.join("sub").join("control.json");
        let file = StateFile::new(&path, "paper");
        // a missing directory
        let e = file.save(&v0).expect_err("no directory").to_string();
        assert!(e.contains("cannot write") && e.contains("sub"), "{e}");
        // a read-only one (root ignores permissions: then the write succeeds)
        fs::create_dir_all(path.parent().unwrap()).unwrap();
        fs::set_permissions(path.parent().unwrap(), fs::Permissions::from_mode(0o500)).unwrap();
        match file.save(&v0) {
            Err(e) => assert!(e.to_string().contains("cannot write"), "{e}"),
            Ok(()) => assert!(path.exists()),
        }
        fs::set_permissions(path.parent().unwrap(), fs::Permissions::from_mode(0o700)).unwrap();
        let _ = fs::remove_dir_all(&d);
    }
}
