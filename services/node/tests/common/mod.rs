//! What the node tests share: zenoh sessions on loopback TCP in a clique (multicast off, free
//! ports retried on collision), closed with a bound.

#![allow(dead_code)] // each test binary uses a part

use std::time::Duration;

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// `n` sessions in a loopback TCP clique, multicast off (ports retried on collision).
pub async fn sessions(n: usize) -> Vec<zenoh::Session> {
    let mut out = Vec::new();
    let mut endpoints: Vec<String> = Vec::new();
    for _ in 0..n {
        let mut attempt = 0;
        loop {
            let endpoint = format!("tcp/127.0.0.1:{}", free_port());
            let mut config = zenoh::Config::default();
            config.insert_json5("mode", r#""peer""#).unwrap();
            config
                .insert_json5("scouting/multicast/enabled", "false")
                .unwrap();
            config
                .insert_json5("listen/endpoints", &format!(r#"["{endpoint}"]"#))
                .unwrap();
            config
                .insert_json5(
                    "connect/endpoints",
                    &serde_json::to_string(&endpoints).unwrap(),
                )
                .unwrap();
            match zenoh::open(config).await {
                Ok(s) => {
                    out.push(s);
                    endpoints.push(endpoint);
                    break;
                }
                Err(e) if attempt < 10 => {
                    attempt += 1;
                    eprintln!("retrying zenoh::open: {e}");
                }
                Err(e) => panic!("zenoh::open: {e}"),
            }
        }
    }
    out
}

pub async fn close(sessions: Vec<zenoh::Session>) {
    for s in sessions {
        let _ = tokio::time::timeout(Duration::from_secs(5), s.close()).await;
    }
}
