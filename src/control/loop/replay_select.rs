//! Which recorded episode replay will play, loaded from the replay source up front so
//! arming replay never waits on disk.

use super::{Active, ControlLoop};

impl ControlLoop {
    pub(super) fn select_replay(&mut self, k: usize) {
        let t = self.now();
        if matches!(self.active, Active::Replay(_)) {
            self.events
                .warn(t, "cannot change the episode while replaying");
            return;
        }
        let Some(src) = self.opts.replay.as_mut() else {
            self.events.warn(t, "no dataset is open for replay");
            return;
        };
        match src.load(k) {
            Ok(ep) => {
                self.events.info(
                    t,
                    format!(
                        "replay: episode {k} ({} frames at {} fps)",
                        ep.actions.len(),
                        ep.fps
                    ),
                );
                self.replay_episode = Some(ep);
            }
            Err(e) => self
                .events
                .error(t, format!("replay: cannot load episode {k}: {e}")),
        }
    }
}
