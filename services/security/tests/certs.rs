//! Generating a certificate directory and checking every identity's files against it.

mod common;

use std::fs;
use std::path::Path;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use common::TempDir;
use diffusion_security::{
    CA_CERT, CertError, CertOptions, Identity, Role, TlsFiles, access_control, check_identity,
    generate, generate_if_empty, identity, tls_files, zenoh_tls_inserts,
};
use rustls_pki_types::{CertificateDer, ServerName, UnixTime};
use webpki::{EndEntityCert, KeyUsage, anchor_from_trusted_cert};

const DAY: Duration = Duration::from_secs(86_400);

fn options(nodes: usize) -> CertOptions {
    let mut opts = CertOptions::new(nodes, "paper");
    opts.sans = [
        "router",
        "control",
        "localhost",
        "127.0.0.1",
        "10.1.2.3",
        "ctl.example.org",
    ]
    .map(String::from)
    .to_vec();
    opts
}

#[cfg(unix)]
fn mode(path: &Path) -> u32 {
    use std::os::unix::fs::PermissionsExt;
    fs::metadata(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .permissions()
        .mode()
        & 0o777
}

fn der(path: &Path) -> CertificateDer<'static> {
    let bytes = fs::read(path).expect("read PEM");
    let (_, pem) = x509_parser::pem::parse_x509_pem(&bytes).expect("PEM");
    CertificateDer::from(pem.contents)
}

/// What rustls checks of a peer: the chain to the CA for `usage`, and for a server its name.
fn webpki_verify(files: &TlsFiles, usage: KeyUsage, name: Option<&str>) -> Result<(), String> {
    let ca = der(&files.ca);
    let leaf = der(&files.cert);
    let anchor = anchor_from_trusted_cert(&ca).map_err(|e| e.to_string())?;
    let cert = EndEntityCert::try_from(&leaf).map_err(|e| e.to_string())?;
    let now = UnixTime::since_unix_epoch(
        SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_err(|e| e.to_string())?,
    );
    cert.verify_for_usage(
        webpki::ALL_VERIFICATION_ALGS,
        &[anchor],
        &[],
        now,
        usage,
        None,
        None,
    )
    .map_err(|e| e.to_string())?;
    if let Some(name) = name {
        let name = ServerName::try_from(name).map_err(|e| e.to_string())?;
        cert.verify_is_valid_for_subject_name(&name)
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

#[test]
fn every_identity_gets_valid_files() {
    let tmp = TempDir::new("all");
    let dir = tmp.0.join("certs");
    let generated = generate(&dir, &options(5)).expect("generate");
    assert_eq!(generated.identities.len(), 4 + 5);
    assert_eq!(generated.written.last(), Some(&dir.join(CA_CERT)));
    assert_eq!(generated.ca, dir.join("ca.pem"));
    assert_eq!(generated.ca_key, dir.join("ca.key"));
    assert!(generated.written.iter().all(|p| p.is_file()));
    let now = SystemTime::now();

    for who in identity::all(5, &[]) {
        let files = tls_files(&dir, &who);
        let sub = dir.join(who.common_name());
        assert_eq!(
            files,
            TlsFiles {
                ca: sub.join("ca.pem"),
                cert: sub.join("cert.pem"),
                key: sub.join("key.pem"),
            }
        );
        assert!(generated.identities.contains(&(who, files.clone())));
        assert_eq!(fs::read(&files.ca).ok(), fs::read(dir.join("ca.pem")).ok());
        #[cfg(unix)]
        assert_eq!(mode(&files.key), 0o600, "{}", files.key.display());
        let info = check_identity(&files, &who, now).unwrap_or_else(|e| panic!("{who}: {e}"));
        assert_eq!(info.common_name, who.common_name());
        let left = info.not_after.duration_since(now).expect("in the future");
        assert!(left > 824 * DAY && left <= 825 * DAY, "{left:?}");

        // As rustls sees it: every certificate is a client and a server certificate.
        webpki_verify(&files, KeyUsage::client_auth(), None)
            .unwrap_or_else(|e| panic!("{who} as client: {e}"));
        let cn = who.common_name();
        for name in [cn.as_str(), "localhost", "127.0.0.1"] {
            webpki_verify(&files, KeyUsage::server_auth(), Some(name))
                .unwrap_or_else(|e| panic!("{who} as server {name}: {e}"));
        }
        let extra = webpki_verify(&files, KeyUsage::server_auth(), Some("10.1.2.3"));
        let control = webpki_verify(&files, KeyUsage::server_auth(), Some("control"));
        let served = matches!(who, Identity::Router(_) | Identity::Control);
        assert_eq!(extra.is_ok(), served, "{who}: {extra:?}");
        assert_eq!(control.is_ok(), served || who == Identity::Control, "{who}");
    }
    webpki_verify(
        &tls_files(&dir, &Identity::ROUTER),
        KeyUsage::server_auth(),
        Some("ctl.example.org"),
    )
    .expect("extra DNS name");

    #[cfg(unix)]
    for secret in ["ca.key", "token", "control/token"] {
        assert_eq!(mode(&dir.join(secret)), 0o600, "{secret}");
    }
    let token = fs::read_to_string(dir.join("token")).expect("token");
    assert_eq!(token.len(), 64);
    assert!(token.bytes().all(|b| b.is_ascii_hexdigit()));
    assert_eq!(
        fs::read_to_string(dir.join("control/token")).ok(),
        Some(token)
    );

    let ca = fs::read(dir.join("ca.pem")).expect("ca");
    let (_, pem) = x509_parser::pem::parse_x509_pem(&ca).expect("PEM");
    let ca = pem.parse_x509().expect("X.509");
    assert!(ca.is_ca());
    assert_eq!(ca.subject().to_string(), "CN=diffusion-net CA paper");
    let key = fs::read_to_string(dir.join("ca.key")).expect("ca.key");
    assert!(rcgen::KeyPair::from_pem(&key).is_ok());

    let acl = fs::read_to_string(dir.join("acl.json5")).expect("acl");
    let acl: serde_json::Value = serde_json::from_str(&acl).expect("JSON");
    assert_eq!(acl, access_control("paper", 5, &[]));
    assert_eq!(acl["subjects"].as_array().map(Vec::len), Some(3 + 5 + 5));
    assert!(!dir.join(".ca.pem.tmp").exists());
}

#[test]
fn refuses_the_wrong_files() {
    let tmp = TempDir::new("wrong");
    let dir = tmp.0.join("one");
    let other = tmp.0.join("two");
    generate(&dir, &options(5)).expect("generate");
    generate(&other, &options(5)).expect("generate another CA");
    let now = SystemTime::now();
    let node = |k| tls_files(&dir, &Identity::Node(k));

    // Another identity's certificate.
    let err = check_identity(&node(3), &Identity::Node(5), now)
        .map(|_| ())
        .unwrap_err();
    assert!(matches!(err, CertError::WrongIdentity { .. }), "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains("`node-3`") && msg.contains("`node-5`"),
        "{msg}"
    );
    assert!(msg.contains("another identity"), "{msg}");

    // A certificate of another CA (same network, so the same issuer name: the signature
    // decides).
    let mut foreign = tls_files(&other, &Identity::Node(1));
    foreign.ca = node(1).ca;
    let err = check_identity(&foreign, &Identity::Node(1), now)
        .map(|_| ())
        .unwrap_err();
    assert!(matches!(err, CertError::WrongCa { .. }), "{err}");
    assert!(err.to_string().contains("not issued by the CA"), "{err}");

    // Another identity's key.
    let mut mismatched = node(1);
    mismatched.key = node(2).key;
    let err = check_identity(&mismatched, &Identity::Node(1), now)
        .map(|_| ())
        .unwrap_err();
    assert!(matches!(err, CertError::KeyMismatch { .. }), "{err}");
    assert!(err.to_string().contains("does not match"), "{err}");

    // Too late, and too early.
    let late = now + 900 * DAY;
    let err = check_identity(&node(1), &Identity::Node(1), late)
        .map(|_| ())
        .unwrap_err();
    assert!(matches!(err, CertError::Expired { .. }), "{err}");
    let early = now - 2 * DAY;
    let err = check_identity(&node(1), &Identity::Node(1), early)
        .map(|_| ())
        .unwrap_err();
    assert!(matches!(err, CertError::NotYetValid { .. }), "{err}");

    // A missing file, named.
    let missing = node(4);
    fs::remove_file(&missing.key).expect("remove");
    let err = check_identity(&missing, &Identity::Node(4), now)
        .map(|_| ())
        .unwrap_err();
    assert!(matches!(err, CertError::Read { .. }), "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains("private key") && msg.contains("node-4/key.pem"),
        "{msg}"
    );

    // Not a certificate.
    let garbage = node(2);
    fs::write(&garbage.cert, "not a certificate\n").expect("write");
    let err = check_identity(&garbage, &Identity::Node(2), now)
        .map(|_| ())
        .unwrap_err();
    assert!(matches!(err, CertError::BadCertificate { .. }), "{err}");
    // A key where the certificate should be.
    let mut swapped = node(3);
    swapped.cert = swapped.key.clone();
    let err = check_identity(&swapped, &Identity::Node(3), now)
        .map(|_| ())
        .unwrap_err();
    assert!(matches!(err, CertError::BadCertificate { .. }), "{err}");
}

#[test]
fn an_expired_certificate_is_refused() {
    let tmp = TempDir::new("expired");
    let now = SystemTime::now();
    let mut opts = options(1);
    opts.validity = Some((now - 30 * DAY, now - DAY));
    generate(&tmp.0, &opts).expect("generate");
    let err = check_identity(
        &tls_files(&tmp.0, &Identity::Node(1)),
        &Identity::Node(1),
        now,
    )
    .map(|_| ())
    .unwrap_err();
    assert!(matches!(err, CertError::Expired { .. }), "{err}");
    let msg = err.to_string();
    assert!(msg.contains("node-1/cert.pem expired on "), "{msg}");
    assert!(msg.ends_with(" UTC"), "{msg}");
}

#[test]
fn another_networks_ca_is_refused_by_name() {
    let tmp = TempDir::new("network");
    let paper = tmp.0.join("paper");
    let lab = tmp.0.join("lab");
    generate(&paper, &options(1)).expect("generate");
    generate(&lab, &CertOptions::new(1, "lab")).expect("generate");
    let mut files = tls_files(&lab, &Identity::Control);
    files.ca = paper.join("ca.pem");
    let err = check_identity(&files, &Identity::Control, SystemTime::now())
        .map(|_| ())
        .unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("CA lab") && msg.contains("CA paper"), "{msg}");
}

#[test]
fn generates_once() {
    let tmp = TempDir::new("once");
    let opts = options(2);
    let first = generate_if_empty(&tmp.0, &opts).expect("generate");
    assert!(first.is_some());
    let ca = fs::read(tmp.0.join("ca.pem")).expect("ca");
    assert!(generate_if_empty(&tmp.0, &opts).expect("second").is_none());
    let err = generate(&tmp.0, &opts).map(|_| ()).unwrap_err();
    assert!(matches!(err, CertError::AlreadyGenerated { .. }), "{err}");
    assert!(err.to_string().contains("ca.pem exists"), "{err}");
    assert_eq!(
        fs::read(tmp.0.join("ca.pem")).ok(),
        Some(ca),
        "left untouched"
    );
}

#[test]
fn a_container_with_only_its_subdirectory() {
    let tmp = TempDir::new("mount");
    let dir = tmp.0.join("certs");
    generate(&dir, &options(2)).expect("generate");
    let mounted = tmp.0.join("mounted");
    fs::create_dir(&mounted).expect("mkdir");
    for file in ["ca.pem", "cert.pem", "key.pem"] {
        fs::copy(dir.join("node-2").join(file), mounted.join(file)).expect("copy");
    }
    let files = tls_files(&mounted, &Identity::Node(2));
    assert_eq!(files.cert, mounted.join("cert.pem"));
    assert_eq!(files.ca, mounted.join("ca.pem"));
    check_identity(&files, &Identity::Node(2), SystemTime::now()).expect("flat layout");
    let err = check_identity(&files, &Identity::Node(1), SystemTime::now())
        .map(|_| ())
        .unwrap_err();
    assert!(matches!(err, CertError::WrongIdentity { .. }), "{err}");
    // Neither layout: the per-identity paths, so the error names what was expected.
    let empty = tls_files(&tmp.0.join("nowhere"), &Identity::Node(2));
    assert!(empty.cert.ends_with("node-2/cert.pem"));
}

#[test]
fn bad_options_are_refused() {
    let tmp = TempDir::new("bad");
    for network in ["", "a/b", "a*", "a b", "$x"] {
        let err = generate(&tmp.0, &CertOptions::new(1, network))
            .map(|_| ())
            .unwrap_err();
        assert!(
            matches!(err, CertError::InvalidNetwork(_)),
            "{network:?}: {err}"
        );
    }
    let mut opts = CertOptions::new(1, "paper");
    opts.sans = vec!["bad name!".to_owned()];
    let err = generate(&tmp.0, &opts).map(|_| ()).unwrap_err();
    assert!(err.to_string().contains("`bad name!`"), "{err}");
    assert!(!tmp.0.exists(), "nothing written for invalid options");
    let mut opts = CertOptions::new(1, "paper");
    opts.valid_days = 0;
    assert!(matches!(
        generate(&tmp.0, &opts),
        Err(CertError::InvalidValidity(_))
    ));
    let mut opts = CertOptions::new(1, "paper");
    let now = SystemTime::now();
    opts.validity = Some((now, now - DAY));
    assert!(matches!(
        generate(&tmp.0, &opts),
        Err(CertError::InvalidValidity(_))
    ));
    assert!(!tmp.0.join("ca.pem").exists());
}

#[test]
fn the_inserts_point_at_the_files() {
    let files = tls_files(Path::new("/certs"), &Identity::ROUTER);
    let inserts = zenoh_tls_inserts(&files, Role::Listener);
    for (key, value) in &inserts {
        let value: serde_json::Value = serde_json::from_str(value).expect("JSON");
        if key == "transport/link/tls/listen_certificate" {
            assert_eq!(value, "/certs/router/cert.pem");
        }
    }
    assert_eq!(inserts.len(), 7);
}
