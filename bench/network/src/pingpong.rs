//! zenoh's own round trip between two sessions of the same loopback setup: one publishes a
//! small ping, the other's subscriber callback publishes it back as a pong; one message in
//! flight at a time. The pinging side receives like a node does (callback into a bounded
//! tokio queue, awaited by the loop); both publishers have zenoh's default QoS, as the nodes'.

use std::time::{Duration, Instant};

use anyhow::{Result, anyhow, bail};
use tokio::sync::mpsc;
use zenoh::{Session, Wait};

/// How long a ping waits for its pong before it counts as lost.
const PONG_TIMEOUT: Duration = Duration::from_secs(1);

/// How long the first pong may take to come back (the declarations propagating).
const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);

/// What one measurement gave.
#[derive(Debug, Clone)]
pub struct PingPong {
    pub round_trips: u64,
    pub elapsed: Duration,
    /// Pings whose pong did not come back within a second (not counted as round trips).
    pub lost: u64,
    pub payload_bytes: usize,
    pub median: Duration,
    pub p99: Duration,
}

impl PingPong {
    pub fn rate(&self) -> f64 {
        self.round_trips as f64 / self.elapsed.as_secs_f64()
    }
}

/// The two ends, declared once and measured several times.
pub struct Pair {
    ping: zenoh::pubsub::Publisher<'static>,
    pongs: mpsc::Receiver<Vec<u8>>,
    payload: Vec<u8>,
    seq: u64,
    _echo: zenoh::pubsub::Subscriber<()>,
    _back: zenoh::pubsub::Subscriber<()>,
}

fn zerr(what: &str) -> impl Fn(zenoh::Error) -> anyhow::Error + '_ {
    move |e| anyhow!("{what}: {e}")
}

impl Pair {
    /// Declares the ping and pong ends under `prefix` on sessions `a` (pings) and `b`
    /// (pongs), then waits until a first round trip succeeds.
    pub async fn declare(
        a: &Session,
        b: &Session,
        prefix: &str,
        payload_bytes: usize,
    ) -> Result<Self> {
        if payload_bytes < 8 {
            bail!("the ping payload needs at least 8 bytes (its sequence number)");
        }
        let (ping_key, pong_key) = (format!("{prefix}/ping"), format!("{prefix}/pong"));
        let pong = b
            .declare_publisher(pong_key.clone())
            .await
            .map_err(zerr("declaring the pong publisher"))?;
        let echo = b
            .declare_subscriber(ping_key.clone())
            .callback(move |sample| {
                if let Err(e) = pong.put(sample.payload().clone()).wait() {
                    eprintln!("netbench: pong: {e}");
                }
            })
            .await
            .map_err(zerr("declaring the ping subscriber"))?;
        let (tx, pongs) = mpsc::channel::<Vec<u8>>(1024);
        let back = a
            .declare_subscriber(pong_key)
            .callback(move |sample| {
                let _ = tx.try_send(sample.payload().to_bytes().into_owned());
            })
            .await
            .map_err(zerr("declaring the pong subscriber"))?;
        let ping = a
            .declare_publisher(ping_key)
            .await
            .map_err(zerr("declaring the ping publisher"))?;
        let mut pair = Self {
            ping,
            pongs,
            payload: vec![0; payload_bytes],
            seq: 0,
            _echo: echo,
            _back: back,
        };
        let deadline = Instant::now() + HANDSHAKE_TIMEOUT;
        while !pair.exchange(Duration::from_millis(100)).await? {
            if Instant::now() >= deadline {
                bail!("no pong within {HANDSHAKE_TIMEOUT:?}");
            }
        }
        Ok(pair)
    }

    /// One round trip: `true` when the pong of this ping came back within `timeout`.
    async fn exchange(&mut self, timeout: Duration) -> Result<bool> {
        self.seq += 1;
        let seq = self.seq.to_le_bytes();
        self.payload[..8].copy_from_slice(&seq);
        self.ping
            .put(self.payload.clone())
            .await
            .map_err(zerr("publishing a ping"))?;
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            match tokio::time::timeout_at(deadline, self.pongs.recv()).await {
                Ok(Some(p)) if p.get(..8) == Some(&seq[..]) => return Ok(true),
                Ok(Some(_)) => {} // the late pong of a lost ping
                Ok(None) => bail!("the pong subscriber went away"),
                Err(_) => return Ok(false),
            }
        }
    }

    /// `count` sequential round trips.
    pub async fn measure(&mut self, count: u64) -> Result<PingPong> {
        let mut times = Vec::with_capacity(count as usize);
        let mut lost = 0;
        let start = Instant::now();
        for _ in 0..count {
            let t = Instant::now();
            if self.exchange(PONG_TIMEOUT).await? {
                times.push(t.elapsed());
            } else {
                lost += 1;
            }
        }
        let elapsed = start.elapsed();
        if times.is_empty() {
            bail!("every ping was lost");
        }
        times.sort_unstable();
        let at = |q: f64| times[((times.len() - 1) as f64 * q).round() as usize];
        Ok(PingPong {
            round_trips: times.len() as u64,
            elapsed,
            lost,
            payload_bytes: self.payload.len(),
            median: at(0.5),
            p99: at(0.99),
        })
    }
}
