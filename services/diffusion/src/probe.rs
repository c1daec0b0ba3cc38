//! `diffusion probe TARGET`: a health check for containers whose image holds nothing but the
//! `diffusion` binary (no shell, no curl). `http://...` must answer 2xx; `tcp/HOST:PORT` (a
//! zenoh endpoint) must accept a TCP connection. Exit 0 when healthy, 1 otherwise, with the
//! reason on stderr.

use std::net::ToSocketAddrs;
use std::time::Duration;

use anyhow::{Result, anyhow, bail};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// `http://HOST:PORT/PATH` (2xx is healthy) or `tcp/HOST:PORT` (a connection is healthy).
    target: String,
    /// Give up after this many seconds.
    #[arg(long, default_value_t = 3.0)]
    timeout_secs: f64,
}

pub fn run(args: Args) -> Result<()> {
    let timeout = Duration::try_from_secs_f64(args.timeout_secs)
        .ok()
        .filter(|d| !d.is_zero())
        .ok_or_else(|| {
            crate::UsageError(format!(
                "--timeout-secs must be > 0, got {}",
                args.timeout_secs
            ))
        })?;
    if let Some(addr) = args.target.strip_prefix("tcp/") {
        let addrs: Vec<_> = addr
            .to_socket_addrs()
            .map_err(|e| anyhow!("{addr}: {e}"))?
            .collect();
        for a in &addrs {
            if std::net::TcpStream::connect_timeout(a, timeout).is_ok() {
                return Ok(());
            }
        }
        bail!("{}: no connection", args.target);
    }
    if !args.target.starts_with("http://") {
        return Err(crate::UsageError(format!(
            "probe target must be http://... or tcp/HOST:PORT, got `{}`",
            args.target
        ))
        .into());
    }
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .http_status_as_error(false)
        .timeout_global(Some(timeout))
        .build()
        .into();
    let response = agent
        .get(&args.target)
        .call()
        .map_err(|e| anyhow!("{}: {e}", args.target))?;
    let status = response.status();
    if status.is_success() {
        Ok(())
    } else {
        bail!("{}: {status}", args.target)
    }
}
