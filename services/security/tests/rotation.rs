//! An offline CA, identities issued one at a time, and their renewal: the files a service
//! loads, checked as it checks them ([`check_identity`]), and what must never be there (the CA
//! key in an identity's directory).

mod common;

use std::fs;
use std::path::Path;
use std::time::{Duration, SystemTime};

use common::TempDir;
use diffusion_security::{
    Ca, CertError, CertOptions, DEFAULT_CA_VALID_DAYS, Identity, RenewOptions, RouterName,
    check_identity, generate, init_ca, issue, renew, scan, tls_files,
};

const DAY: Duration = Duration::from_secs(86_400);

fn options() -> CertOptions {
    let mut opts = CertOptions::new(3, "paper");
    opts.routers = vec![RouterName::new("a").unwrap(), RouterName::new("b").unwrap()];
    opts.sans = ["router", "control", "host-1.lan"]
        .map(String::from)
        .to_vec();
    opts
}

fn load(ca_dir: &Path) -> Ca {
    Ca::load(
        &ca_dir.join("ca.pem"),
        &ca_dir.join("ca.key"),
        SystemTime::now(),
    )
    .expect("the CA loads")
}

/// The names of the files in `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

/// The DNS names and IP addresses of a certificate, as text.
fn sans_of(cert: &Path) -> Vec<String> {
    let bytes = fs::read(cert).expect("cert");
    let (_, pem) = x509_parser::pem::parse_x509_pem(&bytes).expect("PEM");
    let x509 = pem.parse_x509().expect("X.509");
    let ext = x509
        .subject_alternative_name()
        .expect("SAN")
        .expect("has SANs");
    ext.value
        .general_names
        .iter()
        .map(|n| n.to_string())
        .collect()
}

/// No file under `dir`'s identity directories holds the CA key.
fn assert_no_ca_key_in_identities(dir: &Path, ca_key: &Path) {
    let ca_key = fs::read_to_string(ca_key).expect("CA key");
    for entry in fs::read_dir(dir).expect("dir") {
        let path = entry.expect("entry").path();
        if !path.is_dir() {
            continue;
        }
        for file in fs::read_dir(&path).expect("identity dir") {
            let file = file.expect("file").path();
            let text = fs::read_to_string(&file).unwrap_or_default();
            assert!(
                !text.contains(ca_key.trim()),
                "{} holds the CA key",
                file.display()
            );
            assert_ne!(file.file_name().and_then(|n| n.to_str()), Some("ca.key"));
        }
    }
}

#[test]
fn an_offline_ca_issues_identities_in_the_layout_a_container_mounts() {
    let tmp = TempDir::new("issue");
    let ca_dir = tmp.0.join("ca");
    let out = tmp.0.join("identities");
    let mut ca_options = options();
    ca_options.valid_days = DEFAULT_CA_VALID_DAYS;
    let made = init_ca(&ca_dir, &ca_options).expect("init");
    assert_eq!(names(&ca_dir), ["ca.key", "ca.pem"]);
    assert_eq!(made.ca_key, ca_dir.join("ca.key"));
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = fs::metadata(&made.ca_key).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600);
    }
    // once only
    let again = init_ca(&ca_dir, &options()).map(|_| ()).unwrap_err();
    assert!(
        matches!(again, CertError::AlreadyGenerated { .. }),
        "{again}"
    );

    let ca = load(&ca_dir);
    let now = SystemTime::now();
    let left = ca.not_after().duration_since(now).expect("future");
    let ca_days = DEFAULT_CA_VALID_DAYS;
    assert!(
        left > (ca_days - 1) * DAY && left <= ca_days * DAY,
        "{left:?}"
    );
    let opts = options();
    let a = RouterName::new("a").unwrap();
    let everyone = [
        Identity::Node(1),
        Identity::Node(3),
        Identity::Sensor(2),
        Identity::Control,
        Identity::Dashboard,
        Identity::Observer,
        Identity::Router(a),
    ];
    for who in everyone {
        let issued = issue(&out, &ca, &who, &opts, false).unwrap_or_else(|e| panic!("{who}: {e}"));
        let sub = out.join(who.common_name());
        assert_eq!(issued.files, tls_files(&out, &who));
        let mut expected = vec!["ca.pem", "cert.pem", "key.pem"];
        if who == Identity::Control {
            expected.push("token");
            assert_eq!(issued.token, Some(sub.join("token")));
        }
        assert_eq!(names(&sub), expected, "{who}");
        assert_eq!(
            fs::read(sub.join("ca.pem")).ok(),
            fs::read(ca_dir.join("ca.pem")).ok()
        );
        let info =
            check_identity(&issued.files, &who, now).unwrap_or_else(|e| panic!("{who}: {e}"));
        assert_eq!(info.not_after, issued.not_after);
        let days = issued.not_after.duration_since(now).expect("future");
        assert!(days > 824 * DAY && days <= 825 * DAY, "{who}: {days:?}");
        assert!(!issued.cut_to_ca);
    }
    // the routers' and control's extra names, the others' own
    let router = sans_of(&out.join("router-a/cert.pem"));
    assert!(
        router.contains(&"DNSName(host-1.lan)".to_string()),
        "{router:?}"
    );
    let sensor = sans_of(&out.join("sensor-2/cert.pem"));
    assert!(
        sensor.contains(&"DNSName(sensor-2)".to_string()),
        "{sensor:?}"
    );
    assert!(
        !sensor.contains(&"DNSName(host-1.lan)".to_string()),
        "{sensor:?}"
    );
    assert_no_ca_key_in_identities(&out, &ca_dir.join("ca.key"));
    assert!(!out.join("ca.key").exists());

    // identities the network does not have: refused, nothing written
    for who in [
        Identity::Node(4),
        Identity::Sensor(4),
        Identity::ROUTER,
        Identity::Router(RouterName::new("c").unwrap()),
    ] {
        let err = issue(&out, &ca, &who, &opts, false)
            .map(|_| ())
            .unwrap_err();
        assert!(
            matches!(err, CertError::NotInNetwork { .. }),
            "{who}: {err}"
        );
        let message = err.to_string();
        assert!(
            message.contains(&format!("`{who}`")) && message.contains("router-a, router-b"),
            "{message}"
        );
        assert!(!message.contains('\n'));
        assert!(!out.join(who.common_name()).exists(), "{who}");
    }
    // issued already: refused unless replaced; a replaced control keeps its token
    let token = fs::read_to_string(out.join("control/token")).expect("token");
    let err = issue(&out, &ca, &Identity::Control, &opts, false)
        .map(|_| ())
        .unwrap_err();
    assert!(matches!(err, CertError::AlreadyIssued { .. }), "{err}");
    let old_key = fs::read(out.join("control/key.pem")).expect("key");
    issue(&out, &ca, &Identity::Control, &opts, true).expect("replaced");
    assert_ne!(fs::read(out.join("control/key.pem")).ok(), Some(old_key));
    assert_eq!(
        fs::read_to_string(out.join("control/token")).ok(),
        Some(token)
    );
}

#[test]
fn identities_of_the_quick_start_and_of_an_offline_ca_interoperate() {
    // a quick-start directory's CA key issues an identity its nodes trust, and the CA outlives
    // the identities so that they can be renewed
    let tmp = TempDir::new("mixed");
    let dir = tmp.0.join("certs");
    let mut opts = options();
    opts.sensors = vec![3, 1, 3];
    let generated = generate(&dir, &opts).expect("generate");
    let whos: Vec<Identity> = generated.identities.iter().map(|(w, _)| *w).collect();
    assert_eq!(
        whos[whos.len() - 2..],
        [Identity::Sensor(1), Identity::Sensor(3)]
    );
    assert!(!dir.join("sensor-2").exists());
    assert_no_ca_key_in_identities(&dir, &dir.join("ca.key"));
    let ca = load(&dir);
    let ca_left = ca.not_after().duration_since(SystemTime::now()).unwrap();
    assert!(ca_left > 3649 * DAY, "{ca_left:?}");
    let issued = issue(&dir, &ca, &Identity::Sensor(2), &opts, false).expect("issue");
    check_identity(&issued.files, &Identity::Sensor(2), SystemTime::now()).expect("valid");
    // its CA copy is the quick start's
    assert_eq!(
        fs::read(&issued.files.ca).ok(),
        fs::read(dir.join("ca.pem")).ok()
    );
    // a sensor beyond the network is refused before anything is written
    let mut beyond = options();
    beyond.sensors = vec![4];
    let err = generate(&tmp.0.join("beyond"), &beyond)
        .map(|_| ())
        .unwrap_err();
    assert!(err.to_string().contains("`sensor-4`"), "{err}");
    assert!(!tmp.0.join("beyond").exists());
}

#[test]
fn renewal_replaces_what_expires_soon_with_a_new_key_and_the_same_names() {
    let tmp = TempDir::new("renew");
    let ca_dir = tmp.0.join("ca");
    let out = tmp.0.join("identities");
    init_ca(&ca_dir, &options()).expect("init");
    let ca = load(&ca_dir);
    let now = SystemTime::now();
    let mut soon = options();
    soon.validity = Some((now - DAY, now + 10 * DAY));
    let a = RouterName::new("a").unwrap();
    for who in [Identity::Node(2), Identity::Router(a), Identity::Control] {
        issue(&out, &ca, &who, &soon, false).expect("issue");
    }
    issue(&out, &ca, &Identity::Node(1), &options(), false).expect("issue");
    fs::create_dir_all(out.join("notes")).expect("a directory without a certificate");
    let before = |who: &str| {
        (
            fs::read(out.join(who).join("key.pem")).expect("key"),
            sans_of(&out.join(who).join("cert.pem")),
        )
    };
    let (old_router_key, router_sans) = before("router-a");
    let (old_node_key, _) = before("node-2");
    let old_node1 = fs::read(out.join("node-1/cert.pem")).expect("cert");
    let token = fs::read(out.join("control/token")).expect("token");

    let found = scan(&out).expect("scan");
    assert_eq!(found.found.len(), 4);
    let due: Vec<&str> = found
        .found
        .iter()
        .filter(|f| f.due(30 * DAY, now))
        .map(|f| f.common_name.as_str())
        .collect();
    assert_eq!(due, ["control", "node-2", "router-a"]);

    let opts = RenewOptions {
        within: 30 * DAY,
        valid_days: None,
        now,
    };
    let renewal = renew(&out, &ca, &opts).expect("renew");
    let renewed: Vec<String> = renewal
        .renewed
        .iter()
        .map(|r| r.identity.common_name())
        .collect();
    assert_eq!(renewed, ["control", "node-2", "router-a"]);
    let left: Vec<(&str, &str)> = renewal
        .left
        .iter()
        .map(|l| (l.common_name.as_str(), l.why.as_str()))
        .collect();
    assert_eq!(left, [("node-1", "not due")]);
    for r in &renewal.renewed {
        // the old lifetime (10 days and one), from now
        let days = r.not_after.duration_since(now).expect("future");
        assert!(
            days > 10 * DAY && days <= 11 * DAY + DAY,
            "{}: {days:?}",
            r.identity
        );
        assert!(r.not_after > r.old_not_after);
        // what a service loads when it restarts: the new expiry
        let info = check_identity(&tls_files(&out, &r.identity), &r.identity, now)
            .unwrap_or_else(|e| panic!("{}: {e}", r.identity));
        assert_eq!(info.not_after, r.not_after);
        assert!(!r.cut_to_ca);
    }
    let (new_router_key, new_router_sans) = before("router-a");
    assert_ne!(new_router_key, old_router_key, "a new key");
    assert_eq!(new_router_sans, router_sans, "the same names");
    assert!(new_router_sans.contains(&"DNSName(host-1.lan)".to_string()));
    assert_ne!(before("node-2").0, old_node_key);
    assert_eq!(fs::read(out.join("node-1/cert.pem")).ok(), Some(old_node1));
    assert_eq!(fs::read(out.join("control/token")).ok(), Some(token));
    assert_no_ca_key_in_identities(&out, &ca_dir.join("ca.key"));
    let stray: Vec<String> = names(&out.join("node-2"))
        .into_iter()
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(stray.is_empty(), "{stray:?}");

    // an explicit lifetime; one identity's own directory (as a container mounts it)
    let opts = RenewOptions {
        within: 100 * DAY,
        valid_days: Some(40),
        now,
    };
    let renewal = renew(&out.join("node-2"), &ca, &opts).expect("renew one");
    assert_eq!(renewal.renewed.len(), 1);
    let days = renewal.renewed[0].not_after.duration_since(now).unwrap();
    assert!(days > 39 * DAY && days <= 40 * DAY, "{days:?}");
}

#[test]
fn renewal_refuses_another_ca_and_stops_at_its_own() {
    let tmp = TempDir::new("refuse");
    let (one, two, out) = (tmp.0.join("one"), tmp.0.join("two"), tmp.0.join("out"));
    let now = SystemTime::now();
    let mut short_ca = options();
    short_ca.validity = Some((now - DAY, now + 20 * DAY));
    init_ca(&one, &short_ca).expect("a CA of 20 days");
    init_ca(&two, &options()).expect("another CA");
    let (ca_one, ca_two) = (load(&one), load(&two));
    // an identity cut to its CA's expiry, and said so
    let issued = issue(&out, &ca_one, &Identity::Node(1), &options(), false).expect("issue");
    assert!(issued.cut_to_ca);
    assert_eq!(issued.not_after, ca_one.not_after());
    issue(&out, &ca_one, &Identity::Node(2), &options(), false).expect("issue");
    let before = fs::read(out.join("node-1/cert.pem")).expect("cert");
    let opts = RenewOptions {
        within: 30 * DAY,
        valid_days: None,
        now,
    };
    // another CA's key: refused before anything is written
    let err = renew(&out, &ca_two, &opts).map(|_| ()).unwrap_err();
    assert!(matches!(err, CertError::WrongCa { .. }), "{err}");
    assert_eq!(fs::read(out.join("node-1/cert.pem")).ok(), Some(before));
    // its own: renewed, and still cut to the CA
    let opts = RenewOptions {
        valid_days: Some(30),
        ..opts
    };
    let renewal = renew(&out, &ca_one, &opts).expect("renew");
    assert_eq!(renewal.renewed.len(), 2);
    assert!(renewal.renewed.iter().all(|r| r.cut_to_ca));
    // a CA key that is not the CA certificate's; no identity under a directory
    let err = Ca::load(&one.join("ca.pem"), &two.join("ca.key"), now)
        .map(|_| ())
        .unwrap_err();
    assert!(matches!(err, CertError::KeyMismatch { .. }), "{err}");
    let err = Ca::load(&out.join("node-1/cert.pem"), &one.join("ca.key"), now)
        .map(|_| ())
        .unwrap_err();
    assert!(matches!(err, CertError::NotCa { .. }), "{err}");
    let empty = tmp.0.join("empty");
    fs::create_dir_all(&empty).expect("mkdir");
    let err = renew(&empty, &ca_one, &opts).map(|_| ()).unwrap_err();
    assert!(matches!(err, CertError::NoIdentities { .. }), "{err}");
}
