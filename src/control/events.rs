//! The console's event log: a bounded list of [`LogEvent`]s shared with snapshots (cloned
//! only when it changes), every entry also emitted as a `tracing` line with its cause.
//! Consecutive repeats of one event fold into a single entry with a count and the latest
//! time, so a watchdog tripping every tick cannot push everything else out of the log.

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

/// `message` at `level` repeats `last`: the same text, or the same watchdog tripping again
/// (its cause carries the tick's numbers, e.g. "tick took 41.2 ms"). The newest text is kept.
fn repeats(last: &LogEvent, level: Level, message: &str) -> bool {
    if last.level != level {
        return false;
    }
    if last.message == message {
        return true;
    }
    match (watchdog_kind(&last.message), watchdog_kind(message)) {
        (Some(a), Some(b)) => a == b,
        _ => false,
    }
}

/// `Deadline` in "watchdog Deadline: …" (the loop's wording for a trip).
fn watchdog_kind(message: &str) -> Option<&str> {
    let rest = message.strip_prefix("watchdog ")?;
    let (kind, _) = rest.split_once(':')?;
    (!kind.is_empty() && kind.chars().all(|c| c.is_ascii_alphanumeric())).then_some(kind)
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
        if let Some(last) = events.back_mut() {
            if repeats(last, level, &message) {
                last.t = t;
                last.message = message;
                last.count = last.count.saturating_add(1);
                return;
            }
        }
        if events.len() == CAPACITY {
            events.pop_front();
        }
        events.push_back(LogEvent {
            t,
            level,
            message,
            count: 1,
        });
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

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(log: &EventLog) -> Vec<(f64, u32, String)> {
        log.iter()
            .map(|e| (e.t, e.count, e.message.clone()))
            .collect()
    }

    #[test]
    fn consecutive_repeats_fold_into_one_entry_with_the_latest_time() {
        let mut log = EventLog::new();
        log.info(1.0, "armed: Policy at 30 fps");
        for i in 0..12 {
            log.warn(
                2.0 + 0.1 * i as f64,
                "watchdog InferenceOverrun: inference slower than the control period: holding",
            );
        }
        log.error(4.0, "E-STOP: operator");
        log.warn(
            4.5,
            "watchdog InferenceOverrun: inference slower than the control period: holding",
        );
        let s = summary(&log);
        assert_eq!(s.len(), 4, "{s:?}");
        assert_eq!(s[1].1, 12);
        assert!((s[1].0 - 3.1).abs() < 1e-9, "latest time kept: {s:?}");
        assert_eq!(
            (s[2].1, s[3].1),
            (1, 1),
            "a repeat after another event is new"
        );
    }

    #[test]
    fn one_watchdog_with_changing_numbers_folds_but_other_events_do_not() {
        let mut log = EventLog::new();
        log.warn(
            1.0,
            "watchdog Deadline: control loop tick took 41.2 ms > 33.3 ms: holding",
        );
        log.warn(
            1.1,
            "watchdog Deadline: control loop tick took 52.9 ms > 33.3 ms: holding",
        );
        // A different watchdog, a different level, and messages that only look alike.
        log.warn(
            1.2,
            "watchdog StaleFrame: camera `top`: no frame yet (limit 200 ms): holding",
        );
        log.error(
            1.3,
            "watchdog StaleFrame: camera `top`: no frame yet (limit 200 ms): holding",
        );
        log.info(2.0, "saved episode 0 (15 frames)");
        log.info(3.0, "saved episode 1 (15 frames)");
        let s = summary(&log);
        assert_eq!(s.len(), 5, "{s:?}");
        assert_eq!(s[0].1, 2);
        assert!(s[0].2.contains("52.9"), "newest text kept: {s:?}");
        assert_eq!(s[4].2, "saved episode 1 (15 frames)");
        assert_eq!(s[3].2, "saved episode 0 (15 frames)");
    }

    #[test]
    fn the_log_stays_bounded() {
        let mut log = EventLog::new();
        for i in 0..(CAPACITY + 10) {
            log.info(i as f64, format!("event {i}"));
        }
        let s = summary(&log);
        assert_eq!(s.len(), CAPACITY);
        assert_eq!(s[0].2, "event 10");
    }
}
