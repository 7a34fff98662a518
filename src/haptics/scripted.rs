//! A device without hardware: it replays a trajectory in real time and records the forces
//! it receives. For tests, demos and experiments.

use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use super::device::{DeviceSpecs, DeviceState, HapticDevice};
use crate::error::{Error, Result};
use crate::keyframes::Track;

/// What a scripted device received: `(time s, force N)` per write.
pub type ForceLog = Arc<Mutex<Vec<(f64, [f64; 3])>>>;

/// Replays `track` (device frame, m, over its own clock from `open`).
pub struct ScriptedDevice {
    track: Track,
    specs: DeviceSpecs,
    start: Option<Instant>,
    /// A session's simulated clock, when it runs on one.
    clock: Option<std::sync::Arc<dyn super::clock::Clock>>,
    received: ForceLog,
    /// After this time (s) every read fails (a test hook for device faults).
    fail_after_s: Option<f64>,
    /// The trajectory's time at the device's open, s.
    start_at_s: f64,
}

impl ScriptedDevice {
    /// A device that follows `track` with the given specs.
    pub fn new(track: Track, specs: DeviceSpecs) -> ScriptedDevice {
        ScriptedDevice {
            track,
            specs,
            start: None,
            clock: None,
            received: Arc::new(Mutex::new(Vec::new())),
            fail_after_s: None,
            start_at_s: 0.0,
        }
    }

    /// Starts the replay `t_s` seconds into the trajectory (a session resumed at that
    /// simulated time).
    pub fn starting_at(mut self, t_s: f64) -> Self {
        self.start_at_s = t_s;
        self
    }

    /// A device replaying the keyframes of the tool `setup` drives, mapped into device space.
    pub fn replaying_tool(
        scene: &crate::Scene,
        setup: &super::HapticSetup,
        specs: DeviceSpecs,
    ) -> ScriptedDevice {
        let rows: Vec<[f64; 4]> = scene.tools[setup.tool]
            .keyframes
            .iter()
            .map(|k| {
                let d = setup.map.to_device(glam::DVec3::new(k[1], k[2], k[3]));
                [k[0], d.x, d.y, d.z]
            })
            .collect();
        ScriptedDevice::new(Track::new(&rows), specs)
    }

    /// Reads a trajectory CSV: a header line, then rows `t, x, y, z` (s, m), increasing in t.
    pub fn from_csv(path: &Path, specs: DeviceSpecs) -> Result<ScriptedDevice> {
        let mut r = csv::Reader::from_path(path).map_err(|e| Error::Data {
            path: path.display().to_string(),
            message: format!("cannot read the trajectory: {e}"),
        })?;
        let mut rows: Vec<[f64; 4]> = Vec::new();
        for (i, rec) in r.records().enumerate() {
            let rec = rec.map_err(|e| Error::Data {
                path: path.display().to_string(),
                message: e.to_string(),
            })?;
            let v: Vec<f64> = rec.iter().filter_map(|c| c.trim().parse().ok()).collect();
            if v.len() < 4 || v.iter().any(|x| !x.is_finite()) {
                return Err(Error::Data {
                    path: path.display().to_string(),
                    message: format!("row {}: needs four finite numbers t, x, y, z", i + 2),
                });
            }
            if rows.last().is_some_and(|l| v[0] <= l[0]) {
                return Err(Error::Data {
                    path: path.display().to_string(),
                    message: format!("row {}: time does not increase", i + 2),
                });
            }
            rows.push([v[0], v[1], v[2], v[3]]);
        }
        if rows.is_empty() {
            return Err(Error::Data {
                path: path.display().to_string(),
                message: "the trajectory has no rows".into(),
            });
        }
        Ok(ScriptedDevice::new(Track::new(&rows), specs))
    }

    /// The forces received so far (shared: readable while the device runs elsewhere).
    pub fn received(&self) -> ForceLog {
        self.received.clone()
    }

    /// Makes every read after `t_s` (s) fail, as a broken device would.
    pub fn fail_after(mut self, t_s: f64) -> Self {
        self.fail_after_s = Some(t_s);
        self
    }

    fn now_s(&self) -> f64 {
        match &self.clock {
            Some(c) => c.now_s(),
            None => self.start.map_or(0.0, |s| s.elapsed().as_secs_f64()),
        }
    }
}

impl HapticDevice for ScriptedDevice {
    fn specs(&self) -> DeviceSpecs {
        self.specs.clone()
    }

    fn open(&mut self) -> Result<()> {
        self.start = Some(Instant::now());
        Ok(())
    }

    fn use_clock(&mut self, clock: std::sync::Arc<dyn super::clock::Clock>) {
        self.clock = Some(clock);
    }

    fn read(&mut self) -> Result<DeviceState> {
        let t = self.now_s();
        if self.fail_after_s.is_some_and(|f| t > f) {
            return Err(Error::Device("scripted device: simulated fault".into()));
        }
        let h = 1e-3;
        Ok(DeviceState {
            time_s: t,
            position_m: self.track.at(t + self.start_at_s),
            velocity_m_s: self.track.chord_velocity(t + self.start_at_s, h),
            buttons: 0,
        })
    }

    fn write_force(&mut self, force_n: [f64; 3]) -> Result<()> {
        let t = self.now_s();
        if let Ok(mut v) = self.received.lock() {
            v.push((t, force_n));
        }
        Ok(())
    }

    fn close(&mut self) -> Result<()> {
        self.write_force([0.0; 3])
    }
}
