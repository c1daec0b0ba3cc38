//! Rate-limited warnings about refused input.
//!
//! Anyone who can reach the router can make a node refuse messages as fast as it can send them;
//! one log line per refused message turned 10 000 garbage messages a second into 250 MB of log
//! in 17 s. So refusals are said at most once per neighbour and kind per interval, the line
//! naming how many more like it were refused meanwhile. The keys are a neighbour slot (or
//! none) and a kind from a fixed set of `&'static str`, so the table is bounded whatever
//! arrives.

use std::collections::HashMap;
use std::time::Duration;

use tokio::time::Instant;
use tracing::warn;

/// One line per neighbour and kind per this interval.
pub(crate) const WARN_INTERVAL: Duration = Duration::from_secs(10);

#[derive(Debug)]
struct Entry {
    last: Instant,
    suppressed: u64,
}

/// The table of the module docs.
#[derive(Debug)]
pub(crate) struct Warnings {
    interval: Duration,
    entries: HashMap<(Option<usize>, &'static str), Entry>,
}

impl Default for Warnings {
    fn default() -> Self {
        Self::new(WARN_INTERVAL)
    }
}

impl Warnings {
    pub fn new(interval: Duration) -> Self {
        Self {
            interval,
            entries: HashMap::new(),
        }
    }

    /// Says `message()` unless a warning of this `who` and `kind` was said within the
    /// interval; counts it then. Returns whether a line was written.
    pub fn warn(
        &mut self,
        who: Option<usize>,
        kind: &'static str,
        message: impl FnOnce() -> String,
    ) -> bool {
        let now = Instant::now();
        match self.entries.get_mut(&(who, kind)) {
            Some(e) if now.duration_since(e.last) < self.interval => {
                e.suppressed = e.suppressed.saturating_add(1);
                false
            }
            Some(e) => {
                let more = std::mem::take(&mut e.suppressed);
                e.last = now;
                if more > 0 {
                    warn!(
                        "{} ({more} more like it in the last {} s)",
                        message(),
                        self.interval.as_secs()
                    );
                } else {
                    warn!("{}", message());
                }
                true
            }
            None => {
                self.entries.insert(
                    (who, kind),
                    Entry {
                        last: now,
                        suppressed: 0,
                    },
                );
                warn!("{}", message());
                true
            }
        }
    }

    #[cfg(test)]
    fn len(&self) -> usize {
        self.entries.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test(flavor = "multi_thread")]
    async fn one_line_per_key_and_interval() {
        let mut w = Warnings::new(Duration::from_millis(200));
        let lines = (0..10_000)
            .filter(|i| w.warn(Some(i % 3), "malformed", || "x".into()))
            .count();
        assert_eq!(lines, 3);
        assert!(w.warn(None, "config", || "y".into()));
        assert!(!w.warn(None, "config", || "y".into()));
        assert_eq!(w.len(), 4);
        tokio::time::sleep(Duration::from_millis(250)).await;
        assert!(w.warn(Some(0), "malformed", || "x".into()));
        assert!(!w.warn(Some(0), "malformed", || "x".into()));
    }
}
