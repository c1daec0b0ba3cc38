//! The checks a process runs on its own certificate before opening a zenoh session.
//!
//! A wrong certificate otherwise surfaces as a TLS handshake failure (often only in the
//! router's log) or, worse, as a session that connects and then has every message silently
//! denied by the ACL. Checking the files first turns each mistake — a missing file, an expired
//! certificate, another identity's certificate, one from another network's CA, a key that
//! belongs to another certificate — into one line naming the file.

use std::fs;
use std::path::Path;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use x509_parser::certificate::X509Certificate;
use x509_parser::pem::Pem;
use x509_parser::time::ASN1Time;

use crate::error::CertError;
use crate::identity::Identity;
use crate::zenoh_tls::TlsFiles;

/// What a valid certificate says.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CertInfo {
    /// The common name (the identity the router sees).
    pub common_name: String,
    /// When it expires.
    pub not_after: SystemTime,
}

/// Checks that `files` hold a certificate for `expected`, valid at `now`, issued by the CA of
/// `files.ca`, and the private key that goes with it.
pub fn check_identity(
    files: &TlsFiles,
    expected: &Identity,
    now: SystemTime,
) -> Result<CertInfo, CertError> {
    let ca_pem = read_pem(&files.ca, "CA certificate")?;
    let cert_pem = read_pem(&files.cert, "certificate")?;
    let key_text = read(&files.key, "private key")?;
    let ca = parse(&ca_pem, &files.ca)?;
    let cert = parse(&cert_pem, &files.cert)?;

    let now = unix_secs(now);
    check_validity(&cert, &files.cert, now)?;
    check_validity(&ca, &files.ca, now)?;
    if !ca.is_ca() {
        return Err(CertError::NotCa {
            path: files.ca.clone(),
        });
    }

    let common_name = cert
        .subject()
        .iter_common_name()
        .next()
        .and_then(|cn| cn.as_str().ok())
        .ok_or_else(|| CertError::NoCommonName {
            path: files.cert.clone(),
        })?
        .to_owned();
    let expected = expected.common_name();
    if common_name != expected {
        return Err(CertError::WrongIdentity {
            path: files.cert.clone(),
            found: common_name,
            expected,
        });
    }

    let wrong_ca = |reason: String| CertError::WrongCa {
        path: files.cert.clone(),
        ca: files.ca.clone(),
        reason,
    };
    if cert.issuer().as_raw() != ca.subject().as_raw() {
        return Err(wrong_ca(format!(
            "its issuer is `{}`, the CA is `{}`",
            cert.issuer(),
            ca.subject()
        )));
    }
    cert.verify_signature(Some(ca.public_key())).map_err(|e| {
        wrong_ca(format!(
            "the signature does not verify with the CA's key ({e})"
        ))
    })?;

    let key_text = String::from_utf8(key_text).map_err(|_| CertError::BadKey {
        path: files.key.clone(),
        reason: "not UTF-8 text".to_owned(),
    })?;
    let key = rcgen::KeyPair::from_pem(&key_text).map_err(|e| CertError::BadKey {
        path: files.key.clone(),
        reason: e.to_string(),
    })?;
    if key.public_key_raw() != &*cert.public_key().subject_public_key.data {
        return Err(CertError::KeyMismatch {
            key: files.key.clone(),
            cert: files.cert.clone(),
        });
    }

    Ok(CertInfo {
        common_name,
        not_after: system_time(cert.validity().not_after.timestamp()),
    })
}

pub(crate) fn read(path: &Path, what: &'static str) -> Result<Vec<u8>, CertError> {
    fs::read(path).map_err(|source| CertError::Read {
        what,
        path: path.to_path_buf(),
        source,
    })
}

/// The first PEM block of `path`.
pub(crate) fn read_pem(path: &Path, what: &'static str) -> Result<Pem, CertError> {
    let bytes = read(path, what)?;
    let (_, pem) =
        x509_parser::pem::parse_x509_pem(&bytes).map_err(|e| CertError::BadCertificate {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
    if pem.label != "CERTIFICATE" {
        return Err(CertError::BadCertificate {
            path: path.to_path_buf(),
            reason: format!("it holds a {} block", pem.label),
        });
    }
    Ok(pem)
}

pub(crate) fn parse<'a>(pem: &'a Pem, path: &Path) -> Result<X509Certificate<'a>, CertError> {
    pem.parse_x509().map_err(|e| CertError::BadCertificate {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

pub(crate) fn check_validity(
    cert: &X509Certificate<'_>,
    path: &Path,
    now: i64,
) -> Result<(), CertError> {
    let validity = cert.validity();
    if now > validity.not_after.timestamp() {
        return Err(CertError::Expired {
            path: path.to_path_buf(),
            since: utc(&validity.not_after),
        });
    }
    if now < validity.not_before.timestamp() {
        return Err(CertError::NotYetValid {
            path: path.to_path_buf(),
            from: utc(&validity.not_before),
        });
    }
    Ok(())
}

/// `2026-01-31 12:00:00 UTC`.
pub(crate) fn utc(t: &ASN1Time) -> String {
    datetime(t.to_datetime())
}

/// `t` as `2026-01-31 12:00:00 UTC`, for messages.
pub fn format_utc(t: SystemTime) -> String {
    let secs = unix_secs(t);
    match time::OffsetDateTime::from_unix_timestamp(secs) {
        Ok(t) => datetime(t),
        Err(_) => format!("{secs} s after the Unix epoch"),
    }
}

/// The one format of a time in messages: `2026-01-31 12:00:00 UTC`.
fn datetime(t: time::OffsetDateTime) -> String {
    format!(
        "{:04}-{:02}-{:02} {:02}:{:02}:{:02} UTC",
        t.year(),
        u8::from(t.month()),
        t.day(),
        t.hour(),
        t.minute(),
        t.second()
    )
}

/// Seconds since the Unix epoch (negative before it; saturating far away).
pub(crate) fn unix_secs(t: SystemTime) -> i64 {
    match t.duration_since(UNIX_EPOCH) {
        Ok(d) => i64::try_from(d.as_secs()).unwrap_or(i64::MAX),
        Err(e) => i64::try_from(e.duration().as_secs()).map_or(i64::MIN, |s| -s),
    }
}

/// The time `secs` after the Unix epoch (negative: before).
pub(crate) fn system_time(secs: i64) -> SystemTime {
    let d = Duration::from_secs(secs.unsigned_abs());
    if secs >= 0 {
        UNIX_EPOCH + d
    } else {
        UNIX_EPOCH - d
    }
}
