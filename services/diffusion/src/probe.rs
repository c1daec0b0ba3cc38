//! `diffusion probe TARGET`: a health check for containers whose image holds nothing but the
//! `diffusion` binary (no shell, no curl). `http://...` must answer 2xx; `tcp/HOST:PORT` (a
//! zenoh endpoint) must accept a TCP connection. Exit 0 when healthy, 1 otherwise, with the
//! reason on stderr. `--body` prints what an `http(s)://` target answered, so that a JSON
//! endpoint can be read from inside such a container (`docker exec ... diffusion probe
//! https://127.0.0.1:8080/v1/nodes/4 --ca ... --body`).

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
    /// For an `https://` target: the CA certificate (PEM) to trust, e.g. the deployment's
    /// `ca.pem` (default: the public web CAs).
    #[arg(long, value_name = "FILE")]
    ca: Option<std::path::PathBuf>,
    /// For an `http(s)://` target: print the response body on stdout.
    #[arg(long)]
    body: bool,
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
    if !(args.target.starts_with("http://") || args.target.starts_with("https://")) {
        return Err(crate::UsageError(format!(
            "probe target must be http://..., https://... or tcp/HOST:PORT, got `{}`",
            args.target
        ))
        .into());
    }
    let mut tls = ureq::tls::TlsConfig::builder().provider(ureq::tls::TlsProvider::Rustls);
    if let Some(ca) = &args.ca {
        let pem = std::fs::read(ca)
            .map_err(|e| crate::UsageError(format!("--ca {}: {e}", ca.display())))?;
        let cert = ureq::tls::Certificate::from_pem(&pem)
            .map_err(|e| crate::UsageError(format!("--ca {}: {e}", ca.display())))?;
        tls = tls.root_certs(ureq::tls::RootCerts::new_with_certs(&[cert]));
    }
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .http_status_as_error(false)
        .timeout_global(Some(timeout))
        .tls_config(tls.build())
        .build()
        .into();
    let response = agent
        .get(&args.target)
        .call()
        .map_err(|e| anyhow!("{}: {e}", args.target))?;
    let status = response.status();
    if status.is_success() {
        if args.body {
            let text = response
                .into_body()
                .read_to_string()
                .map_err(|e| anyhow!("{}: the body: {e}", args.target))?;
            println!("{text}");
        }
        Ok(())
    } else {
        bail!("{}: {status}", args.target)
    }
}
