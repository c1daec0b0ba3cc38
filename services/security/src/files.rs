//! File names of a certificate directory and the one way this crate writes a file.
//!
//! Every file goes to a temporary name in the same directory and is renamed into place
//! once complete (and synced), so a crash leaves either the old file, the new one, or a
//! stray `.*.tmp` — never a truncated key that looks valid. Secrets are created 0600 from the
//! start rather than chmod-ed afterwards, so they are never readable by others even briefly.
//! Files that belong together (a renewed key and its certificate) are all written first and
//! renamed one after the other ([`write_atomic_all`]): a service that starts in between sees
//! a pair that does not match and says so (exit 2), never a half-written file.

use std::fs;
use std::io::Write;
use std::path::Path;

use crate::error::CertError;

/// The CA certificate (at the top and in every identity's subdirectory).
pub const CA_CERT: &str = "ca.pem";
/// The CA's private key (top level only; 0600).
pub const CA_KEY: &str = "ca.key";
/// An identity's certificate.
pub const CERT_FILE: &str = "cert.pem";
/// An identity's private key (0600).
pub const KEY_FILE: &str = "key.pem";
/// The router's access control, the value of zenoh's `access_control` key.
pub const ACL_FILE: &str = "acl.json5";
/// The control API's bearer token (0600; also in `control/`).
pub const TOKEN_FILE: &str = "token";

/// Who may read a file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Access {
    /// Readable by everyone (certificates, the ACL).
    Public,
    /// Owner only, 0600 (keys, the token).
    Secret,
}

/// Writes `contents` to `path` through a temporary file and a rename.
pub(crate) fn write_atomic(path: &Path, contents: &[u8], access: Access) -> Result<(), CertError> {
    write_atomic_all(&[(path, contents, access)])
}

/// Writes every `(path, contents, access)` to its temporary file, then renames them into
/// place in order (module docs). Nothing is renamed unless every file was written.
pub(crate) fn write_atomic_all(files: &[(&Path, &[u8], Access)]) -> Result<(), CertError> {
    let mut staged = Vec::with_capacity(files.len());
    for &(path, contents, access) in files {
        match stage(path, contents, access) {
            Ok(tmp) => staged.push((tmp, path)),
            Err(e) => {
                for (tmp, _) in &staged {
                    let _ = fs::remove_file(tmp);
                }
                return Err(e);
            }
        }
    }
    let mut result = Ok(());
    for (tmp, path) in &staged {
        if result.is_ok() {
            result = fs::rename(tmp, path).map_err(|source| CertError::Write {
                path: path.to_path_buf(),
                source,
            });
        }
        if result.is_err() {
            let _ = fs::remove_file(tmp);
        }
    }
    result
}

/// `contents` in a synced temporary file beside `path` (created with `access`): its path.
fn stage(path: &Path, contents: &[u8], access: Access) -> Result<std::path::PathBuf, CertError> {
    let write_err = |source| CertError::Write {
        path: path.to_path_buf(),
        source,
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp"));
    // A leftover from an interrupted run may have other permissions: start afresh.
    match fs::remove_file(&tmp) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(write_err(e)),
        _ => {}
    }
    let mut options = fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.mode(match access {
            Access::Public => 0o644,
            Access::Secret => 0o600,
        });
    }
    #[cfg(not(unix))]
    let _ = access;
    let result = options.open(&tmp).and_then(|mut file| {
        file.write_all(contents)?;
        file.sync_all()
    });
    if let Err(e) = result {
        let _ = fs::remove_file(&tmp);
        return Err(write_err(e));
    }
    Ok(tmp)
}
