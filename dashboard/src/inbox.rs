//! Between zenoh's callbacks and the logging thread: a bounded queue that coalesces per node
//! when full (policy 1 of [`crate::policy`]).
//!
//! Zenoh runs subscriber callbacks on its own threads and must never wait for the dashboard,
//! so a callback only decodes (bounded) and pushes here under a short lock; it never blocks
//! and never grows the queue past its capacity. The logging thread takes everything at once
//! ([`Inbox::take`]): the queue, then the per-node overflow slots (each newer than anything its
//! node has in the queue, since a node with an occupied slot sends its later reports to the
//! slot too), then the events. Reports go in order per node whatever the load.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::Duration;

use diffusion_proto::{MAX_MESSAGE_BYTES, WireConfig, pb};
use prost::Message;

/// Configuration and liveliness events waiting for the logger; beyond it they are dropped and
/// counted (there are a handful per second at most).
pub(crate) const EVENT_CAPACITY: usize = 1024;

/// A decoded telemetry report and when it arrived (seconds since the Unix epoch).
#[derive(Debug, Clone)]
pub(crate) struct Received {
    pub telemetry: pb::Telemetry,
    pub wall: f64,
}

/// What else the logger hears about.
#[derive(Debug, Clone)]
pub(crate) enum Event {
    Config(WireConfig),
    /// Node `node`'s liveliness token appeared (`true`) or went away.
    Alive {
        node: usize,
        alive: bool,
    },
}

/// What [`Inbox::take`] hands over.
#[derive(Debug, Default)]
pub(crate) struct Batch {
    pub reports: Vec<Received>,
    pub events: Vec<Event>,
}

#[derive(Debug, Default)]
struct State {
    queue: VecDeque<Received>,
    /// Index `k - 1`: node `k`'s newest report while the queue was full.
    slots: Vec<Option<Received>>,
    occupied: usize,
    events: VecDeque<Event>,
    closed: bool,
}

/// The bounded queue (see the module docs).
#[derive(Debug)]
pub(crate) struct Inbox {
    state: Mutex<State>,
    ready: Condvar,
    capacity: usize,
    /// Telemetry messages accepted (decodable or not).
    received: AtomicU64,
    /// Telemetry messages that did not decode (oversize or not protobuf).
    malformed: AtomicU64,
    /// Reports replaced in an overflow slot by a newer one of the same node.
    overflowed: AtomicU64,
    /// Events dropped because their queue was full.
    events_dropped: AtomicU64,
    /// Configuration messages that did not decode.
    events_refused: AtomicU64,
}

/// Seconds since the Unix epoch, now.
pub(crate) fn wall_now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

impl Inbox {
    /// A queue of `capacity` reports (at least 1) for nodes `1..=nodes`.
    pub fn new(capacity: usize, nodes: usize) -> Self {
        Self {
            state: Mutex::new(State {
                slots: vec![None; nodes],
                ..State::default()
            }),
            ready: Condvar::new(),
            capacity: capacity.max(1),
            received: AtomicU64::new(0),
            malformed: AtomicU64::new(0),
            overflowed: AtomicU64::new(0),
            events_dropped: AtomicU64::new(0),
            events_refused: AtomicU64::new(0),
        }
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A telemetry payload that arrived on the telemetry key of node `key_id`: decoded (at
    /// most [`MAX_MESSAGE_BYTES`]) and queued, or counted as malformed: bytes that do not
    /// decode, and a report naming another sender than its key's (or from a key that names no
    /// node), a forgery. Ignored once the inbox is closed.
    pub fn push_bytes_from(&self, key_id: Option<usize>, bytes: &[u8], wall: f64) {
        if bytes.len() > MAX_MESSAGE_BYTES {
            self.count_malformed();
            return;
        }
        match pb::Telemetry::decode(bytes) {
            Ok(telemetry) if key_id == Some(telemetry.sender as usize) => {
                self.push(Received { telemetry, wall })
            }
            _ => self.count_malformed(),
        }
    }

    fn count_malformed(&self) {
        if !self.lock().closed {
            self.received.fetch_add(1, Ordering::Relaxed);
            self.malformed.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Queues a decoded report (see the module docs for what happens when full).
    pub fn push(&self, report: Received) {
        let mut s = self.lock();
        if s.closed {
            return;
        }
        self.received.fetch_add(1, Ordering::Relaxed);
        let slot = (report.telemetry.sender as usize).checked_sub(1);
        let in_range = slot.is_some_and(|i| i < s.slots.len());
        match slot {
            Some(i) if in_range && s.slots[i].is_some() => {
                s.slots[i] = Some(report);
                self.overflowed.fetch_add(1, Ordering::Relaxed);
            }
            _ if s.queue.len() < self.capacity => s.queue.push_back(report),
            Some(i) if in_range => {
                s.slots[i] = Some(report);
                s.occupied += 1;
            }
            // not a node of the network, and no room: the logger would refuse it anyway
            _ => {
                self.malformed.fetch_add(1, Ordering::Relaxed);
            }
        }
        drop(s);
        self.ready.notify_one();
    }

    /// Queues an event, or counts it as dropped when its queue is full.
    pub fn push_event(&self, event: Event) {
        let mut s = self.lock();
        if s.closed {
            return;
        }
        if s.events.len() >= EVENT_CAPACITY {
            self.events_dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        s.events.push_back(event);
        drop(s);
        self.ready.notify_one();
    }

    /// Everything waiting, after at most `timeout` (an empty batch when nothing came); `None`
    /// once closed and drained.
    pub fn take(&self, timeout: Duration) -> Option<Batch> {
        let mut s = self.lock();
        let empty = |s: &State| s.queue.is_empty() && s.occupied == 0 && s.events.is_empty();
        if empty(&s) && !s.closed {
            s = self
                .ready
                .wait_timeout_while(s, timeout, |s| empty(s) && !s.closed)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
        if empty(&s) {
            return if s.closed {
                None
            } else {
                Some(Batch::default())
            };
        }
        let mut reports: Vec<Received> = std::mem::take(&mut s.queue).into();
        if s.occupied > 0 {
            reports.extend(s.slots.iter_mut().filter_map(Option::take));
            s.occupied = 0;
        }
        let events = std::mem::take(&mut s.events).into();
        Some(Batch { reports, events })
    }

    /// No more pushes; [`Inbox::take`] drains what is left, then returns `None`.
    pub fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_all();
    }

    pub fn received(&self) -> u64 {
        self.received.load(Ordering::Relaxed)
    }
    pub fn malformed(&self) -> u64 {
        self.malformed.load(Ordering::Relaxed)
    }
    pub fn overflowed(&self) -> u64 {
        self.overflowed.load(Ordering::Relaxed)
    }
    pub fn events_dropped(&self) -> u64 {
        self.events_dropped.load(Ordering::Relaxed)
    }
    /// Counts a configuration message that did not decode.
    pub fn count_refused_event(&self) {
        self.events_refused.fetch_add(1, Ordering::Relaxed);
    }
    pub fn events_refused(&self) -> u64 {
        self.events_refused.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(sender: u32, seq: u64) -> Received {
        Received {
            telemetry: pb::Telemetry {
                sender,
                seq,
                ..Default::default()
            },
            wall: 0.0,
        }
    }

    fn seqs(batch: &Batch, sender: u32) -> Vec<u64> {
        batch
            .reports
            .iter()
            .filter(|r| r.telemetry.sender == sender)
            .map(|r| r.telemetry.seq)
            .collect()
    }

    #[test]
    fn overflow_keeps_the_newest_report_per_node_in_order() {
        let inbox = Inbox::new(4, 2);
        for seq in 1..=10 {
            inbox.push(report(1, seq));
            inbox.push(report(2, seq));
        }
        let batch = inbox.take(Duration::ZERO).expect("open");
        // the first 4 reports in the queue, then the newest of each node
        assert_eq!(seqs(&batch, 1), vec![1, 2, 10]);
        assert_eq!(seqs(&batch, 2), vec![1, 2, 10]);
        assert_eq!(inbox.received(), 20);
        assert_eq!(inbox.overflowed(), 14, "3..=9 of each node were replaced");
        // room again: the queue takes the next ones
        inbox.push(report(1, 11));
        assert_eq!(
            seqs(&inbox.take(Duration::ZERO).expect("open"), 1),
            vec![11]
        );
    }

    #[test]
    fn a_node_with_a_waiting_slot_keeps_using_it() {
        let inbox = Inbox::new(1, 2);
        inbox.push(report(1, 1));
        inbox.push(report(2, 1)); // queue full: slot
        inbox.push(report(2, 2)); // replaces the slot
        let batch = inbox.take(Duration::ZERO).expect("open");
        assert_eq!(seqs(&batch, 2), vec![2]);
        assert_eq!(inbox.overflowed(), 1);
    }

    #[test]
    fn malformed_bytes_are_counted_not_queued() {
        let inbox = Inbox::new(8, 1);
        inbox.push_bytes_from(Some(1), &[0xff, 0xff, 0xff], 0.0);
        inbox.push_bytes_from(Some(1), &vec![0u8; MAX_MESSAGE_BYTES + 1], 0.0);
        let ok = pb::Telemetry {
            sender: 1,
            seq: 1,
            ..Default::default()
        };
        inbox.push_bytes_from(Some(1), &ok.encode_to_vec(), 0.0);
        assert_eq!((inbox.received(), inbox.malformed()), (3, 2));
        assert_eq!(inbox.take(Duration::ZERO).expect("open").reports.len(), 1);
        // under another node's key, or a key naming no node: a forgery; under its own: taken
        inbox.push_bytes_from(Some(2), &ok.encode_to_vec(), 0.0);
        inbox.push_bytes_from(None, &ok.encode_to_vec(), 0.0);
        inbox.push_bytes_from(Some(1), &ok.encode_to_vec(), 0.0);
        assert_eq!((inbox.received(), inbox.malformed()), (6, 4));
        assert_eq!(inbox.take(Duration::ZERO).expect("open").reports.len(), 1);
    }

    #[test]
    fn close_drains_then_ends() {
        let inbox = Inbox::new(8, 1);
        inbox.push(report(1, 1));
        inbox.push_event(Event::Alive {
            node: 1,
            alive: true,
        });
        inbox.close();
        inbox.push(report(1, 2)); // ignored, and not counted
        let batch = inbox.take(Duration::from_secs(10)).expect("drains first");
        assert_eq!((batch.reports.len(), batch.events.len()), (1, 1));
        assert!(inbox.take(Duration::from_secs(10)).is_none());
        assert_eq!(inbox.received(), 1);
    }

    #[test]
    fn events_are_bounded_and_counted() {
        let inbox = Inbox::new(1, 1);
        for _ in 0..EVENT_CAPACITY + 5 {
            inbox.push_event(Event::Alive {
                node: 1,
                alive: false,
            });
        }
        assert_eq!(inbox.events_dropped(), 5);
    }
}
