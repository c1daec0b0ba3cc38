//! Property test: arbitrary JSON bodies (built from the API's own vocabulary and edge-case
//! numbers) and arbitrary node ids never get a 5xx, always get JSON, and whatever is accepted
//! is a valid, mean-stable configuration.

use crate::common::{Call, FakeNodes, TOKEN, app};
use axum::http::StatusCode;
use proptest::prelude::*;
use serde_json::{Map, Value, json};

fn number() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just(json!(0)),
        Just(json!(-1)),
        Just(json!(1)),
        Just(json!(2)),
        Just(json!(7)),
        Just(json!(0.1)),
        Just(json!(0.3)),
        Just(json!(0.5)),
        Just(json!(2.5)),
        Just(json!(25)),
        Just(json!(1e-300)),
        Just(json!(1e300)),
        Just(json!(-0.0)),
        Just(json!(u64::MAX)),
        Just(json!(i64::MIN)),
        (-3.0f64..3.0).prop_map(|x| json!(x)),
    ]
}

fn key() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("scheme"),
        Just("mu"),
        Just("sigma"),
        Just("projection_std"),
        Just("combination"),
        Just("name"),
        Just("r"),
        Just("bits"),
        Just("coords"),
        Just("batch"),
        Just("rule"),
        Just("alpha"),
        Just("rows"),
        Just("speed"),
    ]
    .prop_map(str::to_string)
}

fn word() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just("full"),
        Just("reduced-dim"),
        Just("single-bit-sign"),
        Just("single-bit-projection"),
        Just("no-cooperation"),
        Just("adaptive-single-bit"),
        Just("quantized-differential"),
        Just("partial-diffusion"),
        Just("batched-single-bit"),
        Just("metropolis"),
        Just("scaled-metropolis"),
        Just("uniform"),
        Just("relative-degree"),
        Just("matrix"),
        Just(""),
        Just("ü\u{0}"),
    ]
    .prop_map(|s| json!(s))
}

fn value() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        number(),
        word(),
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool)
    ];
    leaf.prop_recursive(4, 64, 8, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..9).prop_map(Value::Array),
            prop::collection::btree_map(key(), inner, 0..5)
                .prop_map(|m| Value::Object(m.into_iter().collect::<Map<_, _>>())),
        ]
    })
}

/// Mostly sensible step sizes, sometimes edge cases.
fn step() -> impl Strategy<Value = Value> {
    prop_oneof![1 => number(), 3 => (0.01f64..0.9).prop_map(|x| json!(x))]
}

/// Bodies that are closer to valid: a patch object with typed-looking fields.
fn patch() -> impl Strategy<Value = Value> {
    let rank = prop_oneof![1 => number(), 3 => (1u64..=6).prop_map(|r| json!(r)), 1 => (1u64..=2000).prop_map(|r| json!(r))];
    let level_key = prop_oneof![Just("r"), Just("bits"), Just("coords"), Just("batch")];
    let scheme =
        (word(), prop::option::of((level_key, rank))).prop_map(|(name, level)| match level {
            Some((key, value)) => json!({"name": name, key: value}),
            None => json!({"name": name}),
        });
    let per_node = prop_oneof![
        number(),
        prop::collection::vec(number(), 0..9).prop_map(Value::Array)
    ];
    let combination = prop_oneof![
        word().prop_map(|rule| json!({"rule": rule})),
        number().prop_map(|alpha| json!({"rule": "scaled-metropolis", "alpha": alpha})),
        prop::collection::vec(prop::collection::vec(number(), 0..8), 0..8)
            .prop_map(|rows| json!({"rule": "matrix", "rows": rows})),
    ];
    (
        prop::option::of(scheme),
        prop::option::of(per_node.clone()),
        prop::option::of(per_node),
        prop::option::of(step()),
        prop::option::of(combination),
    )
        .prop_map(|(scheme, mu, sigma, std, combination)| {
            let mut m = Map::new();
            for (k, v) in [
                ("scheme", scheme),
                ("mu", mu),
                ("sigma", sigma),
                ("projection_std", std),
                ("combination", combination),
            ] {
                if let Some(v) = v {
                    m.insert(k.to_string(), v);
                }
            }
            Value::Object(m)
        })
}

fn node_path() -> impl Strategy<Value = String> {
    prop_oneof![
        12 => (1u64..=7).prop_map(|k| k.to_string()),
        1 => (0u64..10).prop_map(|k| k.to_string()),
        1 => Just("-1".to_string()),
        1 => Just("18446744073709551616".to_string()),
        1 => Just("%FF".to_string()),
        1 => Just("1.5".to_string()),
        1 => "[a-z0-9%]{1,6}",
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, .. ProptestConfig::default() })]

    #[test]
    fn no_input_gets_a_server_error(
        body in prop_oneof![1 => value(), 3 => patch()],
        path in node_path(),
        network in any::<bool>(),
        raw in prop::option::weighted(0.1, "[ -~]{0,40}"),
    ) {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async {
            let (app, _, state) = app(FakeNodes::new(7), Some(TOKEN));
            let uri = if network { "/v1/network".to_string() } else { format!("/v1/nodes/{path}") };
            prop_assume!(uri.parse::<axum::http::Uri>().is_ok());
            let text = raw.unwrap_or_else(|| body.to_string());
            let before = state.current().version;
            let reply = Call::patch(&uri, &text).send(&app).await;
            prop_assert!(!reply.status.is_server_error(), "{uri} {text}: {} {}", reply.status, reply.text);
            let json = reply.json();
            if reply.status == StatusCode::OK {
                prop_assert_eq!(state.current().version, before + 1);
                prop_assert!(state.current().config.analysis().mean_stable);
                prop_assert_eq!(json["version"].as_u64(), Some(before + 1));
            } else {
                prop_assert!(reply.status.is_client_error());
                prop_assert!(json["error"]["code"].is_string(), "{}", reply.text);
                prop_assert!(json["error"]["message"].as_str().is_some_and(|m| !m.is_empty()));
                prop_assert_eq!(state.current().version, before);
            }
            let get = Call::get(&format!("/v1/nodes/{path}")).send(&app).await;
            prop_assert!(!get.status.is_server_error());
            let _ = get.json();
            Ok(())
        })?;
    }
}
