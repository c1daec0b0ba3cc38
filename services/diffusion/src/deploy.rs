//! `diffusion deploy compose`: a container deployment written from a network file, for any
//! scenario: the compose file (one service per router and per node, control, the dashboard,
//! health checks, dependencies), its override for identities issued elsewhere, the network
//! file the containers read, and the identity plan (which volume holds which identity).
//!
//! Why generated: a deployment of 20 nodes is 20 node services, 20 certificate volumes and
//! every router, each written by hand otherwise, and nothing checks them. The checked-in
//! `docker-compose.yml` is this command's output for the paper network (a test says so), so
//! the one file the compose test exercises is the one the generator writes.
//!
//! The nodes are spread over the routers: every client lists every router and node `k` links
//! to the `((k-1) mod R)`-th first ([`NetworkFile::connect_for`](diffusion_node::NetworkFile)).

mod compose;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use diffusion_node::NetworkFile;

pub use compose::{Plan, compose_file, identity_plan, offline_ca_override};

use crate::UsageError;
use crate::router::port_of;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(Debug, clap::Subcommand)]
enum What {
    /// A compose deployment: docker-compose.yml, docker-compose.offline-ca.yml, the network
    /// file and the identity plan, into DIR.
    Compose(ComposeArgs),
}

#[derive(Debug, clap::Args)]
struct ComposeArgs {
    /// The network file (its scenario gives the nodes; its [routers], if any, the routers).
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
    /// How many routers (`router-a`, `router-b`, ...); default: the file's [routers], or 2.
    #[arg(long, value_name = "R")]
    routers: Option<usize>,
    /// A node that may take its data from a `sensor<K>` service (profile `sensor`;
    /// repeatable).
    #[arg(long = "sensor", value_name = "K")]
    sensors: Vec<usize>,
    /// Where the containers' network file goes, relative to DIR (mounted at /etc/diffusion).
    #[arg(long, value_name = "PATH", default_value = "config")]
    config_dir: String,
    /// The directory to write into (created if missing).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Replace files that are there.
    #[arg(long)]
    force: bool,
}

/// The files of a deployment, by path relative to its directory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Deployment {
    pub files: Vec<(PathBuf, String)>,
    pub plan: Plan,
}

/// The largest router count (the router names `a`..`z`).
pub const MAX_ROUTERS: usize = 26;

/// The deployment of the network file `text` (read from `path`, for its relative paths).
pub fn deployment(
    path: &Path,
    text: &str,
    routers: Option<usize>,
    sensors: &[usize],
    config_dir: &str,
) -> Result<Deployment, UsageError> {
    let base = path.parent().unwrap_or(Path::new("."));
    let origin = path.display().to_string();
    let file =
        NetworkFile::from_toml(text, &origin, base).map_err(|e| UsageError(e.to_string()))?;
    let scenario = file
        .deployment_scenario()
        .map_err(|e| UsageError(e.to_string()))?
        .0;
    let nodes = scenario.nodes();
    let config_dir = config_dir.trim_end_matches('/').to_string();
    if config_dir.is_empty() || config_dir.starts_with('/') || config_dir.contains("..") {
        return Err(UsageError(format!(
            "--config-dir {config_dir:?}: a path inside the output directory"
        )));
    }
    let mut sensors = sensors.to_vec();
    sensors.sort_unstable();
    sensors.dedup();
    if let Some(k) = sensors.iter().find(|&&k| k == 0 || k > nodes) {
        return Err(UsageError(format!(
            "--sensor {k}: the network has nodes 1..={nodes}"
        )));
    }
    let wanted = routers.unwrap_or(if file.routers.is_empty() {
        2
    } else {
        file.routers.len()
    });
    if !(1..=MAX_ROUTERS).contains(&wanted) {
        return Err(UsageError(format!(
            "--routers {wanted}: 1..={MAX_ROUTERS} routers"
        )));
    }
    // the file's routers when they are what is asked for, else router-a.. on port 7447
    let from_file: Vec<(String, u16)> = file
        .routers
        .iter()
        .map(|(name, endpoint)| (name.clone(), port_of(endpoint).unwrap_or(7447)))
        .collect();
    let keep = from_file.len() == wanted;
    let router_list: Vec<(String, u16)> = if keep {
        from_file
    } else {
        (0..wanted)
            .map(|i| (char::from(b'a' + i as u8).to_string(), 7447))
            .collect()
    };
    let mut network = text.to_string();
    if !keep {
        let body: String = router_list
            .iter()
            .map(|(name, port)| format!("{name} = \"tls/router-{name}:{port}\"\n"))
            .collect();
        network = set_table(&network, "routers", &body);
    }
    if !file.secured() {
        network = set_table(&network, "security", "certs = \"/certs\"\n");
    }
    if file.control.is_none() {
        network = set_table(
            &network,
            "control",
            "listen = \"0.0.0.0:8080\"\ntoken_file = \"/certs/control/token\"\nstate_file = \"/var/lib/diffusion/control.json\"\n",
        );
    }
    // a scenario file goes beside the network file, which names it there
    let mut extra = Vec::new();
    if !diffusion_estimator::scenario::BUILT_IN.contains(&file.scenario.as_str()) {
        let source = file.resolve_path(Path::new(&file.scenario));
        let name = source
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .ok_or_else(|| UsageError(format!("scenario {:?}: not a file", file.scenario)))?;
        let content = std::fs::read_to_string(&source)
            .map_err(|e| UsageError(format!("scenario {}: {e}", source.display())))?;
        if file.scenario != name {
            network = set_key(&network, "scenario", &format!("{name:?}"));
        }
        extra.push((PathBuf::from(&config_dir).join(&name), content));
    }
    // what was written is a network file the services accept (its scenario was checked
    // above, where it is now)
    NetworkFile::from_toml(&network, &origin, base)
        .map_err(|e| UsageError(format!("the network file written: {e}")))?;
    let plan = Plan {
        network: file.network.clone(),
        scenario: file.scenario.clone(),
        nodes,
        routers: router_list,
        sensors,
        config_dir: config_dir.clone(),
    };
    let dir = PathBuf::from(&config_dir);
    Ok(Deployment {
        files: vec![
            (PathBuf::from("docker-compose.yml"), compose_file(&plan)),
            (
                PathBuf::from("docker-compose.offline-ca.yml"),
                offline_ca_override(&plan),
            ),
            (dir.join("network.toml"), network),
            (dir.join("identities.md"), identity_plan(&plan)),
        ]
        .into_iter()
        .chain(extra)
        .collect(),
        plan,
    })
}

/// `text` with its top-level key `key` (before any table) set to `value` (TOML).
fn set_key(text: &str, key: &str, value: &str) -> String {
    let mut in_tables = false;
    let mut out = String::new();
    for line in text.lines() {
        let trimmed = line.trim_start();
        in_tables |= trimmed.starts_with('[');
        let is_key = trimmed
            .strip_prefix(key)
            .is_some_and(|rest| rest.trim_start().starts_with('='));
        if !in_tables && is_key {
            out.push_str(&format!("{key} = {value}\n"));
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    out
}

/// `text` with its top-level table `[name]` replaced by `body` (or `body` appended as one).
fn set_table(text: &str, name: &str, body: &str) -> String {
    let header = format!("[{name}]");
    let mut out = String::new();
    let mut skipping = false;
    for line in text.lines() {
        let trimmed = line.trim();
        if trimmed.starts_with('[') {
            skipping = trimmed == header;
        }
        if !skipping {
            out.push_str(line);
            out.push('\n');
        }
    }
    if !out.ends_with("\n\n") {
        out.push('\n');
    }
    out.push_str(&header);
    out.push('\n');
    out.push_str(body);
    out
}

pub fn run(args: Args) -> Result<()> {
    let What::Compose(a) = args.what;
    let text = std::fs::read_to_string(&a.config)
        .map_err(|e| UsageError(format!("{}: {e}", a.config.display())))?;
    let d = deployment(&a.config, &text, a.routers, &a.sensors, &a.config_dir)?;
    if !a.force
        && let Some((path, _)) = d.files.iter().find(|(p, content)| {
            std::fs::read_to_string(a.out.join(p)).is_ok_and(|old| old != *content)
        })
    {
        return Err(UsageError(format!(
            "{} exists and differs: pass --force to replace it",
            a.out.join(path).display()
        ))
        .into());
    }
    for (path, content) in &d.files {
        let path = a.out.join(path);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("cannot create {}", parent.display()))?;
        }
        std::fs::write(&path, content)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    let p = &d.plan;
    eprintln!(
        "diffusion deploy: network `{}`: {} nodes over {} routers ({}), {} identities, in {}; `docker compose up -d` there runs it",
        p.network,
        p.nodes,
        p.routers.len(),
        p.routers
            .iter()
            .map(|(n, _)| format!("router-{n}"))
            .collect::<Vec<_>>()
            .join(", "),
        p.identities().len(),
        a.out.display()
    );
    for (path, _) in &d.files {
        println!("{}", a.out.join(path).display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn repo() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
    }

    /// The compose network file, its path and its text with `scenario` replaced.
    fn network_file(scenario: &str) -> (PathBuf, String) {
        let path = repo().join("config/docker/network.toml");
        let text = std::fs::read_to_string(&path)
            .expect("the compose network file")
            .replace(
                "scenario = \"paper-fig3\"",
                &format!("scenario = \"{scenario}\""),
            );
        (path, text)
    }

    /// The checked-in compose files, network file and identity plan are the generator's
    /// output for the paper network (`diffusion deploy compose --config
    /// config/docker/network.toml --sensor 2 --config-dir config/docker --out .`).
    #[test]
    fn the_checked_in_deployment_is_the_generators_output() {
        let root = repo();
        let path = root.join("config/docker/network.toml");
        let text = std::fs::read_to_string(&path).expect("the compose network file");
        let d = deployment(&path, &text, None, &[2], "config/docker").expect("generates");
        for (file, content) in &d.files {
            let checked_in = std::fs::read_to_string(root.join(file))
                .unwrap_or_else(|e| panic!("{}: {e}", file.display()));
            assert!(
                checked_in == *content,
                "{} differs from the generator's output: run `diffusion deploy compose --config config/docker/network.toml --sensor 2 --config-dir config/docker --out . --force`",
                file.display()
            );
        }
    }

    /// A scenario file goes beside the network file, named there by its file name.
    #[test]
    fn a_scenario_file_goes_with_the_deployment() {
        let (path, text) = network_file("../../scenarios/rgg-20.toml");
        let d = deployment(&path, &text, Some(2), &[], "config").expect("generates");
        assert_eq!(d.plan.nodes, 20);
        let names: Vec<String> = d
            .files
            .iter()
            .map(|(p, _)| p.display().to_string())
            .collect();
        assert!(
            names.contains(&"config/rgg-20.toml".to_string()),
            "{names:?}"
        );
        let network = &d.files[2].1;
        assert!(
            network.contains("\nscenario = \"rgg-20.toml\"\n"),
            "{network}"
        );
        assert!(d.files[0].1.contains("\n  node20:\n"));
    }

    #[test]
    fn any_size_spreads_over_the_routers_it_is_given() {
        let root = repo();
        let (path, text) = network_file("frontier-rgg");
        let d = deployment(&path, &text, Some(3), &[], "deploy").expect("generates");
        let n = d.plan.nodes;
        assert!(n > 7, "{n}");
        let compose = &d.files[0].1;
        for k in 1..=n {
            assert!(compose.contains(&format!("\n  node{k}:\n")), "node{k}");
            assert!(
                compose.contains(&format!("\n  certs-node-{k}:\n")),
                "certs-node-{k}"
            );
        }
        for r in ["a", "b", "c"] {
            assert!(
                compose.contains(&format!("\n  router-{r}:\n")),
                "router-{r}"
            );
        }
        assert!(compose.contains("${ZENOH_PORT_C:-7449}:7447"));
        let network = &d.files[2].1;
        let file = NetworkFile::from_toml(network, "generated", &root.join("config/docker"))
            .expect("a network file");
        assert_eq!(file.routers.len(), 3);
        // node k starts from router ((k-1) mod 3)
        let first = |k: usize| file.connect_for(&diffusion_security::Identity::Node(k))[0].clone();
        assert_eq!(first(1), "tls/router-a:7447");
        assert_eq!(first(2), "tls/router-b:7447");
        assert_eq!(first(6), "tls/router-c:7447");
        assert!(deployment(&path, &text, Some(0), &[], "deploy").is_err());
        assert!(deployment(&path, &text, None, &[n + 1], "deploy").is_err());
        assert!(deployment(&path, &text, None, &[], "../x").is_err());
    }
}
