//! # diffusion-security: who may say what on a diffusion-net network
//!
//! Without this crate every process that can reach the zenoh router can publish any node's
//! update, overwrite the configuration or impersonate a node's liveliness token. With it,
//! every process holds a certificate naming exactly one [`Identity`] (`node-3`, `control`,
//! ...), all signed by one CA per network, the links are mutual TLS, and the router enforces
//! an access-control list keyed on the certificates' common names.
//!
//! - [`identity`]: the identities and their common names;
//! - [`certs`]: the CA, one certificate per identity, the ACL file and the API token, written
//!   once into a directory with one subdirectory per identity (what a container mounts);
//! - [`acl`]: the router's `access_control` configuration (default deny);
//! - [`zenoh_tls`]: where an identity's files are and the zenoh configuration keys that use
//!   them (this crate does not depend on zenoh: the caller applies them);
//! - [`check`]: the checks a process runs on its own files before opening a session, so a
//!   wrong, expired or mismatched certificate is one clear line instead of a TLS handshake
//!   failure on the router's side;
//! - [`rotation`]: a CA of its own (kept off the deployment's hosts), identities issued one at
//!   a time into the same layout, and renewal of those that expire soon.

#![forbid(unsafe_code)]

pub mod acl;
pub mod certs;
pub mod check;
pub mod error;
mod files;
pub mod identity;
pub mod rotation;
pub mod zenoh_tls;

pub use acl::{access_control, access_control_json5};
pub use certs::{
    CertOptions, DEFAULT_CA_VALID_DAYS, DEFAULT_VALID_DAYS, Generated, generate, generate_if_empty,
};
pub use check::{CertInfo, check_identity, format_utc};
pub use error::CertError;
pub use files::{ACL_FILE, CA_CERT, CA_KEY, CERT_FILE, KEY_FILE, TOKEN_FILE};
pub use identity::{Identity, ParseIdentityError, RouterName};
pub use rotation::{Ca, CaFiles, Issued, RenewOptions, Renewal, init_ca, issue, renew, scan};
pub use zenoh_tls::{Role, TlsFiles, tls_files, zenoh_tls_inserts};
