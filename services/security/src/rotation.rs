//! Rotation and an offline CA: the CA made once ([`init_ca`]), identities issued one at a time
//! ([`issue`]) and renewed before they expire ([`renew`]).
//!
//! Why: [`generate`](crate::generate) puts the CA key beside the identities it signs, which is
//! fine for a quick start and wrong for a deployment, where whoever holds the CA key can mint
//! any identity. With these, the CA key lives on one machine (offline, or at least outside
//! every container), and only the identities' directories travel to the hosts that run them.
//! The layout of an issued identity is exactly what `generate` writes and what a container
//! mounts (`<dir>/<identity>/{ca,cert,key}.pem`, `control/` also `token`), so a service cannot
//! tell one from the other, and never needs the CA key.
//!
//! Renewal takes a **new key** each time, not the old one: a key that leaked unnoticed is then
//! useless once the certificate it came with expires (keeping the key would carry a leak over
//! into every renewed certificate), and the serial number (derived from the key) changes with
//! it, so two certificates of one issuer never share one. Key and certificate are written
//! together ([`write_atomic_all`]). It keeps what the old certificate said: its common name,
//! its subject alternative names and, unless told otherwise, its lifetime. A certificate never
//! outlives the CA that signs it: it is cut to the CA's expiry, and the result says so.
//!
//! A service reads its files when it starts, so it picks up a renewed certificate on its next
//! restart (`tests/rotation.rs` checks a renewed directory loads with the new expiry).

use std::fs;
use std::net::IpAddr;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use rcgen::{Issuer, KeyPair, SanType, string::Ia5String};
use time::OffsetDateTime;
use x509_parser::certificate::X509Certificate;
use x509_parser::extensions::GeneralName;

use crate::certs::{
    CertOptions, check_network, create_dir, days_from, new_ca, sans, sign_leaf, to_offset, token,
    validity,
};
use crate::check::{check_validity, parse, read, read_pem, system_time, unix_secs};
use crate::error::CertError;
use crate::files::{
    Access, CA_CERT, CA_KEY, CERT_FILE, KEY_FILE, TOKEN_FILE, write_atomic, write_atomic_all,
};
use crate::identity::Identity;
use crate::zenoh_tls::TlsFiles;

/// A CA loaded to sign with: its certificate and its private key, checked to go together.
pub struct Ca {
    path: PathBuf,
    pem: String,
    der: Vec<u8>,
    issuer: Issuer<'static, KeyPair>,
    not_after: SystemTime,
}

impl std::fmt::Debug for Ca {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // never the key
        f.debug_struct("Ca")
            .field("path", &self.path)
            .field("not_after", &self.not_after)
            .finish_non_exhaustive()
    }
}

impl Ca {
    /// The CA of `cert` (PEM) with the private key `key` (PEM): a CA certificate, valid at
    /// `now`, whose public key is the key's.
    pub fn load(cert: &Path, key: &Path, now: SystemTime) -> Result<Self, CertError> {
        let pem = read_pem(cert, "CA certificate")?;
        let x509 = parse(&pem, cert)?;
        check_validity(&x509, cert, unix_secs(now))?;
        if !x509.is_ca() {
            return Err(CertError::NotCa {
                path: cert.to_path_buf(),
            });
        }
        let key_text =
            String::from_utf8(read(key, "CA private key")?).map_err(|_| CertError::BadKey {
                path: key.to_path_buf(),
                reason: "not UTF-8 text".to_owned(),
            })?;
        let key_pair = KeyPair::from_pem(&key_text).map_err(|e| CertError::BadKey {
            path: key.to_path_buf(),
            reason: e.to_string(),
        })?;
        if key_pair.public_key_raw() != &*x509.public_key().subject_public_key.data {
            return Err(CertError::KeyMismatch {
                key: key.to_path_buf(),
                cert: cert.to_path_buf(),
            });
        }
        let not_after = system_time(x509.validity().not_after.timestamp());
        let text = String::from_utf8_lossy(&read(cert, "CA certificate")?).into_owned();
        let issuer =
            Issuer::from_ca_cert_pem(&text, key_pair).map_err(|e| CertError::BadCertificate {
                path: cert.to_path_buf(),
                reason: e.to_string(),
            })?;
        Ok(Self {
            path: cert.to_path_buf(),
            pem: text,
            der: pem.contents.clone(),
            issuer,
            not_after,
        })
    }

    /// When the CA expires: no certificate it signs lasts longer.
    pub fn not_after(&self) -> SystemTime {
        self.not_after
    }

    /// The CA certificate's file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether `cert` (from `path`) was signed by this CA.
    fn signed(&self, cert: &X509Certificate<'_>, path: &Path) -> Result<(), CertError> {
        let wrong = |reason: String| CertError::WrongCa {
            path: path.to_path_buf(),
            ca: self.path.clone(),
            reason,
        };
        let (_, ca) = x509_parser::parse_x509_certificate(&self.der).map_err(|e| {
            CertError::BadCertificate {
                path: self.path.clone(),
                reason: e.to_string(),
            }
        })?;
        if cert.issuer().as_raw() != ca.subject().as_raw() {
            return Err(wrong(format!(
                "its issuer is `{}`, the CA is `{}`",
                cert.issuer(),
                ca.subject()
            )));
        }
        cert.verify_signature(Some(ca.public_key())).map_err(|e| {
            wrong(format!(
                "the signature does not verify with the CA's key ({e})"
            ))
        })
    }

    /// `(not_before, not_after)` cut to the CA's expiry, and whether it was cut.
    fn bound(
        &self,
        (from, until): (OffsetDateTime, OffsetDateTime),
    ) -> Result<(OffsetDateTime, OffsetDateTime, bool), CertError> {
        let ca_until = to_offset(self.not_after)?;
        let cut = until > ca_until;
        let until = until.min(ca_until);
        if from >= until {
            return Err(CertError::InvalidValidity(format!(
                "the CA {} expires at {ca_until}, before the certificate would start: make a new CA",
                self.path.display()
            )));
        }
        Ok((from, until, cut))
    }
}

/// What [`init_ca`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CaFiles {
    /// `dir/ca.pem`, the CA certificate every identity trusts.
    pub ca: PathBuf,
    /// `dir/ca.key` (0600), the key that signs: keep it off the deployment's hosts.
    pub ca_key: PathBuf,
    /// When the CA expires.
    pub not_after: SystemTime,
}

/// Makes a CA for `opts.network` in `dir` (created if missing), valid `opts.valid_days` (or
/// `opts.validity`): `ca.key`, then `ca.pem` (last: its presence means the CA is complete).
/// Refuses when either exists.
pub fn init_ca(dir: &Path, opts: &CertOptions) -> Result<CaFiles, CertError> {
    for existing in [dir.join(CA_CERT), dir.join(CA_KEY)] {
        if existing.exists() {
            return Err(CertError::AlreadyGenerated {
                dir: dir.to_path_buf(),
                ca: existing,
            });
        }
    }
    check_network(&opts.network)?;
    let (from, until) = validity(opts)?;
    create_dir(dir)?;
    let ca = new_ca(&opts.network, from, until)?;
    let ca_key = dir.join(CA_KEY);
    write_atomic(&ca_key, ca.key().serialize_pem().as_bytes(), Access::Secret)?;
    let ca_path = dir.join(CA_CERT);
    write_atomic(&ca_path, ca.pem().as_bytes(), Access::Public)?;
    Ok(CaFiles {
        ca: ca_path,
        ca_key,
        not_after: system_time(until.unix_timestamp()),
    })
}

/// What [`issue`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Issued {
    pub identity: Identity,
    /// `dir/<identity>/{ca,cert,key}.pem`.
    pub files: TlsFiles,
    /// `control`: its API token, `dir/control/token` (kept when it was there).
    pub token: Option<PathBuf>,
    /// When the certificate expires.
    pub not_after: SystemTime,
    /// Whether its lifetime was cut to the CA's expiry.
    pub cut_to_ca: bool,
}

/// Issues `who`'s certificate and a new key, signed by `ca`, into `dir/<identity>/` (the layout
/// a container mounts, the CA certificate beside them), with the names and lifetime of `opts`
/// (its network, nodes and routers say which identities exist; `opts.sans` are the extra
/// names of the routers and control). `control` also gets an API token, unless its directory
/// already holds one. Refuses an identity the network does not have, and one already issued
/// in `dir` unless `replace`.
pub fn issue(
    dir: &Path,
    ca: &Ca,
    who: &Identity,
    opts: &CertOptions,
    replace: bool,
) -> Result<Issued, CertError> {
    check_network(&opts.network)?;
    if !who.belongs_to(opts.nodes, &opts.routers) {
        return Err(opts.not_in_network(who));
    }
    let sub = dir.join(who.common_name());
    if !replace && sub.join(CERT_FILE).exists() {
        return Err(CertError::AlreadyIssued {
            dir: sub,
            identity: who.common_name(),
        });
    }
    let (from, until, cut_to_ca) = ca.bound(validity(opts)?)?;
    let names = sans(who, &opts.sans)?;
    let (key, cert) = sign_leaf(who, names, from, until, &ca.issuer)?;
    create_dir(&sub)?;
    let files = TlsFiles {
        ca: sub.join(CA_CERT),
        cert: sub.join(CERT_FILE),
        key: sub.join(KEY_FILE),
    };
    write_atomic_all(&[
        (&files.key, key.as_bytes(), Access::Secret),
        (&files.cert, cert.as_bytes(), Access::Public),
        (&files.ca, ca.pem.as_bytes(), Access::Public),
    ])?;
    let token = match who {
        Identity::Control => {
            let path = sub.join(TOKEN_FILE);
            if !path.exists() {
                write_atomic(&path, token()?.as_bytes(), Access::Secret)?;
            }
            Some(path)
        }
        _ => None,
    };
    Ok(Issued {
        identity: *who,
        files,
        token,
        not_after: system_time(until.unix_timestamp()),
        cut_to_ca,
    })
}

/// A certificate found under a directory ([`scan`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Found {
    /// The identity's directory (the one holding `cert.pem`).
    pub dir: PathBuf,
    /// Its common name.
    pub common_name: String,
    /// The identity it names, when the common name is one.
    pub identity: Option<Identity>,
    pub not_before: SystemTime,
    pub not_after: SystemTime,
}

impl Found {
    /// Whether it expires within `within` of `now` (or has expired).
    pub fn due(&self, within: Duration, now: SystemTime) -> bool {
        self.not_after <= now + within
    }
}

/// What [`scan`] found: the certificates, and the `cert.pem` files it could not read.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Scan {
    pub found: Vec<Found>,
    /// `(file, why)`.
    pub unreadable: Vec<(PathBuf, String)>,
}

/// The identities under `dir`: `dir/cert.pem` (a directory of one identity, as a container
/// mounts it), else every `dir/<name>/cert.pem`, in name order. An error when there is none.
pub fn scan(dir: &Path) -> Result<Scan, CertError> {
    let mut scan = Scan::default();
    for cert in identity_certs(dir)? {
        match read_found(&cert) {
            Ok(found) => scan.found.push(found),
            Err(e) => scan.unreadable.push((cert, e.to_string())),
        }
    }
    Ok(scan)
}

/// The `cert.pem` files of [`scan`].
fn identity_certs(dir: &Path) -> Result<Vec<PathBuf>, CertError> {
    let flat = dir.join(CERT_FILE);
    if flat.is_file() {
        return Ok(vec![flat]);
    }
    let entries = fs::read_dir(dir).map_err(|source| CertError::Read {
        what: "certificate directory",
        path: dir.to_path_buf(),
        source,
    })?;
    let mut certs: Vec<PathBuf> = entries
        .filter_map(Result::ok)
        .filter(|e| !e.file_name().to_string_lossy().starts_with('.'))
        .map(|e| e.path().join(CERT_FILE))
        .filter(|p| p.is_file())
        .collect();
    certs.sort();
    if certs.is_empty() {
        return Err(CertError::NoIdentities {
            dir: dir.to_path_buf(),
        });
    }
    Ok(certs)
}

fn read_found(cert: &Path) -> Result<Found, CertError> {
    let pem = read_pem(cert, "certificate")?;
    let x509 = parse(&pem, cert)?;
    let common_name = common_name(&x509, cert)?;
    Ok(Found {
        dir: cert.parent().map(Path::to_path_buf).unwrap_or_default(),
        identity: common_name.parse().ok(),
        common_name,
        not_before: system_time(x509.validity().not_before.timestamp()),
        not_after: system_time(x509.validity().not_after.timestamp()),
    })
}

fn common_name(x509: &X509Certificate<'_>, path: &Path) -> Result<String, CertError> {
    x509.subject()
        .iter_common_name()
        .next()
        .and_then(|cn| cn.as_str().ok())
        .map(str::to_owned)
        .ok_or_else(|| CertError::NoCommonName {
            path: path.to_path_buf(),
        })
}

/// The subject alternative names `x509` states (DNS names and IP addresses).
fn stated_sans(x509: &X509Certificate<'_>) -> Vec<SanType> {
    let Ok(Some(ext)) = x509.subject_alternative_name() else {
        return Vec::new();
    };
    ext.value
        .general_names
        .iter()
        .filter_map(|name| match name {
            GeneralName::DNSName(dns) => Ia5String::try_from(*dns).ok().map(SanType::DnsName),
            GeneralName::IPAddress(bytes) => ip(bytes).map(SanType::IpAddress),
            _ => None,
        })
        .collect()
}

fn ip(bytes: &[u8]) -> Option<IpAddr> {
    match bytes.len() {
        4 => <[u8; 4]>::try_from(bytes).ok().map(IpAddr::from),
        16 => <[u8; 16]>::try_from(bytes).ok().map(IpAddr::from),
        _ => None,
    }
}

/// How [`renew`] renews.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RenewOptions {
    /// Renew what expires within this of `now` (or has expired).
    pub within: Duration,
    /// The new lifetime in days; `None`: the old certificate's.
    pub valid_days: Option<u32>,
    /// The time to judge expiry by, and the one the renewed lifetimes count from.
    pub now: SystemTime,
}

/// One identity [`renew`] renewed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Renewed {
    pub identity: Identity,
    pub dir: PathBuf,
    /// When the old certificate expired (or was to).
    pub old_not_after: SystemTime,
    /// When the new one expires.
    pub not_after: SystemTime,
    /// Whether the new lifetime was cut to the CA's expiry.
    pub cut_to_ca: bool,
}

/// A certificate [`renew`] left as it was, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Left {
    /// Its directory (or file, when it could not be read).
    pub path: PathBuf,
    /// Its common name (empty when it could not be read).
    pub common_name: String,
    pub not_after: Option<SystemTime>,
    pub why: String,
}

/// What [`renew`] did.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Renewal {
    pub renewed: Vec<Renewed>,
    pub left: Vec<Left>,
}

/// Renews every identity under `dir` ([`scan`]) that expires within `opts.within`: a new key
/// and a certificate signed by `ca` with the same common name and subject alternative names
/// (module docs), written in place; the others are left. Before writing anything it checks
/// that every identity under `dir` was signed by `ca` (renewing one with another CA would cut
/// it off from the rest of the deployment).
pub fn renew(dir: &Path, ca: &Ca, opts: &RenewOptions) -> Result<Renewal, CertError> {
    let certs = identity_certs(dir)?;
    let mut renewal = Renewal::default();
    let mut due = Vec::new();
    for cert in certs {
        let found = match read_found(&cert) {
            Ok(found) => found,
            Err(e) => {
                renewal.left.push(Left {
                    path: cert,
                    common_name: String::new(),
                    not_after: None,
                    why: e.to_string(),
                });
                continue;
            }
        };
        let Some(identity) = found.identity else {
            renewal.left.push(Left {
                path: found.dir,
                why: format!("`{}` is not an identity", found.common_name),
                common_name: found.common_name,
                not_after: Some(found.not_after),
            });
            continue;
        };
        let pem = read_pem(&cert, "certificate")?;
        let x509 = parse(&pem, &cert)?;
        ca.signed(&x509, &cert)?;
        if !found.due(opts.within, opts.now) {
            renewal.left.push(Left {
                path: found.dir.clone(),
                common_name: found.common_name.clone(),
                not_after: Some(found.not_after),
                why: "not due".to_owned(),
            });
            continue;
        }
        let mut names = stated_sans(&x509);
        if names.is_empty() {
            names = sans(&identity, &[])?;
        }
        let days = match opts.valid_days {
            Some(days) => days,
            None => {
                let lifetime = found
                    .not_after
                    .duration_since(found.not_before)
                    .unwrap_or_default();
                u32::try_from(lifetime.as_secs() / 86_400)
                    .unwrap_or(u32::MAX)
                    .max(1)
            }
        };
        due.push((found, identity, names, days));
    }
    for (found, identity, names, days) in due {
        let (from, until, cut_to_ca) = ca.bound(days_from(opts.now, days)?)?;
        let (key, cert) = sign_leaf(&identity, names, from, until, &ca.issuer)?;
        let mut files: Vec<(PathBuf, &[u8], Access)> = vec![
            (found.dir.join(KEY_FILE), key.as_bytes(), Access::Secret),
            (found.dir.join(CERT_FILE), cert.as_bytes(), Access::Public),
        ];
        let ca_copy = found.dir.join(CA_CERT);
        if fs::read(&ca_copy).ok().as_deref() != Some(ca.pem.as_bytes()) {
            files.push((ca_copy, ca.pem.as_bytes(), Access::Public));
        }
        let files: Vec<(&Path, &[u8], Access)> = files
            .iter()
            .map(|(p, c, a)| (p.as_path(), *c, *a))
            .collect();
        write_atomic_all(&files)?;
        renewal.renewed.push(Renewed {
            identity,
            dir: found.dir,
            old_not_after: found.not_after,
            not_after: system_time(until.unix_timestamp()),
            cut_to_ca,
        });
    }
    Ok(renewal)
}
