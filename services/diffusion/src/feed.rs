//! `diffusion feed --config FILE --node K [--csv FILE|-] [--rate-hz HZ] [--loop]`: the reference
//! sensor. It replays observations `(u, d)` into node `K`'s samples key
//! (`diffusion/<network>/node/<K>/samples`, the `Sample` message) for a node whose network file
//! says `[source] kind = "samples"`.
//!
//! Why a client of its own: on a secured network only `sensor-<K>` may put there (the router's
//! ACL), and that identity may do nothing else, so a sensor's certificate is worth little to a
//! thief. It runs as that identity, with its certificate from the network file's `[security]`
//! directory (`<certs>/sensor-<K>/`, or a directory of its own with `--certs`), as a client of
//! the routers that never gives up: with no router it waits and retries, like every client
//! ([`crate::session`]).
//!
//! It sends nothing into the void: while nobody subscribes to the key (node `K` not running,
//! no router link) it waits and says so, and resumes at the row it stopped at. Its pace is
//! bounded (`--rate-hz`, default the network file's node rate, or 1000 Hz where that is 0),
//! and a pause never turns into a burst. Progress goes to stderr every 2 s; Ctrl-C or SIGTERM
//! stops it cleanly (exit 0).
//!
//! The CSV format is the node's own `kind = "csv"` format ([`diffusion_node::source`]): one
//! row per observation, the `m` regressor values `u1..um` then `d`, comma-separated, with an
//! optional header row `u1,...,um,d`. Blank lines are skipped. A malformed row (another
//! number of values, a field that is not a finite number) is an error naming its line (exit
//! 2): a file is checked whole before anything is sent; on stdin, rows are sent as they come
//! and the first malformed one stops the feed.

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Result, anyhow};
use diffusion_node::NetworkFile;
use diffusion_proto::{Keys, Sample};
use diffusion_security::Identity;
use tokio::sync::mpsc;
use tokio::time::MissedTickBehavior;
use tokio_util::sync::CancellationToken;

use crate::UsageError;

/// The fastest `--rate-hz`.
const MAX_RATE_HZ: f64 = 100_000.0;
/// The rate when the network file's node rate is 0 (as fast as possible).
const DEFAULT_RATE_HZ: f64 = 1000.0;
/// How often progress is reported.
const PROGRESS_EVERY: Duration = Duration::from_secs(2);
/// Rows read ahead from stdin.
const STDIN_AHEAD: usize = 1024;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The network file (its network, scenario dimension m, node rate and [security]).
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
    /// The node to feed, 1..=N: puts on diffusion/<network>/node/<K>/samples as sensor-<K>.
    #[arg(long, value_name = "K")]
    node: usize,
    /// The observations: one row per sample, u1..um then d, comma-separated, optional
    /// header `u1,...,um,d`. `-` or absent: stdin.
    #[arg(long, value_name = "FILE")]
    csv: Option<PathBuf>,
    /// Samples per second (default: the network file's node.rate_hz, or 1000 where it is 0).
    #[arg(long, value_name = "HZ")]
    rate_hz: Option<f64>,
    /// Start the file again from its first row at its end, until stopped (not with stdin).
    #[arg(long = "loop")]
    repeat: bool,
    /// The sensor's certificate directory (its own ca.pem, cert.pem, key.pem, or one holding
    /// sensor-<K>/); default: the network file's [security] certs.
    #[arg(long, value_name = "DIR")]
    certs: Option<PathBuf>,
    /// Zenoh endpoint to connect to (repeatable; overrides the file's `[zenoh] connect`).
    #[arg(long = "connect", value_name = "ENDPOINT")]
    connect: Vec<String>,
}

/// One row of the CSV: `(line, u, d)`.
type Row = (usize, Vec<f64>, f64);

/// Parses CSV lines of `m` regressors and `d` (module docs), one at a time.
#[derive(Debug)]
struct Rows {
    m: usize,
    origin: String,
    /// Whether a non-blank line was seen (the header may only be the first).
    started: bool,
}

impl Rows {
    fn new(m: usize, origin: String) -> Self {
        Self {
            m,
            origin,
            started: false,
        }
    }

    /// Line `line` (1-based): a row, `None` for a blank line or the header, or the error.
    fn parse(&mut self, line: usize, text: &str) -> Result<Option<Row>, UsageError> {
        let text = text.trim();
        if text.is_empty() {
            return Ok(None);
        }
        let first = !self.started;
        self.started = true;
        let fields: Vec<&str> = text.split(',').map(str::trim).collect();
        let header: Vec<String> = (1..=self.m)
            .map(|j| format!("u{j}"))
            .chain(std::iter::once("d".to_string()))
            .collect();
        if first && fields.iter().copied().eq(header.iter().map(String::as_str)) {
            return Ok(None);
        }
        let err = |why: String| UsageError(format!("{}: line {line}: {why}", self.origin));
        let mut values = Vec::with_capacity(self.m + 1);
        for field in &fields {
            let x: f64 = field.parse().map_err(|_| {
                let hint = if first {
                    format!(" (a header must be `{}`)", header.join(","))
                } else {
                    String::new()
                };
                err(format!("`{field}` is not a number{hint}"))
            })?;
            if !x.is_finite() {
                return Err(err(format!("`{field}` is not finite")));
            }
            values.push(x);
        }
        if values.len() != self.m + 1 {
            let n = values.len();
            return Err(err(format!(
                "{n} value{}, expected {} (u1..u{} then d: the scenario has m = {})",
                if n == 1 { "" } else { "s" },
                self.m + 1,
                self.m,
                self.m
            )));
        }
        let d = values.pop().unwrap_or_default();
        Ok(Some((line, values, d)))
    }
}

/// Every row of the file `path` (checked whole).
fn read_file(path: &Path, m: usize) -> Result<Vec<Row>, UsageError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| UsageError(format!("--csv: cannot read {}: {e}", path.display())))?;
    let mut rows = Rows::new(m, path.display().to_string());
    let mut all = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if let Some(row) = rows.parse(i + 1, line)? {
            all.push(row);
        }
    }
    if all.is_empty() {
        return Err(UsageError(format!(
            "{}: no observations (one row per sample: u1..u{m} then d)",
            path.display()
        )));
    }
    Ok(all)
}

/// Where the rows come from.
enum Source {
    /// A file, read and checked before anything is sent.
    File {
        rows: Vec<Row>,
        next: usize,
        repeat: bool,
        passes: u64,
    },
    /// Stdin, read by a thread as rows are needed (bounded read-ahead).
    Stdin(mpsc::Receiver<Result<Row, UsageError>>),
}

impl Source {
    /// The next row; `None` at the end.
    async fn next(&mut self) -> Option<Result<Row, UsageError>> {
        match self {
            Source::File {
                rows,
                next,
                repeat,
                passes,
            } => {
                if *next >= rows.len() {
                    if !*repeat {
                        return None;
                    }
                    *next = 0;
                    *passes += 1;
                }
                let row = rows.get(*next).cloned();
                *next += 1;
                row.map(Ok)
            }
            Source::Stdin(rx) => rx.recv().await,
        }
    }

    /// `row 12 of 1000 (pass 3)`, or `line 12 of stdin`.
    fn position(&self, line: usize) -> String {
        match self {
            Source::File {
                rows, next, passes, ..
            } => {
                let pass = if *passes > 0 {
                    format!(", pass {}", passes + 1)
                } else {
                    String::new()
                };
                format!("row {next} of {}{pass}", rows.len())
            }
            Source::Stdin(_) => format!("line {line} of stdin"),
        }
    }
}

/// A thread that parses stdin into `tx`, stopping at the first error or when nobody listens.
fn read_stdin(m: usize) -> mpsc::Receiver<Result<Row, UsageError>> {
    let (tx, rx) = mpsc::channel(STDIN_AHEAD);
    std::thread::spawn(move || {
        let mut rows = Rows::new(m, "stdin".to_string());
        for (i, line) in std::io::stdin().lock().lines().enumerate() {
            let parsed = match line {
                Ok(text) => rows.parse(i + 1, &text),
                Err(e) => Err(UsageError(format!("stdin: line {}: {e}", i + 1))),
            };
            let stop = parsed.is_err();
            let sent = match parsed {
                Ok(None) => true,
                Ok(Some(row)) => tx.blocking_send(Ok(row)).is_ok(),
                Err(e) => tx.blocking_send(Err(e)).is_ok(),
            };
            if stop || !sent {
                return;
            }
        }
    });
    rx
}

pub fn run(args: Args) -> Result<()> {
    let mut file = NetworkFile::load(&args.config)?;
    file.zenoh.override_endpoints(&[], &args.connect);
    let scenario = file.scenario()?;
    let (nodes, m) = (scenario.nodes(), scenario.dimension());
    let k = args.node;
    if k == 0 || k > nodes {
        return Err(UsageError(format!(
            "--node {k} is not in the network (ids are 1..={nodes})"
        ))
        .into());
    }
    let node = u32::try_from(k).map_err(|_| UsageError(format!("--node {k} is too large")))?;
    let rate_hz = match args.rate_hz {
        Some(hz) => hz,
        None if file.node.rate_hz > 0.0 => file.node.rate_hz,
        None => DEFAULT_RATE_HZ,
    };
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= MAX_RATE_HZ) {
        return Err(UsageError(format!(
            "--rate-hz must be above 0 and at most {MAX_RATE_HZ}, got {rate_hz}"
        ))
        .into());
    }
    let csv = args.csv.filter(|p| p.as_os_str() != "-");
    if args.repeat && csv.is_none() {
        return Err(UsageError(
            "--loop replays a file from its start: give --csv FILE (stdin cannot be read twice)"
                .into(),
        )
        .into());
    }
    if let Some(dir) = &args.certs {
        if !file.secured() {
            return Err(UsageError(
                "--certs: the network file has no [security] section (a plaintext network takes no certificates)"
                    .into(),
            )
            .into());
        }
        // relative to where the command runs, not to the network file
        file.security.certs = Some(std::path::absolute(dir)?);
    }
    // a file is checked whole before anything is sent
    let mut source = match &csv {
        Some(path) => Source::File {
            rows: read_file(path, m)?,
            next: 0,
            repeat: args.repeat,
            passes: 0,
        },
        None => Source::Stdin(read_stdin(m)),
    };
    if !file.sensor_nodes(nodes)?.contains(&k) {
        eprintln!(
            "diffusion feed: warning: {}'s [source] does not give node {k} samples (kind = \"samples\", nodes): node {k} will not subscribe, and the feed waits for it",
            args.config.display()
        );
    }
    let who = Identity::Sensor(k);
    let config = file.zenoh_config_as(&who)?;
    crate::shutdown::init_logging();
    let rt = crate::shutdown::runtime()?;
    rt.block_on(async move {
        let shutdown = crate::shutdown::on_signal();
        let Some(opened) = crate::session::open(&file, &who, config, &shutdown).await? else {
            eprintln!("diffusion feed: stopped before a router answered: nothing sent");
            return Ok(());
        };
        let session = opened.session;
        let key = Keys::new(&file.network).samples(k);
        let result = send(&session, &key, node, rate_hz, &mut source, &shutdown).await;
        crate::shutdown::close(session).await;
        result
    })
}

/// Sends the rows of `source` on `key` at `rate_hz` until they end or `shutdown` (module docs).
async fn send(
    session: &zenoh::Session,
    key: &str,
    node: u32,
    rate_hz: f64,
    source: &mut Source,
    shutdown: &CancellationToken,
) -> Result<()> {
    let publisher = session
        .declare_publisher(key.to_string())
        .await
        .map_err(|e| anyhow!("zenoh: cannot declare a publisher on {key}: {e}"))?;
    let matched = Arc::new(AtomicBool::new(
        publisher
            .matching_status()
            .await
            .map(|s| s.matching())
            .unwrap_or(false),
    ));
    let _listener = {
        let matched = matched.clone();
        publisher
            .matching_listener()
            .callback(move |status| matched.store(status.matching(), Ordering::Relaxed))
            .await
            .map_err(|e| anyhow!("zenoh: cannot watch the subscribers of {key}: {e}"))?
    };
    let mut ticker = tokio::time::interval(Duration::from_secs_f64(1.0 / rate_hz));
    ticker.set_missed_tick_behavior(MissedTickBehavior::Delay);
    let started = Instant::now();
    let mut last_report = Instant::now();
    let (mut seq, mut sent_since) = (0u64, 0u64);
    let mut waiting_since: Option<Instant> = None;
    let mut line = 0;
    let stopped = loop {
        // nobody subscribes (node K not up, no router link): wait, send nothing meanwhile
        if !matched.load(Ordering::Relaxed) {
            if waiting_since.is_none() {
                eprintln!(
                    "diffusion feed: nobody subscribes to {key} (node {node} not running, or no router link): waiting, nothing sent meanwhile"
                );
                waiting_since = Some(Instant::now());
            }
            tokio::select! {
                _ = shutdown.cancelled() => break "stopped",
                _ = tokio::time::sleep(Duration::from_millis(50)) => continue,
            }
        }
        if let Some(since) = waiting_since.take() {
            eprintln!(
                "diffusion feed: node {node} subscribes to {key}: sending (waited {:.1} s)",
                since.elapsed().as_secs_f64()
            );
            ticker.reset();
        }
        tokio::select! {
            _ = shutdown.cancelled() => break "stopped",
            _ = ticker.tick() => {}
        }
        let row = tokio::select! {
            _ = shutdown.cancelled() => break "stopped",
            row = source.next() => row,
        };
        let (at, u, d) = match row {
            None => break "end of the data",
            Some(Err(e)) => {
                eprintln!("diffusion feed: {seq} samples sent before the error");
                return Err(e.into());
            }
            Some(Ok(row)) => row,
        };
        line = at;
        seq += 1;
        let sample = Sample { node, seq, u, d };
        if let Err(e) = publisher.put(sample.encode_to_vec()).await {
            tracing::warn!("feed: a put on {key} failed: {e}");
        }
        sent_since += 1;
        if last_report.elapsed() >= PROGRESS_EVERY {
            eprintln!(
                "diffusion feed: node {node}: {seq} samples sent ({:.0}/s), at {}",
                sent_since as f64 / last_report.elapsed().as_secs_f64(),
                source.position(line)
            );
            last_report = Instant::now();
            sent_since = 0;
        }
    };
    if stopped == "end of the data" {
        // let the last samples leave before the session closes
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let secs = started.elapsed().as_secs_f64();
    eprintln!(
        "diffusion feed: node {node}: {seq} samples sent in {secs:.1} s ({stopped}{})",
        if seq > 0 {
            format!(", last at {}", source.position(line))
        } else {
            String::new()
        }
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_with_and_without_a_header() {
        let mut rows = Rows::new(2, "t".into());
        assert!(rows.parse(1, " u1, u2 ,d ").unwrap().is_none());
        assert_eq!(
            rows.parse(2, "0.5,-1,0.25").unwrap(),
            Some((2, vec![0.5, -1.0], 0.25))
        );
        assert!(rows.parse(3, "   ").unwrap().is_none());
        // the header only as the first line
        let late = rows.parse(4, "u1,u2,d").unwrap_err().to_string();
        assert!(
            late.contains("line 4") && !late.contains("header"),
            "{late}"
        );
        let mut bare = Rows::new(2, "t".into());
        assert_eq!(
            bare.parse(1, "1e-3, 2, -3").unwrap(),
            Some((1, vec![1e-3, 2.0], -3.0))
        );
    }

    #[test]
    fn malformed_rows_name_their_line() {
        for (line, text, needle) in [
            (1, "a,b,d", "a header must be `u1,u2,d`"),
            (3, "1,2", "2 values, expected 3"),
            (3, "1,2,3,4", "4 values, expected 3"),
            (3, "1,x,3", "`x` is not a number"),
            (3, "1,NaN,3", "not finite"),
            (3, "1,inf,3", "not finite"),
            (3, "1,,3", "`` is not a number"),
        ] {
            let mut rows = Rows::new(2, "data.csv".into());
            if line > 1 {
                rows.parse(1, "0,0,0").unwrap();
            }
            let message = rows.parse(line, text).unwrap_err().to_string();
            assert!(
                message.starts_with(&format!("data.csv: line {line}: ")),
                "{message}"
            );
            assert!(message.contains(needle), "{text}: {message}");
        }
    }

    #[tokio::test]
    async fn a_file_is_read_whole_and_loops() {
        let dir = std::env::temp_dir().join(format!("diffusion-feed-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("rows.csv");
        std::fs::write(&path, "u1,d\n1,2\n\n3,4\n").unwrap();
        let rows = read_file(&path, 1).unwrap();
        assert_eq!(rows, [(2, vec![1.0], 2.0), (4, vec![3.0], 4.0)]);
        let mut source = Source::File {
            rows,
            next: 0,
            repeat: true,
            passes: 0,
        };
        let lines: Vec<usize> = {
            let mut v = Vec::new();
            for _ in 0..5 {
                v.push(source.next().await.unwrap().unwrap().0);
            }
            v
        };
        assert_eq!(lines, [2, 4, 2, 4, 2]);
        assert_eq!(source.position(2), "row 1 of 2, pass 3");
        std::fs::write(&path, "u1,d\n1,2\n3\n").unwrap();
        let message = read_file(&path, 1).unwrap_err().to_string();
        assert!(message.contains("line 3: 1 value, expected 2"), "{message}");
        std::fs::write(&path, "u1,d\n").unwrap();
        assert!(
            read_file(&path, 1)
                .unwrap_err()
                .to_string()
                .contains("no observations")
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
