//! Where the recording goes: a spawned `rerun` viewer, a web viewer served from this process,
//! an `.rrd` file, or memory (tests).
//!
//! | [`Sink`] | how | needs |
//! |---|---|---|
//! | `Spawn` | starts the `rerun` binary found on `PATH` (or reuses the viewer already listening on port 9876) and streams to it over gRPC | a `rerun` 0.36.3 on `PATH` (`pip install rerun-sdk==0.36.3` brings one) |
//! | `Serve` | a gRPC server and the web viewer (HTML + Wasm shipped inside the crate, works offline) in this process; open [`Dashboard::url`](crate::Dashboard::url) in a browser | nothing; binds [`DashboardSpec::bind_ip`](crate::DashboardSpec::bind_ip), 127.0.0.1 by default |
//! | `Rrd` | writes an `.rrd` file, complete (footer included) once [`Dashboard::finish`](crate::Dashboard::finish) returned | a writable path |
//! | `Memory` | keeps every message in memory ([`Dashboard::memory`](crate::Dashboard::memory)) | — |
//! | `Auto` | `Spawn` when a `rerun` executable is on the search path and a display is available (on Linux: `DISPLAY` or `WAYLAND_DISPLAY`), else, or when the viewer does not come up, `Serve` on free ports | — |
//!
//! A spawned viewer must listen on its port before the recording connects to it: rerun's gRPC
//! client would otherwise queue the whole recording and block at the end. If the viewer is
//! closed later, rerun drops what follows (the dashboard keeps running).
//!
//! Ports given as 0 are picked free on the bind address. The served gRPC server keeps up to
//! [`SERVER_MEMORY_LIMIT_BYTES`] of history for late viewers (the oldest is dropped first;
//! static data, such as the blueprint and the graph's edges, never). Everything is stopped when
//! the dashboard finishes.

use std::any::Any;
use std::ffi::{OsStr, OsString};
use std::net::{IpAddr, Ipv4Addr, SocketAddr, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use rerun::sink::MemorySinkStorage;
use rerun::{RecordingStream, RecordingStreamBuilder};

use crate::DashboardError;
use crate::blueprint::default_blueprint;
use crate::entities::APPLICATION_ID;

/// History the served gRPC server keeps for viewers that connect late.
pub const SERVER_MEMORY_LIMIT_BYTES: u64 = 1 << 30;
/// How long [`Sink::Serve`] waits for its gRPC server to listen.
const GRPC_STARTUP: Duration = Duration::from_secs(5);
/// How long [`Sink::Spawn`] waits for the viewer it started to listen.
const VIEWER_STARTUP: Duration = Duration::from_secs(10);

/// Where the recording goes (see the module docs).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Sink {
    /// [`Sink::Spawn`] when `rerun` is on the search path, else [`Sink::Serve`] on free ports.
    Auto,
    /// Spawn (or reuse) a native `rerun` viewer and stream to it.
    Spawn,
    /// Serve the web viewer (`web_port`) and the data over gRPC (`grpc_port`) from this
    /// process; 0 picks a free port.
    Serve { web_port: u16, grpc_port: u16 },
    /// Write an `.rrd` file.
    Rrd(PathBuf),
    /// Keep everything in memory.
    Memory,
}

impl Sink {
    /// What [`Sink::Auto`] picks first with this search path (`PATH`-like; `None`: the
    /// process's `PATH`); every other sink is itself. (Starting the dashboard also requires a
    /// display to spawn, and falls back to serving when the viewer does not come up.)
    pub fn resolve(&self, search_path: Option<&OsStr>) -> Sink {
        match self {
            Sink::Auto => match find_viewer(search_path) {
                Some(_) => Sink::Spawn,
                None => Sink::Serve {
                    web_port: 0,
                    grpc_port: 0,
                },
            },
            other => other.clone(),
        }
    }
}

/// The `rerun` executable on the search path (`None`: the process's `PATH`), if any.
pub fn find_viewer(search_path: Option<&OsStr>) -> Option<PathBuf> {
    let owned: Option<OsString> = match search_path {
        Some(p) => Some(p.to_os_string()),
        None => std::env::var_os("PATH"),
    };
    let path = owned?;
    std::env::split_paths(&path)
        .map(|dir| dir.join(format!("rerun{}", std::env::consts::EXE_SUFFIX)))
        .find(|candidate| is_executable(candidate))
}

fn is_executable(path: &Path) -> bool {
    let Ok(meta) = std::fs::metadata(path) else {
        return false;
    };
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        meta.is_file() && meta.permissions().mode() & 0o111 != 0
    }
    #[cfg(not(unix))]
    {
        meta.is_file()
    }
}

/// An open recording and what keeps its sink alive.
pub(crate) struct Opened {
    pub rec: RecordingStream,
    /// The resolved sink (never `Auto`).
    pub sink: Sink,
    /// The web viewer URL to open (served sinks).
    pub url: Option<String>,
    /// Where viewers and SDKs connect (`rerun+http://…/proxy`), for served and spawned sinks.
    pub grpc_url: Option<String>,
    pub memory: Option<MemorySinkStorage>,
    /// The web viewer's HTTP server: serves while held, stops when dropped.
    pub web_server: Option<Box<dyn Any + Send>>,
}

/// Opens `sink` for a network of `nodes` nodes named `network`, with the default blueprint.
pub(crate) fn open(
    sink: &Sink,
    network: &str,
    nodes: usize,
    bind_ip: IpAddr,
    search_path: Option<&OsStr>,
) -> Result<Opened, DashboardError> {
    let builder = || {
        RecordingStreamBuilder::new(APPLICATION_ID)
            .recording_name(format!("diffusion-net `{network}`"))
            // the RERUN environment variable must not silently turn the dashboard off
            .enabled(true)
            .with_blueprint(default_blueprint(nodes))
    };
    let mut opened = Opened {
        rec: RecordingStream::disabled(),
        sink: sink.clone(),
        url: None,
        grpc_url: None,
        memory: None,
        web_server: None,
    };
    let serve_instead = Sink::Serve {
        web_port: 0,
        grpc_port: 0,
    };
    let resolved = match sink {
        Sink::Auto => match find_viewer(search_path) {
            Some(executable) if has_display() => match spawn_viewer(builder(), &executable) {
                Ok((rec, grpc_url)) => {
                    opened.rec = rec;
                    opened.grpc_url = Some(grpc_url);
                    opened.sink = Sink::Spawn;
                    return Ok(opened);
                }
                Err(e) => {
                    tracing::warn!("dashboard: {e}; serving the web viewer instead");
                    serve_instead
                }
            },
            _ => serve_instead,
        },
        other => other.clone(),
    };
    opened.sink = resolved.clone();
    match &resolved {
        Sink::Memory => {
            let (rec, storage) = builder().memory()?;
            opened.rec = rec;
            opened.memory = Some(storage);
        }
        Sink::Rrd(path) => opened.rec = builder().save(path)?,
        Sink::Spawn => {
            let executable = find_viewer(search_path).ok_or(DashboardError::NoViewer)?;
            let (rec, grpc_url) = spawn_viewer(builder(), &executable)?;
            opened.rec = rec;
            opened.grpc_url = Some(grpc_url);
        }
        // (`Auto` became one of the others above)
        Sink::Auto => serve(&mut opened, builder(), bind_ip, 0, 0)?,
        Sink::Serve {
            web_port,
            grpc_port,
        } => serve(&mut opened, builder(), bind_ip, *web_port, *grpc_port)?,
    }
    Ok(opened)
}

/// The gRPC server (checked listening) and the web viewer pointing at it.
fn serve(
    opened: &mut Opened,
    builder: RecordingStreamBuilder,
    bind_ip: IpAddr,
    web_port: u16,
    grpc_port: u16,
) -> Result<(), DashboardError> {
    let grpc_port = port(bind_ip, grpc_port)?;
    let options = rerun::ServerOptions {
        memory_limit: rerun::MemoryLimit::from_bytes(SERVER_MEMORY_LIMIT_BYTES),
        ..Default::default()
    };
    opened.rec = builder.serve_grpc_opts(bind_ip.to_string(), grpc_port, options)?;
    let grpc = SocketAddr::new(connect_host(bind_ip), grpc_port);
    wait_listening("the rerun gRPC server", grpc, GRPC_STARTUP)?;
    let grpc_url = format!("rerun+http://{grpc}/proxy");
    let server = rerun::serve_web_viewer(rerun::web_viewer::WebViewerConfig {
        bind_ip: bind_ip.to_string(),
        web_port: web_port.into(),
        connect_to: vec![grpc_url.clone()],
        open_browser: false,
        ..Default::default()
    })
    .map_err(|e| DashboardError::WebViewer(e.to_string()))?;
    opened.url = Some(format!(
        "{}/?url={}",
        server.server_url(),
        grpc_url.replace('+', "%2B")
    ));
    opened.grpc_url = Some(grpc_url);
    opened.web_server = Some(Box::new(server));
    Ok(())
}

/// Whether process `pid` (a child we started) has exited: on Linux, gone from `/proc` or a
/// zombie; elsewhere unknown (false).
fn exited(pid: u32) -> bool {
    if !cfg!(target_os = "linux") {
        return false;
    }
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // the state follows the parenthesised command name
        Ok(stat) => stat
            .rsplit(')')
            .next()
            .is_some_and(|rest| rest.trim_start().starts_with('Z')),
        Err(e) => e.kind() == std::io::ErrorKind::NotFound,
    }
}

/// Whether a native window can open: on Linux, an X11 or Wayland display is set.
fn has_display() -> bool {
    if cfg!(target_os = "linux") {
        ["DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"]
            .iter()
            .any(|v| std::env::var_os(v).is_some_and(|x| !x.is_empty()))
    } else {
        true
    }
}

/// Starts `executable` (or finds the viewer already on its port), waits until it listens, and
/// only then connects: a gRPC client that never connects would queue the recording and block
/// at the end. The recording and the viewer's gRPC URL.
fn spawn_viewer(
    builder: RecordingStreamBuilder,
    executable: &Path,
) -> Result<(RecordingStream, String), DashboardError> {
    let options = rerun::SpawnOptions {
        executable_path: Some(executable.to_string_lossy().into_owned()),
        hide_welcome_screen: true,
        ..Default::default()
    };
    let info = rerun::spawn(&options).map_err(|e| DashboardError::Spawn(e.to_string()))?;
    let addr = SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), info.port);
    let started = Instant::now();
    while TcpStream::connect_timeout(&addr, Duration::from_millis(200)).is_err() {
        if info.child_pid.is_some_and(exited) {
            return Err(DashboardError::Spawn(format!(
                "{} exited at start (no display?)",
                executable.display()
            )));
        }
        if started.elapsed() >= VIEWER_STARTUP {
            return Err(DashboardError::NotListening {
                what: "the spawned rerun viewer",
                addr,
                waited: VIEWER_STARTUP,
            });
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let grpc_url = format!("rerun+http://{addr}/proxy");
    let rec = builder.connect_grpc_opts(grpc_url.clone())?;
    Ok((rec, grpc_url))
}

/// Where a client on this machine reaches a server bound to `bind_ip`.
fn connect_host(bind_ip: IpAddr) -> IpAddr {
    if bind_ip.is_unspecified() {
        IpAddr::V4(Ipv4Addr::LOCALHOST)
    } else {
        bind_ip
    }
}

/// `wanted`, checked free on `ip`, or a free port when 0. (rerun binds its gRPC server on a
/// thread of its own and only logs a failure, so a taken port is caught here.)
fn port(ip: IpAddr, wanted: u16) -> Result<u16, DashboardError> {
    let listener =
        TcpListener::bind(SocketAddr::new(ip, wanted)).map_err(|source| DashboardError::Port {
            addr: SocketAddr::new(ip, wanted),
            source,
        })?;
    let port = listener
        .local_addr()
        .map_err(|source| DashboardError::Port {
            addr: SocketAddr::new(ip, wanted),
            source,
        })?
        .port();
    Ok(port)
}

/// Waits until something listens on `addr` (`what`: the server's thread or process bound it).
fn wait_listening(
    what: &'static str,
    addr: SocketAddr,
    timeout: Duration,
) -> Result<(), DashboardError> {
    let started = Instant::now();
    loop {
        if TcpStream::connect_timeout(&addr, Duration::from_millis(200)).is_ok() {
            return Ok(());
        }
        if started.elapsed() >= timeout {
            return Err(DashboardError::NotListening {
                what,
                addr,
                waited: timeout,
            });
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_dir(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("diffusion-dashboard-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        dir
    }

    #[test]
    fn auto_spawns_only_when_rerun_is_on_the_search_path() {
        let empty = temp_dir("empty-path");
        assert_eq!(
            Sink::Auto.resolve(Some(empty.as_os_str())),
            Sink::Serve {
                web_port: 0,
                grpc_port: 0
            }
        );
        let with = temp_dir("with-rerun");
        let fake = with.join("rerun");
        std::fs::write(&fake, "#!/bin/sh\n").expect("fake rerun");
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).expect("chmod");
        }
        let path = std::env::join_paths([empty.clone(), with.clone()]).expect("join");
        assert_eq!(find_viewer(Some(&path)), Some(fake.clone()));
        assert_eq!(Sink::Auto.resolve(Some(&path)), Sink::Spawn);
        assert_eq!(
            Sink::Rrd("x.rrd".into()).resolve(Some(&path)),
            Sink::Rrd("x.rrd".into())
        );
        let _ = std::fs::remove_dir_all(empty);
        let _ = std::fs::remove_dir_all(with);
    }
}
