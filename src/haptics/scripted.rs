//! A device without hardware: it replays a trajectory in real time and records the forces
//! it receives. For tests, demos and experiments.

use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use super::device::{DeviceSpecs, DeviceState, HapticDevice, Wrench};
use crate::error::{Error, Result};
use crate::keyframes::{OrientationTrack, Track};

/// What a scripted device received: `(time s, force N)` (or torque, N*m) per write.
pub type ForceLog = Arc<Mutex<Vec<(f64, [f64; 3])>>>;

/// Replays `track` (device frame, m, over its own clock from `open`), and optionally a
/// stylus orientation and the buttons.
pub struct ScriptedDevice {
    track: Track,
    orientation: Option<OrientationTrack>,
    /// `(from time s, buttons held)`, increasing in time: a step function.
    buttons: Vec<(f64, u32)>,
    /// What the device reports it can do, torque output included.
    specs: DeviceSpecs,
    start: Option<Instant>,
    /// A session's simulated clock, when it runs on one.
    clock: Option<std::sync::Arc<dyn super::clock::Clock>>,
    received: ForceLog,
    received_torque: ForceLog,
    /// After this time (s) every read fails (a test hook for device faults).
    fail_after_s: Option<f64>,
    /// The trajectory's time at the device's open, s.
    start_at_s: f64,
}

/// Latest first time of a trajectory CSV, s: it holds its first position until then.
pub const MAX_TRAJECTORY_START_S: f64 = 1.0;

impl ScriptedDevice {
    /// A device that follows `track` with the given specs.
    pub fn new(track: Track, specs: DeviceSpecs) -> ScriptedDevice {
        ScriptedDevice {
            track,
            orientation: None,
            buttons: Vec::new(),
            specs,
            start: None,
            clock: None,
            received: Arc::new(Mutex::new(Vec::new())),
            received_torque: Arc::new(Mutex::new(Vec::new())),
            fail_after_s: None,
            start_at_s: 0.0,
        }
    }

    /// Replays the stylus orientation `track` too (device frame).
    pub fn with_orientation(mut self, track: OrientationTrack) -> Self {
        self.orientation = Some(track);
        self
    }

    /// Holds the buttons `mask` from time `t_s` (s) on, until the next change; changes are
    /// given in increasing time.
    pub fn with_buttons(mut self, changes: &[(f64, u32)]) -> Self {
        self.buttons = changes.to_vec();
        self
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

    /// Reads a trajectory CSV (at most [`crate::files::MAX_CSV_BYTES`]): a header line, then rows `t, x, y, z` (s, m), increasing in
    /// t; columns named `qw, qx, qy, qz` in the header add the stylus orientation (a
    /// quaternion, device frame, slerped between rows) and a column `buttons` the buttons
    /// held (an integer bit mask, bit 0 for button 1, held until the next row).
    pub fn from_csv(path: &Path, specs: DeviceSpecs) -> Result<ScriptedDevice> {
        let bad = |message: String| Error::Data {
            path: path.display().to_string(),
            message,
        };
        let bytes = crate::files::read_capped(path, crate::files::MAX_CSV_BYTES, "a trajectory")
            .map_err(|e| match e {
                Error::Io { error, .. } => bad(format!("cannot read the trajectory: {error}")),
                e => e,
            })?;
        let mut r = csv::Reader::from_reader(bytes.as_slice());
        let header: Vec<String> = r
            .headers()
            .map_err(|e| bad(e.to_string()))?
            .iter()
            .map(|h| h.trim().to_ascii_lowercase())
            .collect();
        let col = |name: &str| header.iter().position(|h| h == name);
        let quat_cols: Vec<Option<usize>> = ["qw", "qx", "qy", "qz"].map(col).to_vec();
        let quat_cols: Option<Vec<usize>> = match quat_cols.iter().filter(|c| c.is_some()).count() {
            0 => None,
            4 => Some(quat_cols.into_iter().flatten().collect()),
            _ => {
                return Err(bad(
                    "the header names some of qw, qx, qy, qz: give all four".into(),
                ));
            }
        };
        let button_col = col("buttons");
        let mut rows: Vec<[f64; 4]> = Vec::new();
        let mut quats: Vec<[f64; 5]> = Vec::new();
        let mut buttons: Vec<(f64, u32)> = Vec::new();
        for (i, rec) in r.records().enumerate() {
            let rec = rec.map_err(|e| bad(e.to_string()))?;
            let num = |k: usize| rec.get(k).and_then(|c| c.trim().parse::<f64>().ok());
            let v: Vec<f64> = (0..4).filter_map(num).collect();
            if v.len() < 4 || v.iter().any(|x| !x.is_finite()) {
                return Err(bad(format!(
                    "row {}: needs four finite numbers t, x, y, z",
                    i + 2
                )));
            }
            if rows.last().is_some_and(|l| v[0] <= l[0]) {
                return Err(bad(format!("row {}: time does not increase", i + 2)));
            }
            if let Some(qc) = &quat_cols {
                let q: Vec<f64> = qc.iter().filter_map(|&k| num(k)).collect();
                if q.len() < 4
                    || q.iter().any(|x| !x.is_finite())
                    || q.iter().map(|c| c * c).sum::<f64>() < 1e-24
                {
                    return Err(bad(format!(
                        "row {}: qw, qx, qy, qz must be four finite numbers, not all zero",
                        i + 2
                    )));
                }
                quats.push([v[0], q[0], q[1], q[2], q[3]]);
            }
            if let Some(k) = button_col {
                let b = rec
                    .get(k)
                    .and_then(|c| c.trim().parse::<u32>().ok())
                    .ok_or_else(|| {
                        bad(format!(
                            "row {}: buttons must be a whole number (a bit mask)",
                            i + 2
                        ))
                    })?;
                buttons.push((v[0], b));
            }
            rows.push([v[0], v[1], v[2], v[3]]);
        }
        if rows.is_empty() {
            return Err(bad("the trajectory has no rows".into()));
        }
        // Times count from the session's start; a trajectory on another clock would hold
        // its first position for the whole session without a word.
        let t0 = rows[0][0];
        if t0 < 0.0 {
            return Err(bad(format!(
                "row 2: time {} s is negative: a trajectory's times are seconds from the \
                 session's start (0 s)",
                crate::scene::validate::num(t0)
            )));
        }
        if t0 > MAX_TRAJECTORY_START_S {
            return Err(bad(format!(
                "row 2: the trajectory starts at t = {} s: its times are seconds from the \
                 session's start, and it may wait at most {MAX_TRAJECTORY_START_S} s (subtract \
                 {} s from every time)",
                crate::scene::validate::num(t0),
                crate::scene::validate::num(t0)
            )));
        }
        let mut d = ScriptedDevice::new(Track::new(&rows), specs).with_buttons(&buttons);
        if !quats.is_empty() {
            d = d.with_orientation(OrientationTrack::new(&quats));
        }
        Ok(d)
    }

    /// The buttons held at `t_s` (s).
    fn buttons_at(&self, t_s: f64) -> u32 {
        let j = self.buttons.partition_point(|b| b.0 <= t_s);
        if j == 0 { 0 } else { self.buttons[j - 1].1 }
    }

    /// The forces received so far (shared: readable while the device runs elsewhere).
    pub fn received(&self) -> ForceLog {
        self.received.clone()
    }

    /// The torques received so far (N*m, device frame; zeros for a device whose specs have
    /// no torque output).
    pub fn received_torque(&self) -> ForceLog {
        self.received_torque.clone()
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
        let at = t + self.start_at_s;
        Ok(DeviceState {
            time_s: t,
            position_m: self.track.at(at),
            velocity_m_s: self.track.chord_velocity(at, h),
            orientation: self
                .orientation
                .as_ref()
                .map(|o| crate::keyframes::wxyz(o.at(at))),
            buttons: self.buttons_at(at),
        })
    }

    fn write_force(&mut self, force_n: [f64; 3]) -> Result<()> {
        self.write_wrench(&Wrench {
            force_n,
            torque_n_m: [0.0; 3],
        })
    }

    fn write_wrench(&mut self, w: &Wrench) -> Result<()> {
        let t = self.now_s();
        if let Ok(mut v) = self.received.lock() {
            v.push((t, w.force_n));
        }
        if let Ok(mut v) = self.received_torque.lock() {
            v.push((t, w.torque_n_m));
        }
        Ok(())
    }

    fn close(&mut self) -> Result<()> {
        self.write_force([0.0; 3])
    }
}
