//! The router's access control: the value of zenoh 1.10's `access_control` configuration key.
//!
//! The router is the only enforcer: it checks every message crossing a client↔router link,
//! *ingress* being what the client sends, *egress* what the router forwards to it. Everything
//! not allowed is denied, and a rule applies only when its key expression *includes* the
//! message's (a subscriber on `a/**` is not allowed by a rule on `a/*/b`), so rules are
//! written on the widest key each identity legitimately uses.
//!
//! Measured on zenoh 1.10.2, and the reason for the less obvious rules:
//! - a declared publisher only sends once the router forwards it a subscriber declaration,
//!   so `declare_subscriber` must be allowed on *egress* for the keys a client publishes;
//! - a query needs `query` ingress for the querier and egress for the queryable's client, and
//!   the answer `reply` ingress for the queryable's client and egress for the querier;
//! - liveliness needs `liveliness_token` ingress for the owner and egress for the watchers,
//!   who declare `declare_liveliness_subscriber` / `liveliness_query` on ingress.
//!
//! With `P = diffusion/<network>`: node *k* writes only under `P/node/k/**`, owns only the token
//! `P/alive/k` and serves only `P/node/k/{state,config}`; `control` writes and serves only
//! `P/config`; `dashboard` and `observer` only read. Everyone reads everything under `P`, except
//! the sensors: `sensor-<k>` may put on `P/node/k/samples` and do nothing else (no reading, no
//! queries, no queryable, no liveliness), so a stolen sensor certificate can feed node *k*
//! wrong observations (which its input checks and the resilient combination bound) but can
//! neither speak for a node nor learn anything. Every `sensor-1..=sensor-N` has its subject,
//! whether or not its certificate was ever issued: a sensor added later needs no new ACL, and a
//! subject without a certificate admits nobody.

use serde::Serialize;
use serde_json::Value;

use crate::identity::{self, Identity, RouterName};

const INGRESS: &[&str] = &["ingress"];
const EGRESS: &[&str] = &["egress"];

/// zenoh's `access_control` value, typed: what [`access_control`] serializes.
#[derive(Debug, Serialize)]
struct AccessControl {
    enabled: bool,
    default_permission: &'static str,
    rules: Vec<Rule>,
    subjects: Vec<Subject>,
    policies: Vec<Policy>,
}

/// One allow rule: `messages` on `flows` for the keys `key_exprs` include.
#[derive(Debug, Clone, Serialize)]
struct Rule {
    id: String,
    messages: &'static [&'static str],
    flows: &'static [&'static str],
    permission: &'static str,
    key_exprs: Vec<String>,
}

/// An identity, matched on its certificate's common name.
#[derive(Debug, Serialize)]
struct Subject {
    id: String,
    cert_common_names: [String; 1],
}

/// The rules (by id) a subject has.
#[derive(Debug, Serialize)]
struct Policy {
    id: String,
    rules: Vec<String>,
    subjects: [String; 1],
}

/// The rules every identity except the router has: reading anything under the prefix.
fn read_rules(prefix: &str) -> Vec<Rule> {
    let all = format!("{prefix}/**");
    let alive = format!("{prefix}/alive/**");
    vec![
        rule(
            "read-subscribe-and-query",
            INGRESS,
            &["declare_subscriber", "query"],
            &[&all],
        ),
        rule(
            "read-watch-liveliness",
            INGRESS,
            &["declare_liveliness_subscriber", "liveliness_query"],
            &[&alive],
        ),
        rule(
            // declare_subscriber on egress: a publisher only sends once it hears of one.
            "read-receive-samples-replies-subscribers",
            EGRESS,
            &["put", "delete", "reply", "declare_subscriber"],
            &[&all],
        ),
        rule(
            "read-receive-liveliness",
            EGRESS,
            &["liveliness_token"],
            &[&alive],
        ),
    ]
}

fn rule(
    id: &str,
    flows: &'static [&'static str],
    messages: &'static [&'static str],
    key_exprs: &[&str],
) -> Rule {
    Rule {
        id: id.to_string(),
        messages,
        flows,
        permission: "allow",
        key_exprs: key_exprs.iter().map(|k| k.to_string()).collect(),
    }
}

/// The rules only `who` has (writing and serving its own keys), named `<cn>-...`.
fn own_rules(prefix: &str, who: &Identity) -> Vec<Rule> {
    let cn = who.common_name();
    match who {
        Identity::Node(k) => {
            let own = format!("{prefix}/node/{k}/**");
            let alive = format!("{prefix}/alive/{k}");
            let state = format!("{prefix}/node/{k}/state");
            let config = format!("{prefix}/node/{k}/config");
            vec![
                rule(
                    &format!("{cn}-publish-own"),
                    INGRESS,
                    &["put", "delete"],
                    &[&own],
                ),
                rule(
                    &format!("{cn}-liveliness-own"),
                    INGRESS,
                    &["liveliness_token"],
                    &[&alive],
                ),
                rule(
                    &format!("{cn}-serve-own-state-and-config"),
                    INGRESS,
                    &["declare_queryable", "reply"],
                    &[&state, &config],
                ),
                rule(
                    &format!("{cn}-queried-own-state-and-config"),
                    EGRESS,
                    &["query"],
                    &[&state, &config],
                ),
            ]
        }
        Identity::Control => {
            let config = format!("{prefix}/config");
            vec![
                rule(
                    &format!("{cn}-publish-config"),
                    INGRESS,
                    &["put"],
                    &[&config],
                ),
                rule(
                    &format!("{cn}-serve-config"),
                    INGRESS,
                    &["declare_queryable", "reply"],
                    &[&config],
                ),
                rule(
                    &format!("{cn}-queried-config"),
                    EGRESS,
                    &["query"],
                    &[&config],
                ),
            ]
        }
        Identity::Sensor(k) => {
            let samples = format!("{prefix}/node/{k}/samples");
            vec![
                rule(&format!("{cn}-put-samples"), INGRESS, &["put"], &[&samples]),
                rule(
                    // a declared publisher only sends once it hears of node k's subscriber
                    &format!("{cn}-hear-samples-subscriber"),
                    EGRESS,
                    &["declare_subscriber"],
                    &[&samples],
                ),
            ]
        }
        Identity::Dashboard | Identity::Observer | Identity::Router(_) => Vec::new(),
    }
}

/// Every message kind zenoh's ACL knows: what one router forwards to another.
const ALL_MESSAGES: &[&str] = &[
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
];
const BOTH: &[&str] = &["ingress", "egress"];

/// The `access_control` value for network `network` with nodes `1..=nodes` and the routers
/// `routers` (the one unnamed router when empty): default deny, one subject (matched on the
/// certificate common name) and one policy per identity, the sensors `sensor-1..=sensor-N`
/// included.
///
/// Routers in a mesh: zenoh checks a router-to-router link against the *neighbouring
/// router's* certificate, never the original publisher's, so the per-node rules hold at the
/// first router (every router enforces them on its own clients), and a link to another named
/// router carries anything under the prefix both ways. A lone unnamed router has no subject:
/// nothing links to it as a router.
pub fn access_control(network: &str, nodes: usize, routers: &[RouterName]) -> Value {
    let prefix = format!("diffusion/{network}");
    let mut rules = read_rules(&prefix);
    let read_ids: Vec<String> = rules.iter().map(|r| r.id.clone()).collect();
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    let all = format!("{prefix}/**");
    let mesh = "router-mesh".to_string();
    if !routers.is_empty() {
        rules.push(rule(&mesh, BOTH, ALL_MESSAGES, &[&all]));
    }
    let sensors = (1..=nodes).map(Identity::Sensor);
    for who in identity::all(nodes, routers).into_iter().chain(sensors) {
        if who == Identity::ROUTER {
            continue;
        }
        let cn = who.common_name();
        let ids = if who.is_router() {
            vec![mesh.clone()]
        } else if matches!(who, Identity::Sensor(_)) {
            // its own rules only: a sensor reads nothing
            let own = own_rules(&prefix, &who);
            let ids = own.iter().map(|r| r.id.clone()).collect();
            rules.extend(own);
            ids
        } else {
            let own = own_rules(&prefix, &who);
            let mut ids = read_ids.clone();
            ids.extend(own.iter().map(|r| r.id.clone()));
            rules.extend(own);
            ids
        };
        subjects.push(Subject {
            id: cn.clone(),
            cert_common_names: [cn.clone()],
        });
        policies.push(Policy {
            id: cn.clone(),
            rules: ids,
            subjects: [cn],
        });
    }
    let acl = AccessControl {
        enabled: true,
        default_permission: "deny",
        rules,
        subjects,
        policies,
    };
    // Strings, bools and sequences only (no map with non-string keys, no custom `Serialize`):
    // serde_json cannot fail on them, and if a change ever made it fail, a loud panic at
    // startup beats a silent `null` that zenoh would reject with a confusing message.
    serde_json::to_value(acl).expect("the ACL structs serialize to JSON")
}

/// [`access_control`] as the text of `acl.json5` (pretty JSON, which is valid JSON5).
pub fn access_control_json5(network: &str, nodes: usize, routers: &[RouterName]) -> String {
    // `{:#}` is serde_json's infallible pretty printer.
    format!("{:#}\n", access_control(network, nodes, routers))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    const P: &str = "diffusion/paper";

    /// zenoh's "includes" on `/`-separated chunks with `*` (one chunk) and `**` (any number,
    /// zero included) — enough for the key expressions this module writes.
    fn includes(rule: &str, key: &str) -> bool {
        fn go(a: &[&str], b: &[&str]) -> bool {
            match (a.split_first(), b.split_first()) {
                (None, None) => true,
                (Some((&"**", rest)), _) => go(rest, b) || (!b.is_empty() && go(a, &b[1..])),
                (None, Some(_)) | (Some(_), None) => false,
                (Some(_), Some((&"**", _))) => false,
                (Some((&"*", ra)), Some((_, rb))) => go(ra, rb),
                (Some((ca, ra)), Some((cb, rb))) => ca == cb && go(ra, rb),
            }
        }
        let a: Vec<&str> = rule.split('/').collect();
        let b: Vec<&str> = key.split('/').collect();
        go(&a, &b)
    }

    /// The rules of `cn`'s policy.
    fn rules_of<'a>(acl: &'a Value, cn: &str) -> Vec<&'a Value> {
        let policy = acl["policies"]
            .as_array()
            .into_iter()
            .flatten()
            .find(|p| p["subjects"] == json!([cn]))
            .unwrap_or_else(|| panic!("no policy for {cn}"));
        let ids: Vec<&Value> = policy["rules"].as_array().into_iter().flatten().collect();
        acl["rules"]
            .as_array()
            .into_iter()
            .flatten()
            .filter(|r| ids.contains(&&r["id"]))
            .collect()
    }

    /// Whether `cn` may send (`flow`) `message` on `key`.
    fn allowed(acl: &Value, cn: &str, flow: &str, message: &str, key: &str) -> bool {
        rules_of(acl, cn).iter().any(|r| {
            r["permission"] == "allow"
                && r["flows"]
                    .as_array()
                    .is_some_and(|f| f.contains(&json!(flow)))
                && r["messages"]
                    .as_array()
                    .is_some_and(|m| m.contains(&json!(message)))
                && r["key_exprs"].as_array().is_some_and(|ks| {
                    ks.iter()
                        .any(|k| k.as_str().is_some_and(|k| includes(k, key)))
                })
        })
    }

    #[test]
    fn the_matcher_follows_includes() {
        assert!(includes("a/**", "a/b/c"));
        assert!(includes("a/**", "a"));
        assert!(includes("a/**", "a/**"));
        assert!(includes("a/*/c", "a/b/c"));
        assert!(!includes("a/*/b", "a/**"));
        assert!(!includes("a/b", "a/*"));
        assert!(includes("a/*", "a/*"));
    }

    #[test]
    fn has_the_zenoh_shape() {
        let acl = access_control("paper", 5, &[]);
        assert_eq!(acl["enabled"], true);
        assert_eq!(acl["default_permission"], "deny");
        let rules = acl["rules"].as_array().expect("rules");
        let mut ids: Vec<&str> = rules.iter().filter_map(|r| r["id"].as_str()).collect();
        assert_eq!(ids.len(), rules.len());
        ids.sort_unstable();
        ids.dedup();
        assert_eq!(ids.len(), rules.len(), "duplicate rule ids");
        for r in rules {
            let keys: Vec<&str> = ["id", "messages", "flows", "permission", "key_exprs"].into();
            let obj = r.as_object().expect("rule object");
            assert_eq!(obj.len(), keys.len(), "{r}");
            assert!(keys.iter().all(|k| obj.contains_key(*k)), "{r}");
            for list in ["messages", "flows", "key_exprs"] {
                assert!(!r[list].as_array().expect("list").is_empty(), "{r}");
            }
            assert!(r["key_exprs"].as_array().into_iter().flatten().all(|k| {
                k.as_str()
                    .is_some_and(|k| k.starts_with("diffusion/paper/"))
            }));
        }
        let subjects = acl["subjects"].as_array().expect("subjects");
        assert_eq!(
            subjects.len(),
            3 + 5 + 5,
            "one subject per identity but the router, the 5 sensors included"
        );
        assert!(subjects.contains(&json!({"id": "node-3", "cert_common_names": ["node-3"]})));
        let policies = acl["policies"].as_array().expect("policies");
        assert_eq!(policies.len(), subjects.len());
        for p in policies {
            for id in p["rules"].as_array().expect("rule ids") {
                assert!(rules.iter().any(|r| &r["id"] == id), "unknown rule {id}");
            }
        }
        let text = access_control_json5("paper", 5, &[]);
        assert_eq!(
            serde_json::from_str::<Value>(&text).expect("valid JSON"),
            acl
        );
    }

    #[test]
    fn a_node_writes_only_its_own_keys() {
        let acl = access_control("paper", 5, &[]);
        let ok = |flow, msg, key: &str| allowed(&acl, "node-3", flow, msg, key);
        assert!(ok("ingress", "put", &format!("{P}/node/3/update")));
        assert!(ok("ingress", "put", &format!("{P}/node/3/telemetry")));
        assert!(ok("ingress", "delete", &format!("{P}/node/3/ack")));
        assert!(!ok("ingress", "put", &format!("{P}/node/5/update")));
        assert!(!ok("ingress", "put", &format!("{P}/config")));
        assert!(!ok("ingress", "put", &format!("{P}/node/*/update")));
        assert!(!ok("ingress", "put", &format!("{P}/**")));
        assert!(!ok("ingress", "put", "diffusion/other/node/3/update"));
        assert!(ok("ingress", "liveliness_token", &format!("{P}/alive/3")));
        assert!(!ok("ingress", "liveliness_token", &format!("{P}/alive/5")));
        assert!(ok(
            "ingress",
            "declare_queryable",
            &format!("{P}/node/3/state")
        ));
        assert!(ok("ingress", "reply", &format!("{P}/node/3/config")));
        assert!(!ok(
            "ingress",
            "declare_queryable",
            &format!("{P}/node/5/state")
        ));
        assert!(!ok("ingress", "declare_queryable", &format!("{P}/config")));
        assert!(ok("egress", "query", &format!("{P}/node/3/state")));
        assert!(ok("ingress", "declare_subscriber", &format!("{P}/**")));
        assert!(ok("ingress", "query", &format!("{P}/node/5/state")));
        assert!(ok(
            "ingress",
            "declare_liveliness_subscriber",
            &format!("{P}/alive/**")
        ));
        assert!(ok("egress", "put", &format!("{P}/node/5/update")));
        assert!(ok(
            "egress",
            "declare_subscriber",
            &format!("{P}/node/3/update")
        ));
        assert!(ok("egress", "liveliness_token", &format!("{P}/alive/5")));
    }

    #[test]
    fn control_writes_only_the_config() {
        let acl = access_control("paper", 5, &[]);
        let ok = |flow, msg, key: &str| allowed(&acl, "control", flow, msg, key);
        assert!(ok("ingress", "put", &format!("{P}/config")));
        assert!(ok("ingress", "declare_queryable", &format!("{P}/config")));
        assert!(ok("egress", "query", &format!("{P}/config")));
        assert!(!ok("ingress", "put", &format!("{P}/node/1/update")));
        assert!(!ok("ingress", "liveliness_token", &format!("{P}/alive/1")));
        assert!(ok("ingress", "query", &format!("{P}/node/1/state")));
        assert!(ok("egress", "reply", &format!("{P}/node/1/state")));
    }

    #[test]
    fn readers_never_write() {
        let acl = access_control("paper", 3, &[]);
        for cn in ["dashboard", "observer"] {
            for r in rules_of(&acl, cn) {
                let ingress = r["flows"]
                    .as_array()
                    .is_some_and(|f| f.contains(&json!("ingress")));
                let messages = r["messages"].as_array().cloned().unwrap_or_default();
                for m in [
                    "put",
                    "delete",
                    "declare_queryable",
                    "reply",
                    "liveliness_token",
                ] {
                    assert!(!(ingress && messages.contains(&json!(m))), "{cn}: {r}");
                }
            }
            assert!(allowed(
                &acl,
                cn,
                "ingress",
                "declare_subscriber",
                &format!("{P}/**")
            ));
            assert!(allowed(
                &acl,
                cn,
                "egress",
                "put",
                &format!("{P}/node/2/telemetry")
            ));
        }
    }

    #[test]
    fn the_router_has_no_subject() {
        let acl = access_control("paper", 2, &[]);
        let subjects = acl["subjects"].as_array().expect("subjects");
        assert!(subjects.iter().all(|s| s["id"] != "router"));
    }

    #[test]
    fn routers_of_a_mesh_forward_everything_to_each_other_and_nodes_keep_their_rules() {
        let routers = [RouterName::new("a").unwrap(), RouterName::new("b").unwrap()];
        let acl = access_control("paper", 3, &routers);
        for cn in ["router-a", "router-b"] {
            for flow in ["ingress", "egress"] {
                for m in ALL_MESSAGES {
                    for key in [
                        format!("{P}/node/2/update"),
                        format!("{P}/config"),
                        format!("{P}/alive/1"),
                    ] {
                        assert!(allowed(&acl, cn, flow, m, &key), "{cn} {flow} {m} {key}");
                    }
                }
            }
            assert!(!allowed(
                &acl,
                cn,
                "ingress",
                "put",
                "diffusion/other/node/1/update"
            ));
        }
        assert!(!allowed(
            &acl,
            "node-3",
            "ingress",
            "put",
            &format!("{P}/node/2/update")
        ));
        assert!(allowed(
            &acl,
            "node-3",
            "ingress",
            "put",
            &format!("{P}/node/3/update")
        ));
        let subjects = acl["subjects"].as_array().expect("subjects");
        assert!(subjects.iter().all(|s| s["id"] != "router"));
        assert_eq!(subjects.len(), 2 + 3 + 3 + 3);
    }

    /// Every message kind on both flows: what a sensor may do is exactly its two rules.
    fn sensor_may(acl: &Value, cn: &str, key: &str) -> Vec<(&'static str, &'static str)> {
        let mut may = Vec::new();
        for flow in ["ingress", "egress"] {
            for m in ALL_MESSAGES {
                if allowed(acl, cn, flow, m, key) {
                    may.push((flow, *m));
                }
            }
        }
        may
    }

    #[test]
    fn a_sensor_puts_its_nodes_samples_and_does_nothing_else() {
        let acl = access_control("paper", 5, &[]);
        let samples = format!("{P}/node/2/samples");
        assert_eq!(
            sensor_may(&acl, "sensor-2", &samples),
            [("ingress", "put"), ("egress", "declare_subscriber")]
        );
        for key in [
            format!("{P}/node/2/update"),
            format!("{P}/node/2/state"),
            format!("{P}/node/2/config"),
            format!("{P}/node/2/telemetry"),
            format!("{P}/node/2/**"),
            format!("{P}/node/3/samples"),
            format!("{P}/node/*/samples"),
            format!("{P}/config"),
            format!("{P}/alive/2"),
            format!("{P}/**"),
            "diffusion/other/node/2/samples".to_string(),
        ] {
            assert_eq!(sensor_may(&acl, "sensor-2", &key), [], "{key}");
        }
        // no get, no queryable, no subscription, no liveliness even on its own key
        for m in [
            "query",
            "declare_queryable",
            "reply",
            "delete",
            "liveliness_token",
        ] {
            assert!(!allowed(&acl, "sensor-2", "ingress", m, &samples), "{m}");
        }
        assert!(!allowed(&acl, "sensor-2", "egress", "put", &samples));
        assert!(!allowed(
            &acl,
            "sensor-2",
            "ingress",
            "declare_subscriber",
            &samples
        ));
        // every node of the network has its sensor, and no other
        let subjects = acl["subjects"].as_array().expect("subjects");
        for k in 1..=5 {
            let cn = format!("sensor-{k}");
            assert!(subjects.contains(&json!({"id": cn, "cert_common_names": [cn]})));
            let own = format!("{P}/node/{k}/samples");
            assert!(allowed(&acl, &cn, "ingress", "put", &own), "{cn}");
        }
        assert!(subjects.iter().all(|s| s["id"] != "sensor-6"));
        assert!(subjects.iter().all(|s| s["id"] != "sensor-0"));
    }

    #[test]
    fn a_node_hears_its_own_samples_and_the_others_cannot_write_them() {
        let acl = access_control("paper", 5, &[]);
        let samples = format!("{P}/node/2/samples");
        // node 2 subscribes to its samples key and the router forwards it the sensor's puts
        assert!(allowed(
            &acl,
            "node-2",
            "ingress",
            "declare_subscriber",
            &samples
        ));
        assert!(allowed(&acl, "node-2", "egress", "put", &samples));
        // node 3 and the read-only identities cannot feed node 2
        for cn in ["node-3", "control", "dashboard", "observer", "sensor-3"] {
            assert!(!allowed(&acl, cn, "ingress", "put", &samples), "{cn}");
        }
    }
}
