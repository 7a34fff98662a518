//! A haptic device made of the mouse: the viewer's drag and wheel events move a target
//! (in the view plane and in depth) that the stylus follows smoothly, and the force the
//! servo loop "sends" is kept for display instead of being felt. It runs through the same
//! servo loop and safety as a real device.
//!
//! Mouse events come at the display rate, in jumps; the stylus follows the target as a
//! critically damped second-order system (time constant [`FOLLOW_TAU_S`]), advanced in
//! closed form at every 1 kHz reading, so both its position and its velocity are
//! continuous: the tool moves smoothly and its penalty's damping term does not kick at
//! every mouse event (a first-order follower would, 60 times a second).

use std::sync::{Arc, Mutex};
use std::time::Instant;

use glam::DVec3;

use super::device::{DeviceSpecs, DeviceState, HapticDevice};
use super::mapping::DeviceMap;
use crate::error::{Error, Result};

/// Time constant with which the stylus follows the mouse's target, s.
pub const FOLLOW_TAU_S: f64 = 0.01;

/// What the mouse device shares with the window (or a test).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MouseState {
    /// Where the mouse put the stylus's target, device frame, m.
    pub target_m: [f64; 3],
    /// Stylus position in the device frame (following the target), m.
    pub position_m: [f64; 3],
    /// The last force the servo loop sent, device frame, N.
    pub force_n: [f64; 3],
    /// Buttons held, one bit each.
    pub buttons: u32,
    /// Stylus orientation, device frame (`[w, x, y, z]`; `None` until first turned, so the
    /// tool keeps its keyframed orientation).
    pub orientation: Option<[f64; 4]>,
}

/// The window's (or a test's) handle on a [`MouseDevice`].
#[derive(Debug, Clone)]
pub struct MouseHandle {
    state: Arc<Mutex<MouseState>>,
    map: DeviceMap,
}

impl MouseHandle {
    /// Moves the target by `delta_m` in the scene frame (m).
    pub fn move_scene(&self, delta_m: DVec3) {
        if let Ok(mut s) = self.state.lock() {
            let scene = self.map.position(s.target_m) + delta_m;
            s.target_m = self.map.to_device(scene).to_array();
        }
    }

    /// Puts the target at scene position `p_m` (m).
    pub fn set_scene_target(&self, p_m: DVec3) {
        if let Ok(mut s) = self.state.lock() {
            s.target_m = self.map.to_device(p_m).to_array();
        }
    }

    /// Turns the stylus by `angle_rad` (rad) about the scene axis `axis` (unit), as the
    /// viewer's rotate keys do.
    pub fn turn_scene(&self, axis: DVec3, angle_rad: f64) {
        if let Ok(mut s) = self.state.lock() {
            let q = super::mapping::quat(s.orientation.unwrap_or([1.0, 0.0, 0.0, 0.0]));
            let device_axis = self.map.vector_to_device(axis.normalize_or_zero());
            let turned = glam::DQuat::from_axis_angle(device_axis, angle_rad) * q;
            s.orientation = Some(super::mapping::wxyz(turned.normalize()));
        }
    }

    /// The target in the scene, m.
    pub fn scene_target(&self) -> DVec3 {
        let p = self.state.lock().map(|s| s.target_m).unwrap_or_default();
        self.map.position(p)
    }

    /// The stylus position in the scene, m.
    pub fn scene_position(&self) -> DVec3 {
        let p = self.state.lock().map(|s| s.position_m).unwrap_or_default();
        self.map.position(p)
    }

    /// The last force the servo loop sent, in the scene frame (N, the force on the hand:
    /// the object pushing back).
    pub fn scene_force_n(&self) -> DVec3 {
        let f = self.state.lock().map(|s| s.force_n).unwrap_or_default();
        self.map.rotation * DVec3::from_array(f)
    }
}

/// The mouse as a haptic device.
pub struct MouseDevice {
    state: Arc<Mutex<MouseState>>,
    specs: DeviceSpecs,
    start: Option<Instant>,
    /// A session's simulated clock, when it runs on one.
    clock: Option<std::sync::Arc<dyn super::clock::Clock>>,
    last_s: Option<f64>,
    /// The follower's velocity, device frame, m/s.
    velocity: [f64; 3],
}

impl MouseDevice {
    /// A mouse device starting at `start_scene_m` (scene frame, m) under `map`, and its
    /// handle.
    pub fn new(map: DeviceMap, start_scene_m: DVec3) -> (MouseDevice, MouseHandle) {
        let start = map.to_device(start_scene_m).to_array();
        let state = Arc::new(Mutex::new(MouseState {
            target_m: start,
            position_m: start,
            ..Default::default()
        }));
        (
            MouseDevice {
                state: state.clone(),
                specs: MouseDevice::specs_default(),
                start: None,
                clock: None,
                last_s: None,
                velocity: [0.0; 3],
            },
            MouseHandle { state, map },
        )
    }

    /// Another device on the same shared state as `handle` (a new session after a pause:
    /// the stylus stays where it was).
    pub fn from_handle(handle: &MouseHandle) -> MouseDevice {
        MouseDevice {
            state: handle.state.clone(),
            specs: MouseDevice::specs_default(),
            start: None,
            clock: None,
            last_s: None,
            velocity: [0.0; 3],
        }
    }

    /// A device that shows forces up to 100 N and reaches a metre each way (it has no
    /// motors to protect; the servo loop's force clamp and rate limit still apply).
    pub fn specs_default() -> DeviceSpecs {
        DeviceSpecs {
            name: "mouse (forces shown, not felt)".into(),
            max_force_n: 100.0,
            max_continuous_force_n: 100.0,
            max_stiffness_n_per_m: 1e5,
            workspace_m: [[-1.0; 3], [1.0; 3]],
            max_torque_n_m: 0.0,
        }
    }
}

impl HapticDevice for MouseDevice {
    fn specs(&self) -> DeviceSpecs {
        self.specs.clone()
    }

    fn open(&mut self) -> Result<()> {
        self.start = Some(Instant::now());
        Ok(())
    }

    fn read(&mut self) -> Result<DeviceState> {
        let t = match &self.clock {
            Some(c) => c.now_s(),
            None => self.start.map_or(0.0, |s| s.elapsed().as_secs_f64()),
        };
        let mut s = self
            .state
            .lock()
            .map_err(|_| Error::Device("mouse device: state poisoned".into()))?;
        if let Some(t0) = self.last_s
            && t > t0
        {
            // e(t) = (e0 + (v0 + w e0) t) exp(-w t) for the offset e from the target.
            let dt = t - t0;
            let w = 1.0 / FOLLOW_TAU_S;
            let decay = (-w * dt).exp();
            let target = s.target_m;
            for ((p, v), goal) in s.position_m.iter_mut().zip(&mut self.velocity).zip(target) {
                let e0 = *p - goal;
                let c = *v + w * e0;
                *p = goal + (e0 + c * dt) * decay;
                *v = (*v - w * c * dt) * decay;
            }
        }
        self.last_s = Some(t);
        Ok(DeviceState {
            time_s: t,
            position_m: s.position_m,
            velocity_m_s: self.velocity,
            orientation: s.orientation,
            buttons: s.buttons,
        })
    }

    fn write_force(&mut self, force_n: [f64; 3]) -> Result<()> {
        if let Ok(mut s) = self.state.lock() {
            s.force_n = force_n;
        }
        Ok(())
    }

    fn close(&mut self) -> Result<()> {
        self.write_force([0.0; 3])
    }

    fn use_clock(&mut self, clock: std::sync::Arc<dyn super::clock::Clock>) {
        self.clock = Some(clock);
    }
}
