//! Where an identity's TLS files are, and the zenoh configuration that uses them.
//!
//! The crate does not depend on zenoh (the services already do, and the versions must stay
//! one): it returns `(key path, JSON5 value)` pairs for `zenoh::Config::insert_json5`.
//! TLS is the only protocol allowed, the links are mutual (each client presents its
//! identity's certificate, which is what the router's ACL matches), clients verify the
//! router's name, and a link is closed when a certificate on it expires rather than living on.

use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::files::{CA_CERT, CERT_FILE, KEY_FILE};
use crate::identity::Identity;

/// The three files an identity needs.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct TlsFiles {
    /// The CA certificate every peer is checked against.
    pub ca: PathBuf,
    /// The identity's certificate.
    pub cert: PathBuf,
    /// The identity's private key.
    pub key: PathBuf,
}

/// The files of `who` in the certificate directory `dir`: `dir/<cn>/{ca,cert,key}.pem`, or, when
/// there is no `dir/<cn>` but a `dir/cert.pem`, the flat `dir/{ca,cert,key}.pem` of a container
/// that mounted only its own subdirectory.
pub fn tls_files(dir: &Path, who: &Identity) -> TlsFiles {
    let own = dir.join(who.common_name());
    let base = if !own.exists() && dir.join(CERT_FILE).exists() {
        dir.to_path_buf()
    } else {
        own
    };
    TlsFiles {
        ca: base.join(CA_CERT),
        cert: base.join(CERT_FILE),
        key: base.join(KEY_FILE),
    }
}

/// Which side of the TLS links a process is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Role {
    /// It listens and presents a server certificate.
    Listener,
    /// Everyone but the routers: connects to a router and presents a client certificate.
    Client,
    /// A router of a mesh: it listens for its clients and connects to the other routers,
    /// presenting its certificate both ways.
    Router,
}

/// A path as a JSON5 string (lossy for a non-UTF-8 path, which zenoh could not take anyway).
fn json_path(path: &Path) -> String {
    Value::String(path.to_string_lossy().into_owned()).to_string()
}

/// The `(key path, JSON5 value)` pairs that make a zenoh session of `role` use `files` for
/// mutual TLS, for `zenoh::Config::insert_json5` in this order.
pub fn zenoh_tls_inserts(files: &TlsFiles, role: Role) -> Vec<(String, String)> {
    const TLS: &str = "transport/link/tls";
    let pairs: &[(&str, &str)] = match role {
        Role::Listener => &[("listen_certificate", "listen_private_key")],
        Role::Client => &[("connect_certificate", "connect_private_key")],
        Role::Router => &[
            ("listen_certificate", "listen_private_key"),
            ("connect_certificate", "connect_private_key"),
        ],
    };
    let mut inserts = vec![
        (
            "transport/link/protocols".to_owned(),
            r#"["tls"]"#.to_owned(),
        ),
        (format!("{TLS}/root_ca_certificate"), json_path(&files.ca)),
    ];
    for (cert_key, key_key) in pairs {
        inserts.push((format!("{TLS}/{cert_key}"), json_path(&files.cert)));
        inserts.push((format!("{TLS}/{key_key}"), json_path(&files.key)));
    }
    inserts.extend([
        (format!("{TLS}/enable_mtls"), "true".to_owned()),
        (format!("{TLS}/verify_name_on_connect"), "true".to_owned()),
        (format!("{TLS}/close_link_on_expiration"), "true".to_owned()),
    ]);
    inserts
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inserts_are_json() {
        let files = TlsFiles {
            ca: PathBuf::from("/certs/node-1/ca.pem"),
            cert: PathBuf::from("/certs/node-1/cert \"q\".pem"),
            key: PathBuf::from("/certs/node-1/key.pem"),
        };
        for role in [Role::Listener, Role::Client, Role::Router] {
            let inserts = zenoh_tls_inserts(&files, role);
            for (_, value) in &inserts {
                serde_json::from_str::<Value>(value).expect("valid JSON");
            }
            let get = |k: &str| {
                inserts
                    .iter()
                    .find(|(key, _)| key == k)
                    .map(|(_, v)| serde_json::from_str::<Value>(v).expect("JSON"))
            };
            assert_eq!(
                get("transport/link/protocols"),
                Some(serde_json::json!(["tls"]))
            );
            assert_eq!(
                get("transport/link/tls/root_ca_certificate"),
                Some(Value::from("/certs/node-1/ca.pem"))
            );
            assert_eq!(
                get("transport/link/tls/enable_mtls"),
                Some(Value::Bool(true))
            );
            let (cert, key, absent) = match role {
                Role::Router => {
                    for k in ["listen_certificate", "connect_certificate"] {
                        assert_eq!(
                            get(&format!("transport/link/tls/{k}")),
                            Some(Value::from("/certs/node-1/cert \"q\".pem"))
                        );
                    }
                    continue;
                }
                Role::Listener => (
                    "listen_certificate",
                    "listen_private_key",
                    "connect_certificate",
                ),
                Role::Client => (
                    "connect_certificate",
                    "connect_private_key",
                    "listen_certificate",
                ),
            };
            assert_eq!(
                get(&format!("transport/link/tls/{cert}")),
                Some(Value::from("/certs/node-1/cert \"q\".pem"))
            );
            assert_eq!(
                get(&format!("transport/link/tls/{key}")),
                Some(Value::from("/certs/node-1/key.pem"))
            );
            assert_eq!(get(&format!("transport/link/tls/{absent}")), None);
        }
    }
}
