//! Generating a network's certificates, ACL and API token, once, into one directory.
//!
//! Layout of `dir` (every identity's subdirectory is self-contained, so a container mounts
//! only its own and cannot read anyone else's key):
//!
//! ```text
//! ca.pem  ca.key (0600)  acl.json5  token (0600)
//! router/ (or router-a/ router-b/ ...) control/ dashboard/ observer/ node-1/ ... node-N/
//!     cert.pem  key.pem (0600)  ca.pem        (control/ also holds token)
//! ```
//!
//! One CA per network (CN `diffusion-net CA <network>`) signs one ECDSA P-256 certificate per
//! identity whose CN is the identity's common name — the name the router's ACL matches. Every
//! leaf is good for both TLS server and client authentication: with mutual TLS every process
//! presents its certificate, and nodes may also listen. `ca.pem` at the top is written last,
//! so its presence means the directory is complete; [`generate`] refuses to overwrite it.
//!
//! The CA outlives the identities ([`DEFAULT_CA_VALID_DAYS`], or the identities' lifetime if
//! longer), so that they can be renewed under the same CA ([`crate::rotation`]) instead of the
//! whole deployment being replaced when they expire. Sensors (`sensor-<k>`) are generated only
//! when asked for ([`CertOptions::sensors`]).

use std::fs;
use std::net::IpAddr;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use rcgen::{
    BasicConstraints, CertificateParams, CertifiedIssuer, DistinguishedName, DnType,
    ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair, KeyUsagePurpose, SanType, SigningKey,
    string::Ia5String,
};
use ring::rand::{SecureRandom, SystemRandom};
use time::OffsetDateTime;

use crate::acl::access_control_json5;
use crate::error::CertError;
use crate::files::{
    ACL_FILE, Access, CA_CERT, CA_KEY, CERT_FILE, KEY_FILE, TOKEN_FILE, write_atomic,
};
use crate::identity::{self, Identity, RouterName};
use crate::zenoh_tls::TlsFiles;

/// The default lifetime of the certificates: 825 days, the longest most TLS clients accept.
pub const DEFAULT_VALID_DAYS: u32 = 825;

/// The default lifetime of a CA: 10 years, so that its identities can be renewed several
/// times under it.
pub const DEFAULT_CA_VALID_DAYS: u32 = 3650;

/// What to generate.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CertOptions {
    /// The nodes are `node-1..=node-<nodes>`.
    pub nodes: usize,
    /// The routers, `router-<name>` each; empty: the one `router`.
    pub routers: Vec<RouterName>,
    /// The network name (key-expression prefix `diffusion/<network>`).
    pub network: String,
    /// Extra DNS names or IP addresses by which the router and control are reached (`router`,
    /// `control`, `localhost`, `127.0.0.1`, a host name...). Every identity's certificate
    /// already names its common name, `localhost` and `127.0.0.1`.
    pub sans: Vec<String>,
    /// Lifetime from now, in days (the certificates start an hour ago, for clock skew).
    pub valid_days: u32,
    /// An explicit `(not_before, not_after)` instead of `now - 1h .. now + valid_days` (tests
    /// make expired or not-yet-valid certificates with it); [`generate`] gives it to the CA
    /// too.
    pub validity: Option<(SystemTime, SystemTime)>,
    /// The sensors to generate, `sensor-<k>` for each `k` (1-based, at most `nodes`); empty:
    /// none (they are issued on demand).
    pub sensors: Vec<usize>,
}

impl CertOptions {
    /// `nodes` nodes on `network`, no extra names, [`DEFAULT_VALID_DAYS`].
    pub fn new(nodes: usize, network: impl Into<String>) -> Self {
        CertOptions {
            nodes,
            routers: Vec::new(),
            network: network.into(),
            sans: Vec::new(),
            valid_days: DEFAULT_VALID_DAYS,
            validity: None,
            sensors: Vec::new(),
        }
    }

    /// Every identity [`generate`] writes: [`identity::all`], then the sensors asked for, in
    /// order (each once); an error names a sensor the network does not have.
    pub fn identities(&self) -> Result<Vec<Identity>, CertError> {
        let mut all = identity::all(self.nodes, &self.routers);
        let mut sensors = self.sensors.clone();
        sensors.sort_unstable();
        sensors.dedup();
        for k in sensors {
            let who = Identity::Sensor(k);
            if !who.belongs_to(self.nodes, &self.routers) {
                return Err(self.not_in_network(&who));
            }
            all.push(who);
        }
        Ok(all)
    }

    /// The error for `who`, which the network does not have.
    pub(crate) fn not_in_network(&self, who: &Identity) -> CertError {
        let routers = if self.routers.is_empty() {
            "router".to_owned()
        } else {
            self.routers
                .iter()
                .map(|r| format!("router-{}", r.as_str()))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let n = self.nodes;
        CertError::NotInNetwork {
            identity: who.common_name(),
            network: self.network.clone(),
            has: format!(
                "{routers}, control, dashboard, observer, node-1..=node-{n}, sensor-1..=sensor-{n}"
            ),
        }
    }
}

/// The files [`generate`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Generated {
    /// The directory.
    pub dir: PathBuf,
    /// `dir/ca.pem`.
    pub ca: PathBuf,
    /// `dir/ca.key` (0600).
    pub ca_key: PathBuf,
    /// `dir/acl.json5`.
    pub acl: PathBuf,
    /// `dir/token` (0600), also copied to `dir/control/token`.
    pub token: PathBuf,
    /// Every identity's files, in [`CertOptions::identities`] order.
    pub identities: Vec<(Identity, TlsFiles)>,
    /// Every file written, in the order written (`ca.pem` last).
    pub written: Vec<PathBuf>,
}

/// Generates everything into `dir` (created if missing). Refuses if `dir/ca.pem` exists.
pub fn generate(dir: &Path, opts: &CertOptions) -> Result<Generated, CertError> {
    let ca_path = dir.join(CA_CERT);
    if ca_path.exists() {
        return Err(CertError::AlreadyGenerated {
            dir: dir.to_path_buf(),
            ca: ca_path,
        });
    }
    check_network(&opts.network)?;
    let (not_before, not_after) = validity(opts)?;
    let (ca_from, ca_until) = ca_validity(opts)?;
    // Every name is checked before anything is written.
    let plan = opts
        .identities()?
        .into_iter()
        .map(|who| Ok((who, sans(&who, &opts.sans)?)))
        .collect::<Result<Vec<_>, CertError>>()?;
    create_dir(dir)?;

    let ca = new_ca(&opts.network, ca_from, ca_until)?;
    let ca_pem = ca.pem();

    let mut written = Vec::new();
    let mut write = |path: PathBuf, contents: &[u8], access| -> Result<PathBuf, CertError> {
        write_atomic(&path, contents, access)?;
        written.push(path.clone());
        Ok(path)
    };

    let mut identities = Vec::new();
    for (who, subject_alt_names) in plan {
        let (key, cert) = sign_leaf(&who, subject_alt_names, not_before, not_after, &ca)?;
        let sub = dir.join(who.common_name());
        create_dir(&sub)?;
        let files = TlsFiles {
            key: write(sub.join(KEY_FILE), key.as_bytes(), Access::Secret)?,
            cert: write(sub.join(CERT_FILE), cert.as_bytes(), Access::Public)?,
            ca: write(sub.join(CA_CERT), ca_pem.as_bytes(), Access::Public)?,
        };
        identities.push((who, files));
    }

    let acl = write(
        dir.join(ACL_FILE),
        access_control_json5(&opts.network, opts.nodes, &opts.routers).as_bytes(),
        Access::Public,
    )?;
    let token_text = token()?;
    let token = write(dir.join(TOKEN_FILE), token_text.as_bytes(), Access::Secret)?;
    write(
        dir.join(Identity::Control.common_name()).join(TOKEN_FILE),
        token_text.as_bytes(),
        Access::Secret,
    )?;
    let ca_key = write(
        dir.join(CA_KEY),
        ca.key().serialize_pem().as_bytes(),
        Access::Secret,
    )?;
    // Last: its presence means the directory is complete.
    let ca = write(ca_path, ca_pem.as_bytes(), Access::Public)?;
    Ok(Generated {
        dir: dir.to_path_buf(),
        ca,
        ca_key,
        acl,
        token,
        identities,
        written,
    })
}

/// [`generate`], or `Ok(None)` when `dir/ca.pem` already exists (a restart of the container
/// that generates them).
pub fn generate_if_empty(dir: &Path, opts: &CertOptions) -> Result<Option<Generated>, CertError> {
    if dir.join(CA_CERT).exists() {
        return Ok(None);
    }
    generate(dir, opts).map(Some)
}

pub(crate) fn check_network(network: &str) -> Result<(), CertError> {
    let bad = |c: char| matches!(c, '/' | '*' | '$' | '?' | '#') || c.is_whitespace();
    if network.is_empty() || network.chars().any(bad) {
        return Err(CertError::InvalidNetwork(network.to_owned()));
    }
    Ok(())
}

/// A new CA for `network`, valid `not_before..not_after`: path length 0 (it signs the
/// identities' certificates and nothing that could sign).
pub(crate) fn new_ca(
    network: &str,
    not_before: OffsetDateTime,
    not_after: OffsetDateTime,
) -> Result<CertifiedIssuer<'static, KeyPair>, CertError> {
    let ca_key = key_pair("CA key")?;
    let mut ca_params = CertificateParams::default();
    ca_params.distinguished_name = name(&format!("diffusion-net CA {network}"));
    ca_params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca_params.key_usages = vec![
        KeyUsagePurpose::KeyCertSign,
        KeyUsagePurpose::CrlSign,
        KeyUsagePurpose::DigitalSignature,
    ];
    ca_params.not_before = not_before;
    ca_params.not_after = not_after;
    CertifiedIssuer::self_signed(ca_params, ca_key).map_err(|source| CertError::Generate {
        what: "CA certificate".to_owned(),
        source,
    })
}

/// A new key for `who` and its certificate (PEM both), signed by `issuer`: client and server
/// authentication, the common name and `subject_alt_names`.
pub(crate) fn sign_leaf(
    who: &Identity,
    subject_alt_names: Vec<SanType>,
    not_before: OffsetDateTime,
    not_after: OffsetDateTime,
    issuer: &Issuer<'_, impl SigningKey>,
) -> Result<(String, String), CertError> {
    let cn = who.common_name();
    let key = key_pair(&format!("key of {cn}"))?;
    let mut params = CertificateParams::default();
    params.distinguished_name = name(&cn);
    params.subject_alt_names = subject_alt_names;
    params.is_ca = IsCa::NoCa;
    params.key_usages = vec![
        KeyUsagePurpose::DigitalSignature,
        KeyUsagePurpose::KeyEncipherment,
    ];
    params.extended_key_usages = vec![
        ExtendedKeyUsagePurpose::ServerAuth,
        ExtendedKeyUsagePurpose::ClientAuth,
    ];
    params.use_authority_key_identifier_extension = true;
    params.not_before = not_before;
    params.not_after = not_after;
    let cert = params
        .signed_by(&key, issuer)
        .map_err(|source| CertError::Generate {
            what: format!("certificate of {cn}"),
            source,
        })?;
    Ok((key.serialize_pem(), cert.pem()))
}

/// The CA's `(not_before, not_after)` for `opts`: an explicit validity as it is, otherwise
/// from an hour ago for the longer of [`DEFAULT_CA_VALID_DAYS`] and the identities' lifetime.
pub(crate) fn ca_validity(
    opts: &CertOptions,
) -> Result<(OffsetDateTime, OffsetDateTime), CertError> {
    if opts.validity.is_some() {
        return validity(opts);
    }
    let mut ca = opts.clone();
    ca.valid_days = opts.valid_days.max(DEFAULT_CA_VALID_DAYS);
    validity(&ca)
}

/// `now - 1h .. now + days`.
pub(crate) fn days_from(
    now: SystemTime,
    days: u32,
) -> Result<(OffsetDateTime, OffsetDateTime), CertError> {
    if days == 0 {
        return Err(CertError::InvalidValidity("valid_days is 0".to_owned()));
    }
    let now = to_offset(now)?;
    let until = now
        .checked_add(time::Duration::days(i64::from(days)))
        .filter(|t| t.year() <= 9999)
        .ok_or_else(|| CertError::InvalidValidity(format!("{days} days from now is past 9999")))?;
    Ok((now - time::Duration::hours(1), until))
}

/// `(not_before, not_after)` for `opts`.
pub(crate) fn validity(opts: &CertOptions) -> Result<(OffsetDateTime, OffsetDateTime), CertError> {
    let invalid = |why: String| CertError::InvalidValidity(why);
    let (from, until) = match opts.validity {
        Some((from, until)) => (to_offset(from)?, to_offset(until)?),
        None => days_from(SystemTime::now(), opts.valid_days)?,
    };
    if from >= until {
        return Err(invalid(format!(
            "not_before {from} is not before not_after {until}"
        )));
    }
    Ok((from, until))
}

pub(crate) fn to_offset(t: SystemTime) -> Result<OffsetDateTime, CertError> {
    let secs = match t.duration_since(UNIX_EPOCH) {
        Ok(d) => i64::try_from(d.as_secs()).ok(),
        Err(e) => i64::try_from(e.duration().as_secs()).ok().map(|s| -s),
    };
    secs.and_then(|s| OffsetDateTime::from_unix_timestamp(s).ok())
        .filter(|t| (1950..=9999).contains(&t.year()))
        .ok_or_else(|| {
            CertError::InvalidValidity(format!(
                "{:?} is outside the years 1950..=9999 a certificate can state",
                t
            ))
        })
}

fn key_pair(what: &str) -> Result<KeyPair, CertError> {
    // rcgen's default with ring: ECDSA P-256 with SHA-256.
    KeyPair::generate().map_err(|source| CertError::Generate {
        what: what.to_owned(),
        source,
    })
}

fn name(cn: &str) -> DistinguishedName {
    let mut dn = DistinguishedName::new();
    dn.push(DnType::CommonName, cn);
    dn
}

/// The subject alternative names of `who`: its common name, `localhost`, `127.0.0.1`, and for
/// the router and control the extra names.
pub(crate) fn sans(who: &Identity, extra: &[String]) -> Result<Vec<SanType>, CertError> {
    let mut names = vec![
        who.common_name(),
        "localhost".to_owned(),
        "127.0.0.1".to_owned(),
    ];
    if matches!(who, Identity::Router(_) | Identity::Control) {
        names.extend(extra.iter().map(|s| s.trim().to_owned()));
    }
    let mut sans: Vec<SanType> = Vec::new();
    for n in names {
        let san = match n.parse::<IpAddr>() {
            Ok(ip) => SanType::IpAddress(ip),
            Err(_) => {
                let valid = !n.is_empty()
                    && n.len() <= 253
                    && n.split('.').all(|label| {
                        !label.is_empty()
                            && label.len() <= 63
                            && label
                                .bytes()
                                .all(|b| b.is_ascii_alphanumeric() || b == b'-')
                    });
                let dns = Ia5String::try_from(n.as_str())
                    .ok()
                    .filter(|_| valid)
                    .ok_or_else(|| CertError::InvalidSan(n.clone()))?;
                SanType::DnsName(dns)
            }
        };
        if !sans.contains(&san) {
            sans.push(san);
        }
    }
    Ok(sans)
}

/// 32 random bytes, hex.
pub(crate) fn token() -> Result<String, CertError> {
    let mut bytes = [0u8; 32];
    SystemRandom::new()
        .fill(&mut bytes)
        .map_err(|_| CertError::Random)?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

pub(crate) fn create_dir(path: &Path) -> Result<(), CertError> {
    fs::create_dir_all(path).map_err(|source| CertError::CreateDir {
        path: path.to_path_buf(),
        source,
    })
}
