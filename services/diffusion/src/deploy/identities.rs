//! The identity bundles of a deployment over several hosts: `hosts/<host>/identities/` holds
//! the certificates and keys of that host's services and no other's, issued from a CA that
//! stays with the operator (`--ca DIR`, or `ca/` beside the hosts' directories, made the
//! first time) and is copied to no host.
//!
//! Regenerating keeps what was issued: an identity already in its host's bundle and valid for
//! the CA stays (a new key is `diffusion certs renew`'s work, not the generator's); one that
//! moved to another host is issued there, and its old copy removed with `--force` only, so a
//! key never stays on a host that no longer runs it.

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result};
use diffusion_node::NetworkFile;
use diffusion_security::{CA_CERT, CA_KEY, CERT_FILE, Ca, Identity, check_identity, tls_files};

use super::Deployment;
use super::stack::Versions;
use crate::UsageError;

/// What [`issue_bundles`] did.
#[derive(Debug, Default)]
pub struct Bundles {
    pub ca: PathBuf,
    pub ca_made: bool,
    pub issued: Vec<String>,
    pub kept: Vec<String>,
    pub removed: Vec<PathBuf>,
    /// Each identity's certificate expiry (and the CA's, as `ca`), for the stack's secrets.
    pub versions: Versions,
}

fn unix(t: SystemTime) -> u64 {
    t.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs())
}

/// Fills `out/hosts/<host>/identities/` for deployment `d` (written under `out`, its network
/// file `network`), and `out/operator/observer`, from the CA in `ca_dir` (default `out/ca`,
/// made when missing).
pub fn issue_bundles(
    out: &Path,
    d: &Deployment,
    network: &NetworkFile,
    ca_dir: Option<&Path>,
    force: bool,
) -> Result<Bundles> {
    let Some(hosts) = &d.hosts else {
        return Ok(Bundles::default());
    };
    // the names a router or control is reached by: the hosts' addresses (from [routers]),
    // the service names on a swarm's overlay, and control's host
    let mut sans: Vec<String> = d
        .plan
        .routers
        .iter()
        .map(|(name, _)| format!("router-{name}"))
        .collect();
    sans.push(hosts.host_of("control").address.clone());
    let mut options = crate::certs::options(network, sans, diffusion_security::DEFAULT_VALID_DAYS)?;
    options.sensors = d.plan.sensors.clone();
    let default_dir = out.join("ca");
    let ca_dir = ca_dir.unwrap_or(&default_dir);
    let mut done = Bundles {
        ca: ca_dir.to_path_buf(),
        ..Bundles::default()
    };
    let (cert, key) = (ca_dir.join(CA_CERT), ca_dir.join(CA_KEY));
    if !cert.exists() && !key.exists() && ca_dir == default_dir {
        let mut ca_options = options.clone();
        ca_options.valid_days = diffusion_security::DEFAULT_CA_VALID_DAYS;
        diffusion_security::init_ca(ca_dir, &ca_options).map_err(|e| UsageError(e.to_string()))?;
        done.ca_made = true;
    }
    let now = SystemTime::now();
    let ca = Ca::load(&cert, &key, now).map_err(|e| {
        UsageError(format!(
            "{e} (--ca DIR: the directory of `diffusion certs init`, ca.pem and ca.key)"
        ))
    })?;
    done.versions.insert("ca".into(), unix(ca.not_after()));
    let mut wanted: Vec<(PathBuf, Vec<String>)> = hosts
        .hosts
        .iter()
        .enumerate()
        .map(|(h, host)| {
            let dir = out.join("hosts").join(&host.name).join("identities");
            let ids = hosts
                .identities_on(h)
                .into_iter()
                .map(String::from)
                .collect();
            (dir, ids)
        })
        .collect();
    wanted.push((out.join("operator"), vec!["observer".into()]));
    for (dir, ids) in &wanted {
        // a key of a service this host no longer runs leaves it
        if let Ok(entries) = std::fs::read_dir(dir) {
            for entry in entries.flatten() {
                let name = entry.file_name().to_string_lossy().into_owned();
                if ids.contains(&name) || !entry.path().is_dir() {
                    continue;
                }
                if !force {
                    return Err(UsageError(format!(
                        "{} holds {name}, which this host no longer runs: pass --force to remove it",
                        dir.display()
                    ))
                    .into());
                }
                std::fs::remove_dir_all(entry.path())
                    .with_context(|| format!("cannot remove {}", entry.path().display()))?;
                done.removed.push(entry.path());
            }
        }
        for id in ids {
            let who: Identity = id
                .parse()
                .map_err(|e: diffusion_security::ParseIdentityError| UsageError(e.to_string()))?;
            let files = tls_files(dir, &who);
            let there = dir.join(id).join(CERT_FILE).exists();
            let status = there.then(|| match check_identity(&files, &who, now) {
                Ok(info) if std::fs::read(&files.ca).ok() == std::fs::read(&cert).ok() => {
                    Ok(info.not_after)
                }
                Ok(_) => Err(format!("issued by another CA than {}", cert.display())),
                Err(e) => Err(e.to_string()),
            });
            let not_after = match status {
                Some(Ok(not_after)) => {
                    done.kept.push(id.clone());
                    not_after
                }
                Some(Err(why)) if !force => {
                    return Err(UsageError(format!(
                        "{}: {why}: pass --force to issue it again",
                        dir.join(id).display()
                    ))
                    .into());
                }
                _ => {
                    let issued = diffusion_security::issue(dir, &ca, &who, &options, there)
                        .map_err(|e| UsageError(e.to_string()))?;
                    done.issued.push(id.clone());
                    issued.not_after
                }
            };
            done.versions.insert(id.clone(), unix(not_after));
        }
    }
    Ok(done)
}
