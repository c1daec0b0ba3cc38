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
//!
//! `--hosts` spreads the same deployment over several machines ([`hosts`] places each
//! identity): one compose file per host, each holding only its own services, the identities
//! issued into one bundle per host ([`identities`]: a host holds its own services' keys and
//! no other's), and a Docker Swarm stack of the whole ([`stack`]).

mod compose;
mod hosts;
mod identities;
mod stack;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use diffusion_node::NetworkFile;

pub use compose::{
    Plan, compose_file, host_compose_file, host_identity_plan, identity_plan, offline_ca_override,
};
pub use hosts::{Host, Hosts};
pub use stack::{StackFiles, Versions, stack_file};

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
    /// file and the identity plan, into DIR; with --hosts, one compose file and identity
    /// bundle per host and a Docker Swarm stack.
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
    /// Spread the deployment over these hosts (`name` or `name=address`, comma-separated):
    /// one compose file and one bundle of identities per host under DIR/hosts/<name>/, and
    /// a Docker Swarm stack file (DIR/stack.yml).
    #[arg(long, value_name = "HOST[=ADDR],...", value_delimiter = ',')]
    hosts: Vec<String>,
    /// Run an identity on another host than the default (`node-3=site-b`; repeatable; with
    /// --hosts).
    #[arg(long = "place", value_name = "IDENTITY=HOST", requires = "hosts")]
    places: Vec<String>,
    /// The CA that issues the hosts' identities (the directory of `diffusion certs init`;
    /// default: DIR/ca, made the first time; with --hosts). Keep it off the hosts.
    #[arg(long, value_name = "DIR", requires = "hosts")]
    ca: Option<PathBuf>,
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
    /// Where each identity runs, over several hosts (`--hosts`).
    pub hosts: Option<Hosts>,
}

/// The hosts of a deployment over several (`--hosts`, `--place`).
#[derive(Debug, Clone, Copy)]
pub struct Placement<'a> {
    /// `name[=address]` each.
    pub hosts: &'a [String],
    /// `identity=host` each.
    pub places: &'a [String],
}

impl Deployment {
    /// The stack file (`stack.yml`) of a deployment over several hosts, with the versions of
    /// the identities it was issued.
    pub fn stack(&self, versions: &Versions) -> Option<(PathBuf, String)> {
        let hosts = self.hosts.as_ref()?;
        let scenario = self
            .files
            .iter()
            .filter_map(|(p, _)| p.strip_prefix("stack").ok())
            .map(|p| p.display().to_string())
            .find(|name| name != "network.toml")
            .map(|name| (name.clone(), format!("stack/{name}")));
        let files = StackFiles {
            network: "stack/network.toml".into(),
            scenario,
        };
        Some((
            PathBuf::from("stack.yml"),
            stack_file(&self.plan, hosts, &files, versions),
        ))
    }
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
    placement: Option<Placement<'_>>,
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
    let names: Vec<String> = if keep {
        from_file.iter().map(|(n, _)| n.clone()).collect()
    } else {
        (0..wanted)
            .map(|i| char::from(b'a' + i as u8).to_string())
            .collect()
    };
    // one host: the file's routers when they are what is asked for, else router-a.. on port
    // 7447 (each its own container); several: one port each (7447, 7448, ...), as two
    // routers on one host need
    let router_list: Vec<(String, u16)> = match (&placement, keep) {
        (None, true) => from_file,
        (None, false) => names.iter().map(|n| (n.clone(), 7447)).collect(),
        (Some(_), _) => names
            .iter()
            .enumerate()
            .map(|(i, n)| (n.clone(), 7447 + i as u16))
            .collect(),
    };
    let mut network = text.to_string();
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
    let mut scenario_file = None;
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
        scenario_file = Some((name, content));
    }
    let with_routers = |endpoint: &dyn Fn(&str, u16) -> String| {
        let body: String = router_list
            .iter()
            .map(|(name, port)| format!("{name} = \"{}\"\n", endpoint(name, *port)))
            .collect();
        let written = set_table(&network, "routers", &body);
        // what was written is a network file the services accept (its scenario was checked
        // above, where it is now)
        NetworkFile::from_toml(&written, &origin, base)
            .map_err(|e| UsageError(format!("the network file written: {e}")))?;
        Ok::<String, UsageError>(written)
    };
    let by_service_name = |name: &str, port: u16| format!("tls/router-{name}:{port}");
    let plan = Plan {
        network: file.network.clone(),
        scenario: file.scenario.clone(),
        nodes,
        routers: router_list.clone(),
        sensors,
        config_dir: config_dir.clone(),
    };
    let dir = PathBuf::from(&config_dir);
    // the network file and its scenario into `dir`
    let config_files = |dir: &Path, network: String| {
        let mut files = vec![(dir.join("network.toml"), network)];
        if let Some((name, content)) = &scenario_file {
            files.push((dir.join(name), content.clone()));
        }
        files
    };
    let Some(placement) = placement else {
        let network = if keep {
            NetworkFile::from_toml(&network, &origin, base)
                .map_err(|e| UsageError(format!("the network file written: {e}")))?;
            network
        } else {
            with_routers(&by_service_name)?
        };
        let mut files = vec![
            (PathBuf::from("docker-compose.yml"), compose_file(&plan)),
            (
                PathBuf::from("docker-compose.offline-ca.yml"),
                offline_ca_override(&plan),
            ),
        ];
        let mut config = config_files(&dir, network);
        let scenario = (config.len() > 1).then(|| config.remove(1));
        files.extend(config);
        files.push((dir.join("identities.md"), identity_plan(&plan)));
        files.extend(scenario);
        return Ok(Deployment {
            files,
            plan,
            hosts: None,
        });
    };
    let hosts = Hosts::place(&plan, placement.hosts, placement.places)?;
    let by_address =
        |name: &str, port: u16| hosts.host_of(&format!("router-{name}")).endpoint(port);
    let host_network = with_routers(&by_address)?;
    let stack_network = with_routers(&by_service_name)?;
    let mut files = vec![(
        PathBuf::from("identities.md"),
        host_identity_plan(&plan, &hosts),
    )];
    for (h, host) in hosts.hosts.iter().enumerate() {
        let root = Path::new("hosts").join(&host.name);
        files.push((
            root.join("docker-compose.yml"),
            host_compose_file(&plan, &hosts, h),
        ));
        files.extend(config_files(&root.join(&dir), host_network.clone()));
    }
    files.extend(config_files(Path::new("stack"), stack_network));
    Ok(Deployment {
        files,
        plan,
        hosts: Some(hosts),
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

/// `text` with the body of its top-level table `[name]` replaced by `body`, where the table
/// is (its comments stay with it), or `body` appended as one.
fn set_table(text: &str, name: &str, body: &str) -> String {
    let header = format!("[{name}]");
    let mut out = String::new();
    let mut skipping = false;
    let mut written = false;
    for line in text.lines() {
        let trimmed = line.trim();
        if trimmed.starts_with('[') {
            skipping = trimmed == header;
            if skipping && !written {
                out.push_str(&header);
                out.push('\n');
                out.push_str(body);
                out.push('\n');
                written = true;
            }
        }
        if !skipping {
            out.push_str(line);
            out.push('\n');
        }
    }
    if !written {
        if !out.ends_with("\n\n") {
            out.push('\n');
        }
        out.push_str(&header);
        out.push('\n');
        out.push_str(body);
    }
    out
}

/// The first of `files` that is in `out` and differs, unless `force`.
fn refuse_to_replace(out: &Path, files: &[(PathBuf, String)], force: bool) -> Result<()> {
    if force {
        return Ok(());
    }
    if let Some((path, _)) = files
        .iter()
        .find(|(p, content)| std::fs::read_to_string(out.join(p)).is_ok_and(|old| old != *content))
    {
        return Err(UsageError(format!(
            "{} exists and differs: pass --force to replace it",
            out.join(path).display()
        ))
        .into());
    }
    Ok(())
}

fn write_files(out: &Path, files: &[(PathBuf, String)]) -> Result<()> {
    for (path, content) in files {
        let path = out.join(path);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("cannot create {}", parent.display()))?;
        }
        std::fs::write(&path, content)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

pub fn run(args: Args) -> Result<()> {
    let What::Compose(a) = args.what;
    let text = std::fs::read_to_string(&a.config)
        .map_err(|e| UsageError(format!("{}: {e}", a.config.display())))?;
    let placement = (!a.hosts.is_empty()).then_some(Placement {
        hosts: &a.hosts,
        places: &a.places,
    });
    let mut d = deployment(
        &a.config,
        &text,
        a.routers,
        &a.sensors,
        &a.config_dir,
        placement,
    )?;
    refuse_to_replace(&a.out, &d.files, a.force)?;
    write_files(&a.out, &d.files)?;
    let p = &d.plan;
    let routers = p
        .routers
        .iter()
        .map(|(n, _)| format!("router-{n}"))
        .collect::<Vec<_>>()
        .join(", ");
    match &d.hosts {
        None => eprintln!(
            "diffusion deploy: network `{}`: {} nodes over {} routers ({routers}), {} identities, in {}; `docker compose up -d` there runs it",
            p.network,
            p.nodes,
            p.routers.len(),
            p.identities().len(),
            a.out.display()
        ),
        Some(hosts) => {
            // the identities, now that the network file they are issued for is written
            let first = &hosts.hosts[0].name;
            let network_path = a
                .out
                .join("hosts")
                .join(first)
                .join(&p.config_dir)
                .join("network.toml");
            let network = NetworkFile::load(&network_path)?;
            let bundles =
                identities::issue_bundles(&a.out, &d, &network, a.ca.as_deref(), a.force)?;
            if let Some(stack) = d.stack(&bundles.versions) {
                refuse_to_replace(&a.out, std::slice::from_ref(&stack), a.force)?;
                write_files(&a.out, std::slice::from_ref(&stack))?;
                d.files.push(stack);
            }
            eprintln!(
                "diffusion deploy: network `{}`: {} nodes over {} routers ({routers}) on {} hosts, in {}: copy hosts/<host>/ to each host and run `docker compose up -d` there, or `docker stack deploy -c stack.yml` on a swarm",
                p.network,
                p.nodes,
                p.routers.len(),
                hosts.hosts.len(),
                a.out.display()
            );
            for (h, host) in hosts.hosts.iter().enumerate() {
                eprintln!(
                    "  {} ({}): {}",
                    host.name,
                    host.address,
                    hosts.identities_on(h).join(", ")
                );
            }
            eprintln!(
                "  identities: {} issued, {} kept{}, from the CA in {}{}: keep it off the hosts",
                bundles.issued.len(),
                bundles.kept.len(),
                if bundles.removed.is_empty() {
                    String::new()
                } else {
                    format!(
                        ", {} removed from hosts that no longer run them",
                        bundles.removed.len()
                    )
                },
                bundles.ca.display(),
                if bundles.ca_made { " (made now)" } else { "" },
            );
        }
    }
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
        let d = deployment(&path, &text, None, &[2], "config/docker", None).expect("generates");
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
        let d = deployment(&path, &text, Some(2), &[], "config", None).expect("generates");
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
        let d = deployment(&path, &text, Some(3), &[], "deploy", None).expect("generates");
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
        assert!(deployment(&path, &text, Some(0), &[], "deploy", None).is_err());
        assert!(deployment(&path, &text, None, &[n + 1], "deploy", None).is_err());
        assert!(deployment(&path, &text, None, &[], "../x", None).is_err());
    }
}
