//! Helpers of the tests that start `diffusion` processes.

use std::fmt::Debug;
use std::path::PathBuf;
use std::process::{Child, Command, Output};
use std::time::{Duration, Instant};

use tokio::sync::{Mutex, MutexGuard};

/// The `diffusion` binary under test.
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_diffusion"))
}

/// Asks `child` to stop, as Ctrl-C/SIGTERM would.
pub fn sigterm(child: &Child) {
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
}

/// Waits for `child` to exit (killed after `within`): `(success, stdout, stderr)`.
pub fn finish(mut child: Child, within: Duration) -> (bool, String, String) {
    let deadline = Instant::now() + within;
    while child.try_wait().ok().flatten().is_none() {
        if Instant::now() > deadline {
            let _ = child.kill();
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = child.wait_with_output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// SIGTERM, then [`finish`].
pub fn stop(child: Child, within: Duration) -> (bool, String, String) {
    sigterm(&child);
    finish(child, within)
}

/// A loopback port free right now (the process that gets it binds it a moment later).
pub fn free_port() -> u16 {
    diffusion_node::loopback::free_port().expect("a free loopback port")
}

/// A fresh temporary directory `diffusion-<prefix>-<pid>-<name>`.
pub fn dir(prefix: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("diffusion-{prefix}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The contract's usage error: exit status 2 and one line on stderr that says `says` (`what`
/// names the case in a failure).
pub fn assert_usage_error(o: &Output, says: &str, what: &dyn Debug) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{what:?}: {err}");
    assert!(err.contains(says), "{what:?}: {err}");
    assert_eq!(err.trim().lines().count(), 1, "{what:?}: {err}");
}

/// Kills the children when the test ends, passed or not.
pub struct Children(pub Vec<Child>);

impl Drop for Children {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// A 3-node triangle with m = 6 and two schemes (`full` first, then `single-bit-sign`): small
/// enough for separate processes on two cores.
pub const SCENARIO: &str = r#"
name = "triangle"
iterations = 300
trials = 1
seed = 3
[topology]
kind = "edges"
nodes = 3
edges = [[1, 2], [2, 3], [1, 3]]
[combination]
rule = "scaled-metropolis"
alpha = 0.1
[data]
dimension = 6
regressor_variance = 0.1
noise_scale = 0.1
beta = "uniform"
target = "gaussian"
[[scheme]]
name = "full"
mu = 0.3
[[scheme]]
name = "single-bit-sign"
mu = 0.3
sigma = 0.01
projection_std = 0.1
"#;

/// Serializes the tests that start a network of processes (the tests of this binary run in
/// parallel threads, and two networks at once on two cores would slow each other into their
/// timeouts); the short commands of `cli` run beside them. Hold the guard for the whole test.
/// A panicking test releases it (tokio's mutex is not poisoned).
static NETWORKS: Mutex<()> = Mutex::const_new(());

/// [`NETWORKS`] for a synchronous test.
pub fn one_network_at_a_time() -> MutexGuard<'static, ()> {
    NETWORKS.blocking_lock()
}

/// [`NETWORKS`] for a test on a tokio runtime.
pub async fn one_network_at_a_time_async() -> MutexGuard<'static, ()> {
    NETWORKS.lock().await
}
