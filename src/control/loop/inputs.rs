//! The tick's readings: follower, leader, cameras and the sim's task status read into the
//! loop's state, and the borrowed view of them a mode gets ([`CtxParts`] → `ModeCtx`).

use std::time::Instant;

use super::ControlLoop;
use crate::camera::Frame;
use crate::control::events::EventLog;
use crate::control::modes::ModeCtx;
use crate::dataset::EpisodeSink;
use crate::robot::bench::{TaskOracle, TaskStatus};
use crate::robot::{Joints, Observation};

impl ControlLoop {
    /// Read follower, leader and cameras into the loop's state. Returns the bus error text.
    pub(super) fn read_inputs(&mut self) -> (Option<Observation>, Option<String>) {
        let io0 = Instant::now();
        let read = self.follower.read();
        self.io_wall += io0.elapsed();
        let (obs, err) = match read {
            Ok(o) => {
                self.position = o.position;
                self.have_position = true;
                self.health = o.health;
                (Some(o), None)
            }
            Err(e) => (None, Some(e.to_string())),
        };
        self.leader_pos = self.leader.as_mut().and_then(|l| l.read().ok());
        for (slot, cam) in self.frames.iter_mut().zip(self.cameras.iter_mut()) {
            if let Some(f) = cam.latest() {
                *slot = Some(f);
            }
        }
        self.status = self.oracle.as_ref().map(|o| o.status());
        (obs, err)
    }

    pub(super) fn ctx_parts(&mut self) -> CtxParts<'_> {
        let frames: Vec<(String, Frame)> = self
            .cameras
            .iter()
            .zip(self.frames.iter())
            .filter_map(|(c, f)| f.clone().map(|f| (c.name().to_string(), f)))
            .collect();
        CtxParts {
            t: self.clock.now(),
            position: self.position,
            leader: self.leader_pos,
            frames,
            status: self.status.as_ref(),
            oracle: self.oracle.as_deref_mut(),
            sink: self.opts.sink.as_deref_mut(),
            events: &mut self.events,
        }
    }
}

/// Borrowed pieces of the loop a mode may touch.
pub(super) struct CtxParts<'a> {
    pub(super) t: f64,
    position: Joints,
    leader: Option<Joints>,
    pub(super) frames: Vec<(String, Frame)>,
    pub(super) status: Option<&'a TaskStatus>,
    oracle: Option<&'a mut (dyn TaskOracle + 'static)>,
    pub(super) sink: Option<&'a mut (dyn EpisodeSink + 'static)>,
    pub(super) events: &'a mut EventLog,
}

impl<'a> CtxParts<'a> {
    pub(super) fn ctx(&mut self) -> ModeCtx<'_> {
        ModeCtx {
            t: self.t,
            obs: None,
            position: self.position,
            leader: self.leader,
            frames: &self.frames,
            status: self.status,
            oracle: self.oracle.as_deref_mut(),
            sink: self.sink.as_deref_mut(),
            events: &mut *self.events,
        }
    }

    pub(super) fn view(&mut self, obs: Option<&'a Observation>) -> ModeCtx<'_> {
        let mut c = self.ctx();
        c.obs = obs;
        c
    }
}
