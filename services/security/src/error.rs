//! The one error type of generation and checking: every message is one line that names the
//! file or the identity at fault, because it is what an operator sees when a container
//! refuses to start.

use std::io;
use std::path::PathBuf;

/// What went wrong generating or checking certificates.
#[derive(Debug, thiserror::Error)]
pub enum CertError {
    #[error(
        "{} already holds certificates ({} exists): refusing to overwrite them; remove the directory to generate new ones",
        dir.display(),
        ca.display()
    )]
    AlreadyGenerated { dir: PathBuf, ca: PathBuf },
    #[error(
        "invalid network name `{0}`: it becomes the key-expression chunk diffusion/<network>, so it must be non-empty without '/', '*', '$', '?', '#' or whitespace"
    )]
    InvalidNetwork(String),
    #[error("invalid certificate validity: {0}")]
    InvalidValidity(String),
    #[error("invalid subject alternative name `{0}`: expected a DNS name or an IP address")]
    InvalidSan(String),
    #[error("cannot generate the {what}: {source}")]
    Generate {
        what: String,
        #[source]
        source: rcgen::Error,
    },
    #[error("cannot draw random bytes for the API token from the operating system")]
    Random,
    #[error("cannot create the directory {}: {source}", path.display())]
    CreateDir {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("cannot write {}: {source}", path.display())]
    Write {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("cannot read the {what} {}: {source}", path.display())]
    Read {
        what: &'static str,
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("{} is not a PEM X.509 certificate: {reason}", path.display())]
    BadCertificate { path: PathBuf, reason: String },
    #[error("{} is not a PEM private key: {reason}", path.display())]
    BadKey { path: PathBuf, reason: String },
    #[error("certificate {} expired on {since}", path.display())]
    Expired { path: PathBuf, since: String },
    #[error("certificate {} is not valid before {from} (check the clock)", path.display())]
    NotYetValid { path: PathBuf, from: String },
    #[error("{} is not a CA certificate (no basicConstraints CA:TRUE)", path.display())]
    NotCa { path: PathBuf },
    #[error("certificate {} has no common name", path.display())]
    NoCommonName { path: PathBuf },
    #[error(
        "certificate {} has common name `{found}`, not the expected `{expected}`: a certificate for another identity",
        path.display()
    )]
    WrongIdentity {
        path: PathBuf,
        found: String,
        expected: String,
    },
    #[error("certificate {} was not issued by the CA {}: {reason}", path.display(), ca.display())]
    WrongCa {
        path: PathBuf,
        ca: PathBuf,
        reason: String,
    },
    #[error("private key {} does not match the certificate {}", key.display(), cert.display())]
    KeyMismatch { key: PathBuf, cert: PathBuf },
    #[error("`{identity}` is not an identity of network `{network}`: it has {has}")]
    NotInNetwork {
        identity: String,
        network: String,
        has: String,
    },
    #[error(
        "{} already holds a certificate for {identity}: refusing to replace it (renew it with `diffusion certs renew`, or issue again with --force)",
        dir.display()
    )]
    AlreadyIssued { dir: PathBuf, identity: String },
    #[error(
        "{} holds no identity: expected <identity>/cert.pem under it, or a cert.pem in it",
        dir.display()
    )]
    NoIdentities { dir: PathBuf },
}
