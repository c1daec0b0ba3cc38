//! # diffusion-dashboard
//!
//! The live dashboard of diffusion-net: every node's telemetry over zenoh, logged to
//! [rerun](https://rerun.io) 0.36 (docs/contract.md, "The dashboard"), shown in a spawned native viewer, a web
//! viewer served from this process, or saved to an `.rrd` file.
//!
//! ```no_run
//! # async fn demo(session: zenoh::Session) -> Result<(), diffusion_dashboard::DashboardError> {
//! use std::sync::Arc;
//! use diffusion_dashboard::{Dashboard, DashboardSpec, Sink};
//! use diffusion_estimator::Scenario;
//! use tokio_util::sync::CancellationToken;
//!
//! let spec = DashboardSpec::new("paper", Arc::new(Scenario::paper_fig3()), Sink::Auto);
//! let dashboard = Dashboard::start(&session, spec, CancellationToken::new()).await?;
//! if let Some(url) = dashboard.url() {
//!     println!("open {url}");
//! }
//! // ... the network runs ...
//! let report = dashboard.finish().await?;
//! println!("{} reports logged, {} decimated", report.stats.logged, report.stats.decimated);
//! # Ok(()) }
//! ```
//! (Use a multi-thread tokio runtime: zenoh panics on the current-thread one.)
//!
//! ## Architecture
//!
//! | module | holds | why |
//! |---|---|---|
//! | [`entities`] | entity paths, timelines, the table of what is logged | one place for the logger, the blueprint, the tests and `check_rrd.py` |
//! | [`network_msd`] | [`NetworkMsd`]: when iteration `t` of `network/msd_db` is settled, and its value | nodes are never in step and some reports are decimated: the definition must be exact |
//! | [`logger`] | [`Logger`]: decoded messages → rerun log calls | pure (no zenoh, no clock, no thread), so the tests drive it into an in-memory recording |
//! | [`policy`] | [`Policy`]: queue size, thinning, timers | the decimation policy, documented in one place |
//! | `inbox` | the bounded queue between zenoh callbacks and the logging thread | callbacks must never block or grow memory |
//! | [`sink`] | [`Sink`]: spawn, serve, `.rrd`, memory | rerun's sinks differ in how they start, report their URL and finish |
//! | `blueprint` | the default layout | every sink opens on the same dashboard |
//! | `colormap` | MSD (dB) → node colour | |
//! | `dashboard` | [`Dashboard`]: subscriptions, the logging thread, `finish` | the only part that needs zenoh and tokio |
//!
//! Telemetry arrives at up to ~1000 reports/s per node; see [`policy`] for how the dashboard
//! keeps up and how it accounts for every report it does not log (never silently).
//!
//! ## Checking a recording
//!
//! `dashboard/check_rrd.py` reads an `.rrd` with rerun's Python SDK (`pip install
//! 'rerun-sdk[datafusion]==0.36.3'`) and validates `network/msd_db`. To attach a dashboard
//! to a running network for a while (it prints what it received, logged and decimated when
//! it stops):
//!
//! ```text
//! diffusion run --no-api &
//! timeout -s INT 10 diffusion dashboard --config config/network.toml \
//!     --connect tcp/127.0.0.1:7447 --rrd run.rrd
//! python3 dashboard/check_rrd.py run.rrd --min-rows 1000 --nodes 7
//! ```
//!
//! Rerun features: `sdk` (logging, `.rrd` files, spawning) and `web_viewer` (which implies
//! `server`: the gRPC server, and the web viewer's Wasm shipped inside the crate, so serving
//! works offline). Reading `.rrd` files back (the tests) uses rerun's own decoder, which `sdk`
//! already brings.

mod blueprint;
mod colormap;
mod dashboard;
pub mod entities;
mod error;
mod inbox;
pub mod logger;
pub mod network_msd;
pub mod policy;
pub mod sink;

pub use blueprint::default_blueprint;
pub use dashboard::{Dashboard, DashboardReport, DashboardSpec, DashboardStats};
pub use error::DashboardError;
pub use logger::{Logger, LoggerStats, Outcome, Refusal};
pub use network_msd::NetworkMsd;
pub use policy::Policy;
pub use sink::Sink;

/// The rerun crate this dashboard logs with (0.36.3), for callers that inspect recordings.
pub use rerun;
