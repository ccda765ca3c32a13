//! The console's event log: a bounded list of [`LogEvent`]s shared with snapshots (cloned
//! only when it changes), every entry also emitted as a `tracing` line with its cause.

use std::collections::VecDeque;
use std::sync::Arc;

use super::snapshot::{Level, LogEvent};

/// Events kept for the console.
const CAPACITY: usize = 256;

/// Bounded event log.
#[derive(Debug, Clone, Default)]
pub struct EventLog {
    events: Arc<VecDeque<LogEvent>>,
}

impl EventLog {
    pub fn new() -> Self {
        Self::default()
    }

    /// Record an event at bench time `t` and log it.
    pub fn push(&mut self, t: f64, level: Level, message: impl Into<String>) {
        let message = message.into();
        match level {
            Level::Info => tracing::info!(target: "pact::control", t, "{message}"),
            Level::Warn => tracing::warn!(target: "pact::control", t, "{message}"),
            Level::Error => tracing::error!(target: "pact::control", t, "{message}"),
        }
        let events = Arc::make_mut(&mut self.events);
        if events.len() == CAPACITY {
            events.pop_front();
        }
        events.push_back(LogEvent { t, level, message });
    }

    pub fn info(&mut self, t: f64, message: impl Into<String>) {
        self.push(t, Level::Info, message)
    }
    pub fn warn(&mut self, t: f64, message: impl Into<String>) {
        self.push(t, Level::Warn, message)
    }
    pub fn error(&mut self, t: f64, message: impl Into<String>) {
        self.push(t, Level::Error, message)
    }

    /// The shared list for a snapshot.
    pub fn shared(&self) -> Arc<VecDeque<LogEvent>> {
        Arc::clone(&self.events)
    }

    pub fn iter(&self) -> impl Iterator<Item = &LogEvent> {
        self.events.iter()
    }
}
