//! The supervisor's event log: what happened, newest last, with increasing ids, as the links
//! show it (HTTP `/events`, MAVLink STATUSTEXT). Bounded to [`MAX_EVENTS`] (oldest dropped
//! first); every event is also traced at its severity's level.
//!
//! Readers share one `Arc` snapshot that is rebuilt only when an event was added, so a link
//! polling the log every cycle copies nothing while nothing happens.

use crate::control::api::{Event, Severity};
use std::sync::Arc;

/// At most this many events are kept (oldest dropped first).
pub const MAX_EVENTS: usize = 200;

/// The bounded event log.
#[derive(Debug, Clone)]
pub struct EventLog {
    events: Vec<Event>,
    shared: Arc<Vec<Event>>,
    dirty: bool,
    next_id: u64,
}

impl Default for EventLog {
    fn default() -> EventLog {
        EventLog {
            events: Vec::new(),
            shared: Arc::new(Vec::new()),
            dirty: false,
            next_id: 1,
        }
    }
}

impl EventLog {
    /// Add an event at loop time `time_s` (ids start at 1 and increase by one per event).
    pub fn push(&mut self, time_s: f64, severity: Severity, text: String) {
        match severity {
            Severity::Info => tracing::info!(target: "hexd::supervisor", "{text}"),
            Severity::Warning => tracing::warn!(target: "hexd::supervisor", "{text}"),
            _ => tracing::error!(target: "hexd::supervisor", "{text}"),
        }
        if self.events.len() >= MAX_EVENTS {
            self.events.remove(0);
        }
        self.events.push(Event {
            id: self.next_id,
            time_s,
            severity,
            text,
        });
        self.next_id += 1;
        self.dirty = true;
    }

    /// The log as a shared vector; a new `Arc` only when an event was added since the last call.
    pub fn shared(&mut self) -> Arc<Vec<Event>> {
        if self.dirty {
            self.shared = Arc::new(self.events.clone());
            self.dirty = false;
        }
        Arc::clone(&self.shared)
    }

    /// Newest event, if any.
    pub fn last(&self) -> Option<&Event> {
        self.events.last()
    }

    /// How many events are kept now.
    pub fn len(&self) -> usize {
        self.events.len()
    }

    /// No event yet.
    pub fn is_empty(&self) -> bool {
        self.events.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounded_with_increasing_ids_and_one_arc_per_change() {
        let mut log = EventLog::default();
        assert!(log.is_empty());
        let a = log.shared();
        assert!(
            Arc::ptr_eq(&a, &log.shared()),
            "no event: the same snapshot"
        );
        for i in 0..(MAX_EVENTS + 5) {
            log.push(i as f64, Severity::Info, format!("e{i}"));
        }
        assert_eq!(log.len(), MAX_EVENTS);
        let b = log.shared();
        assert!(!Arc::ptr_eq(&a, &b));
        assert_eq!(b.first().map(|e| e.id), Some(6), "the oldest five dropped");
        assert_eq!(log.last().map(|e| e.id), Some(MAX_EVENTS as u64 + 5));
        assert!(b.windows(2).all(|w| w[1].id == w[0].id + 1));
        assert_eq!(log.last().map(|e| e.time_s), Some((MAX_EVENTS + 4) as f64));
    }
}
