//! The servo loop's body ([`ServoCore::tick`]), the local contact model between physics
//! updates, the safety chain and the loop statistics.
//!
//! Each tick: read the newest force the physics finished (a triple buffer); map the device
//! pose into the scene ([`DeviceMap`]: position, velocity and, where the device reports
//! one, orientation) and through the buttons ([`Buttons`]: the clutch holds the tool and
//! re-indexes on release, the pause button toggles the force off); move the tool there
//! (`coupling = "direct"`) or let the virtual coupling's simulated tool move towards it
//! ([`super::coupling`]); hand the tool's pose to the physics (a bounded channel,
//! `try_send`: never blocks; the physics keeps the history and interpolates the pose at its
//! own simulated time). The contact force on the tool comes from a local model (the physics
//! force plus a contact stiffness, estimated from successive physics updates, times the
//! depth gained since the pose that force was computed for), so the force is smooth at the
//! servo rate even when physics updates come slower; the hand feels it directly, or the
//! coupling's spring-damper. The physics' torque on the tool goes to a device with torque
//! output. Then the safety chain, always on: a non-finite force or torque, a physics fault
//! (divergence), a device error or physics falling more than `max_lag` behind zero both
//! and latch a fault; otherwise they are ramped in over `ramp_in`, clamped to `max_force`
//! (`max_torque`) and limited in their rate of change (the clutch and the pause bring them
//! to zero through the same rate limit).

use std::time::Instant;

use glam::DVec3;
use std::sync::mpsc::SyncSender;

use triple_buffer::Output;

use super::coupling::{ContactLoad, CouplingParams, VirtualTool};
use super::device::{DeviceState, Wrench};
pub use super::mapping::DeviceMap;
use super::mapping::{Buttons, ScenePose, wxyz};
use crate::error::Result;

/// The largest angular velocity the tool is given, rad/s (a hand turns a stylus at a few
/// tens of rad/s at most).
pub const MAX_ANGULAR_VELOCITY_RAD_S: f64 = 100.0;

/// The servo loop's settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ServoSettings {
    /// Servo rate, Hz.
    pub rate_hz: f64,
    /// Device newtons per scene newton.
    pub force_scale: f64,
    /// Largest force sent, N.
    pub max_force_n: f64,
    /// Largest change of the force sent, N/s.
    pub max_force_rate_n_per_s: f64,
    /// Ramp-in time at the start, s.
    pub ramp_in_s: f64,
    /// Physics may be this far behind before the loop faults, s.
    pub max_lag_s: f64,
    /// Upper bound of the local model's stiffness, scene N/m (from the device's
    /// renderable stiffness).
    pub max_local_stiffness_n_per_m: f64,
    /// Largest torque sent, N*m; 0 sends none (a device without torque output).
    pub max_torque_n_m: f64,
    /// The virtual coupling (scene units); `None` renders the contact directly.
    pub coupling: Option<CouplingParams>,
    /// Whether the virtual coupling's port is watched by the time-domain passivity
    /// controller (default on; off leaves the coupling's own passivity to its damper).
    pub passivity_control: bool,
    /// Buttons (bit mask) that clutch while held; 0 for none.
    pub clutch_buttons: u32,
    /// Buttons (bit mask) that toggle the force off and on; 0 for none.
    pub pause_buttons: u32,
}

impl ServoSettings {
    /// Settings with the given rate and limits, direct rendering, no torque, no buttons.
    pub fn direct(
        rate_hz: f64,
        max_force_n: f64,
        max_force_rate_n_per_s: f64,
        ramp_in_s: f64,
        max_lag_s: f64,
        max_local_stiffness_n_per_m: f64,
    ) -> ServoSettings {
        ServoSettings {
            rate_hz,
            force_scale: 1.0,
            max_force_n,
            max_force_rate_n_per_s,
            ramp_in_s,
            max_lag_s,
            max_local_stiffness_n_per_m,
            max_torque_n_m: 0.0,
            coupling: None,
            passivity_control: true,
            clutch_buttons: 0,
            pause_buttons: 0,
        }
    }
}

/// The device's pose as handed to the physics.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PoseMsg {
    /// 1, 2, ... (0: none yet).
    pub seq: u64,
    /// Device clock, s (the simulation's clock too).
    pub time_s: f64,
    /// Tool position in the scene, m.
    pub position_m: [f64; 3],
    /// Tool velocity in the scene, m/s.
    pub velocity_m_s: [f64; 3],
    /// Tool orientation in the scene (tool frame to scene, `[w, x, y, z]`), where the
    /// device reports one.
    pub orientation: Option<[f64; 4]>,
    /// Tool angular velocity in the scene, rad/s.
    pub angular_velocity_rad_s: [f64; 3],
}

/// A force the physics finished.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ForceMsg {
    /// 1, 2, ... (0: none yet).
    pub seq: u64,
    /// The pose the force was computed for (its `seq` 0 before any pose arrived).
    pub pose: PoseMsg,
    /// Force of the object on the tool, scene frame, N.
    pub force_n: [f64; 3],
    /// Torque of the object on the tool about its centre, scene frame, N*m.
    pub torque_n_m: [f64; 3],
    /// Simulated time of the force, s.
    pub sim_time_s: f64,
    /// Steps the physics has taken.
    pub steps: u64,
    /// Set when the physics failed (divergence): the loop must stop the force.
    pub fault: Option<String>,
}

/// One servo tick, for the per-tick CSV.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct TickRecord {
    /// Device clock, s.
    pub time_s: f64,
    /// Device position, m.
    pub device_position_m: [f64; 3],
    /// The tool's position in the scene as handed to the physics, m (the mapped device
    /// position, or the virtual coupling's simulated tool).
    pub scene_position_m: [f64; 3],
    /// Force sent to the device, N (device frame).
    pub force_n: [f64; 3],
    /// Torque sent to the device, N*m (device frame).
    pub torque_n_m: [f64; 3],
}

/// Loop statistics, as printed and as `--stats` JSON.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct LoopStats {
    /// Target servo rate, Hz.
    pub target_rate_hz: f64,
    /// Ticks run.
    pub ticks: u64,
    /// Ticks per second over the session.
    pub achieved_rate_hz: f64,
    /// Median absolute deviation of a period from the target, us.
    pub jitter_p50_us: f64,
    /// 99th percentile of it, us.
    pub jitter_p99_us: f64,
    /// Largest, us.
    pub jitter_max_us: f64,
    /// Periods longer than 1.5 targets.
    pub overruns: u64,
    /// Overruns per minute.
    pub overruns_per_min: f64,
    /// Physics steps per wall second.
    pub physics_steps_per_s: f64,
    /// Physics updates (forces) per wall second.
    pub physics_updates_per_s: f64,
    /// Pose-to-force lag (the device time from a pose to the servo tick that first used
    /// the force computed for it): median, ms.
    pub lag_p50_ms: f64,
    /// 99th percentile, ms.
    pub lag_p99_ms: f64,
    /// Largest, ms.
    pub lag_max_ms: f64,
    /// Ticks whose force was clamped to the maximum.
    pub clamp_events: u64,
    /// Ticks whose force change was limited.
    pub rate_limit_events: u64,
    /// Ticks with the clutch held.
    pub clutched_ticks: u64,
    /// Ticks with the force paused.
    pub paused_ticks: u64,
    /// Ticks where the virtual coupling's passivity controller added damping.
    pub passivity_ticks: u64,
    /// The energy it took out, J.
    pub passivity_dissipated_j: f64,
    /// The energy the forces sent put into the device over the session, J (the passivity
    /// observer; at most 0 for a passive interface).
    pub energy_into_device_j: f64,
    /// Why the loop stopped the force, if it did.
    pub fault: Option<String>,
    /// Session length, s.
    pub duration_s: f64,
}

/// The servo loop's state: see the module docs.
pub struct ServoCore {
    settings: ServoSettings,
    map: DeviceMap,
    poses: SyncSender<PoseMsg>,
    forces: Output<ForceMsg>,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    seq: u64,
    last_tick_s: Option<f64>,
    first_tick_s: Option<f64>,
    /// Bounded statistics of the periods and lags (the same memory for an hour as for a
    /// minute; recording allocates nothing).
    timing: TickTiming,
    last_force_seq: u64,
    last_force_at_s: f64,
    prev: Option<ForceMsg>,
    current: Option<ForceMsg>,
    k_local: f64,
    sent: Wrench,
    buttons: Buttons,
    tool: Option<VirtualTool>,
    /// The previous reading's orientation (scene) and time, for the angular velocity.
    last_orientation: Option<(glam::DQuat, f64)>,
    /// The angular velocity estimate, rad/s (scene frame).
    omega: DVec3,
    /// The passivity observer: the energy the forces sent have put into the device so
    /// far (J, device frame), and the device position at the last tick (m).
    port_energy_j: f64,
    last_device_m: Option<DVec3>,
    stats: LoopStats,
    steps: u64,
    updates: u64,
    /// Per tick, when recording.
    pub log: Vec<TickRecord>,
    record: bool,
    clock: Instant,
}

impl ServoCore {
    /// A servo core handing poses to `poses` and taking forces from `forces`; it asks the
    /// device to stop once `stop` is set (sending zero first).
    pub fn new(
        settings: ServoSettings,
        map: DeviceMap,
        poses: SyncSender<PoseMsg>,
        forces: Output<ForceMsg>,
        stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
        record: bool,
    ) -> ServoCore {
        ServoCore {
            stats: LoopStats {
                target_rate_hz: settings.rate_hz,
                ..LoopStats::default()
            },
            settings,
            map,
            poses,
            forces,
            stop,
            seq: 0,
            last_tick_s: None,
            first_tick_s: None,
            timing: TickTiming::new(),
            last_force_seq: 0,
            last_force_at_s: 0.0,
            prev: None,
            current: None,
            k_local: 0.0,
            sent: Wrench::ZERO,
            buttons: Buttons::new(settings.clutch_buttons, settings.pause_buttons),
            tool: settings.coupling.map(VirtualTool::new),
            last_orientation: None,
            omega: DVec3::ZERO,
            port_energy_j: 0.0,
            last_device_m: None,
            steps: 0,
            updates: 0,
            log: Vec::new(),
            record,
            clock: Instant::now(),
        }
    }

    /// Latches a fault: from now on the force is zero.
    fn fault(&mut self, why: String) {
        if self.stats.fault.is_none() {
            self.stats.fault = Some(why);
        }
    }

    /// One servo tick: see the module docs. Returns the force and torque to send (device
    /// frame) and whether the loop goes on.
    pub fn tick(&mut self, reading: Result<DeviceState>) -> (Wrench, bool) {
        let wall = self.clock.elapsed().as_secs_f64();
        if let Some(last) = self.last_tick_s {
            self.timing.period(wall - last, 1.0 / self.settings.rate_hz);
        }
        self.last_tick_s = Some(wall);
        self.first_tick_s.get_or_insert(wall);
        self.stats.ticks += 1;
        let go_on = !self.stop.load(std::sync::atomic::Ordering::Relaxed);
        let state = match reading {
            Ok(s) => s,
            Err(e) => {
                self.fault(format!("device error: {e}"));
                return (Wrench::ZERO, false);
            }
        };
        // The observer: the last force sent, held while the device moved here.
        let here = DVec3::from_array(state.position_m);
        if let Some(prev) = self.last_device_m {
            self.port_energy_j += DVec3::from_array(self.sent.force_n).dot(here - prev);
        }
        self.last_device_m = Some(here);
        self.take_physics(state.time_s);
        let device = self.scene_pose(&state);
        let (target, effect) = self.buttons.apply(device, state.buttons);
        self.stats.clutched_ticks += effect.clutched as u64;
        self.stats.paused_ticks += effect.paused as u64;
        let h = 1.0 / self.settings.rate_hz;
        // The tool's pose and the force on the hand (scene frame, N).
        let (tool, hand) = match self.tool {
            None => (target, self.contact_at(target.position_m).force_n),
            Some(mut t) => {
                let load = self.contact_at(t.position_m().unwrap_or(target.position_m));
                let moved = t.step(&target, load, h);
                self.tool = Some(t);
                moved
            }
        };
        self.seq += 1;
        // A full channel (physics stalled) drops the pose; the stall is caught above.
        let _ = self.poses.try_send(PoseMsg {
            seq: self.seq,
            time_s: state.time_s,
            position_m: tool.position_m.to_array(),
            velocity_m_s: tool.velocity_m_s.to_array(),
            orientation: tool.orientation.map(wxyz),
            angular_velocity_rad_s: tool.angular_velocity_rad_s.to_array(),
        });
        let s = &self.settings;
        let torque = match &self.current {
            Some(m) if s.max_torque_n_m > 0.0 => {
                // Lengths scale by `scale`, forces by `force_scale`.
                let scale = s.force_scale / self.map.scale;
                scale * self.map.vector_to_device(DVec3::from_array(m.torque_n_m))
            }
            _ => DVec3::ZERO,
        };
        let wanted = Wrench {
            force_n: (s.force_scale * self.map.vector_to_device(hand)).to_array(),
            torque_n_m: torque.to_array(),
        };
        if !wanted.is_finite() {
            self.fault("a non-finite force or torque was computed".into());
        }
        // A fault, or the last tick of the session: zero at once. The clutch and the
        // pause: zero through the rate limit.
        let out = if self.stats.fault.is_some() || !go_on {
            Wrench::ZERO
        } else if effect.clutched || effect.paused {
            self.safe(Wrench::ZERO, state.time_s)
        } else {
            self.safe(wanted, state.time_s)
        };
        let out = if self.tool.is_some() && self.settings.passivity_control {
            self.passivity_control(out, DVec3::from_array(state.velocity_m_s), h)
        } else {
            out
        };
        self.sent = out;
        if self.record {
            self.log.push(TickRecord {
                time_s: state.time_s,
                device_position_m: state.position_m,
                scene_position_m: tool.position_m.to_array(),
                force_n: out.force_n,
                torque_n_m: out.torque_n_m,
            });
        }
        (out, go_on && self.stats.fault.is_none())
    }

    /// The passivity controller of the virtual coupling's port (Hannaford and Ryu's
    /// time-domain passivity control): where the force `out` held over the coming period
    /// `h_s` at the device's velocity `v_m_s` (device frame) would leave the observed
    /// energy into the device positive, a damper against that velocity takes out the
    /// excess (bounded by the force limit).
    fn passivity_control(&mut self, out: Wrench, v_m_s: DVec3, h_s: f64) -> Wrench {
        let f = DVec3::from_array(out.force_n);
        let predicted = self.port_energy_j + f.dot(v_m_s) * h_s;
        let v2 = v_m_s.length_squared();
        if predicted <= 0.0 || v2 * h_s <= 0.0 || !predicted.is_finite() {
            return out;
        }
        let alpha = predicted / (v2 * h_s);
        let mut extra = -alpha * v_m_s;
        let max = self.settings.max_force_n;
        if extra.length() > max {
            extra *= max / extra.length();
        }
        let mut g = f + extra;
        if g.length() > max {
            g *= max / g.length();
        }
        self.stats.passivity_ticks += 1;
        self.stats.passivity_dissipated_j += (f - g).dot(v_m_s) * h_s;
        Wrench {
            force_n: g.to_array(),
            ..out
        }
    }

    /// The device reading mapped into the scene, with the angular velocity from the last
    /// two orientations: over at least half a servo period (readings closer in time keep
    /// the last estimate, so that a repeated or jittered reading cannot make a spin of
    /// it), bounded by [`MAX_ANGULAR_VELOCITY_RAD_S`].
    fn scene_pose(&mut self, state: &DeviceState) -> ScenePose {
        let orientation = state.orientation.map(|q| self.map.orientation(q));
        if let Some(q) = orientation {
            match self.last_orientation {
                Some((q0, t0)) if state.time_s - t0 >= 0.5 / self.settings.rate_hz => {
                    let d = q * q0.inverse();
                    // The shorter way round.
                    let d = if d.w < 0.0 { -d } else { d };
                    let w = d.to_scaled_axis() / (state.time_s - t0);
                    self.omega = if w.length() > MAX_ANGULAR_VELOCITY_RAD_S {
                        w * (MAX_ANGULAR_VELOCITY_RAD_S / w.length())
                    } else {
                        w
                    };
                    self.last_orientation = Some((q, state.time_s));
                }
                Some(_) => {}
                None => self.last_orientation = Some((q, state.time_s)),
            }
        }
        let omega = if orientation.is_some() {
            self.omega
        } else {
            DVec3::ZERO
        };
        ScenePose {
            position_m: self.map.position(state.position_m),
            velocity_m_s: self.map.velocity(state.velocity_m_s),
            orientation,
            angular_velocity_rad_s: omega,
        }
    }

    /// Takes the newest physics force: faults, the lag checks, the local stiffness.
    fn take_physics(&mut self, now_s: f64) {
        let msg = self.forces.read().clone();
        if let Some(f) = &msg.fault {
            self.fault(format!("physics: {f}"));
        }
        let behind = now_s - msg.sim_time_s;
        if msg.seq > 0 && behind > self.settings.max_lag_s {
            self.fault(format!(
                "physics fell behind: simulated time is {:.1} ms behind real time (limit \
                 {:.1} ms); use a smaller lattice, a faster backend or a larger haptic.max_lag",
                behind * 1e3,
                self.settings.max_lag_s * 1e3
            ));
        }
        if msg.seq != self.last_force_seq {
            self.last_force_seq = msg.seq;
            self.last_force_at_s = now_s;
            self.updates += 1;
            self.steps = msg.steps;
            if msg.pose.seq > 0 {
                self.timing.lag(now_s - msg.pose.time_s);
            }
            self.update_stiffness(&msg);
            self.prev = self.current.replace(msg);
        } else {
            let waited = now_s - self.last_force_at_s;
            let limit = if self.last_force_seq == 0 {
                self.settings.max_lag_s.max(1.0)
            } else {
                self.settings.max_lag_s
            };
            if waited > limit {
                self.fault(format!(
                    "physics fell behind: no new force for {:.1} ms (limit {:.1} ms)",
                    waited * 1e3,
                    limit * 1e3
                ));
            }
        }
    }

    /// The local model's contact force on the tool at scene position `pos` (scene frame,
    /// N) and its stiffness along it (N/m).
    fn contact_at(&self, pos: DVec3) -> ContactLoad {
        let Some(m) = &self.current else {
            return ContactLoad::default();
        };
        let f = DVec3::from_array(m.force_n);
        let mag = f.length();
        if !f.is_finite() {
            return ContactLoad {
                force_n: f,
                stiffness_n_per_m: 0.0,
            };
        }
        if mag == 0.0 {
            return ContactLoad::default();
        }
        let n = f / mag;
        let used = DVec3::from_array(m.pose.position_m);
        // Depth gained since the physics' pose: against the force direction.
        let deeper = -(pos - used).dot(n);
        let total = mag + self.k_local * deeper;
        if total <= 0.0 {
            return ContactLoad::default();
        }
        ContactLoad {
            force_n: total * n,
            stiffness_n_per_m: self.k_local,
        }
    }

    /// Estimates the contact stiffness (scene N/m) from two successive physics updates.
    fn update_stiffness(&mut self, m: &ForceMsg) {
        let Some(p) = &self.current else { return };
        let (f0, f1) = (DVec3::from_array(p.force_n), DVec3::from_array(m.force_n));
        if f1.length() <= 0.0 || f0.length() <= 0.0 {
            return;
        }
        let n = f1.normalize();
        let dx =
            -(DVec3::from_array(m.pose.position_m) - DVec3::from_array(p.pose.position_m)).dot(n);
        if dx.abs() > 1e-7 {
            let k = ((f1.length() - f0.length()) / dx)
                .clamp(0.0, self.settings.max_local_stiffness_n_per_m);
            self.k_local = 0.8 * self.k_local + 0.2 * k;
        }
    }

    /// Ramp-in, magnitude clamp and rate limit of the force and the torque.
    fn safe(&mut self, want: Wrench, t_s: f64) -> Wrench {
        let s = self.settings;
        let ramp = if s.ramp_in_s > 0.0 {
            (t_s / s.ramp_in_s).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let force = self.limit(
            DVec3::from_array(want.force_n) * ramp,
            DVec3::from_array(self.sent.force_n),
            s.max_force_n,
            s.max_force_rate_n_per_s / s.rate_hz,
        );
        let torque = if s.max_torque_n_m > 0.0 {
            // The torque's rate limit in the force's proportion.
            let rate = s.max_force_rate_n_per_s * s.max_torque_n_m / s.max_force_n.max(1e-12);
            self.limit(
                DVec3::from_array(want.torque_n_m) * ramp,
                DVec3::from_array(self.sent.torque_n_m),
                s.max_torque_n_m,
                rate / s.rate_hz,
            )
        } else {
            DVec3::ZERO
        };
        Wrench {
            force_n: force.to_array(),
            torque_n_m: torque.to_array(),
        }
    }

    /// `v` clamped to `max` and moved at most `step` from `sent`.
    fn limit(&mut self, mut v: DVec3, sent: DVec3, max: f64, step: f64) -> DVec3 {
        if v.length() > max {
            v *= max / v.length();
            self.stats.clamp_events += 1;
        }
        let d = v - sent;
        if d.length() > step {
            v = sent + d * (step / d.length());
            self.stats.rate_limit_events += 1;
        }
        v
    }

    /// The statistics so far.
    pub fn stats(&self) -> LoopStats {
        let mut st = self.stats.clone();
        let span = match (self.first_tick_s, self.last_tick_s) {
            (Some(a), Some(b)) if b > a => b - a,
            _ => 0.0,
        };
        st.duration_s = span;
        if span > 0.0 {
            st.achieved_rate_hz = self.timing.periods as f64 / span;
            st.physics_steps_per_s = self.steps as f64 / span;
            st.physics_updates_per_s = self.updates as f64 / span;
        }
        st.overruns = self.timing.overruns;
        st.energy_into_device_j = self.port_energy_j;
        if span > 0.0 {
            st.overruns_per_min = st.overruns as f64 * 60.0 / span;
        }
        (st.jitter_p50_us, st.jitter_p99_us, st.jitter_max_us) = self.timing.jitter_us();
        let (p50, p99, max) = percentiles_ns(&self.timing.lag_ns);
        (st.lag_p50_ms, st.lag_p99_ms, st.lag_max_ms) = (p50 * 1e-6, p99 * 1e-6, max * 1e-6);
        st
    }

    /// The timing statistics' memory, bytes (fixed when the core is made).
    pub fn timing_memory_bytes(&self) -> usize {
        self.timing.memory_bytes()
    }
}

/// Largest period deviation or lag recorded exactly, ns (1000 s); larger ones count as
/// this much.
const MAX_RECORDED_NS: u64 = 1_000_000_000_000;

/// Periods and lags of the servo loop as fixed-size histograms (3 significant digits, 1 ns
/// to [`MAX_RECORDED_NS`]): recording a value is a counter increment, no allocation. The
/// pacing bench times its bare loop with the same statistics.
pub(crate) struct TickTiming {
    /// `|period - target|`, ns.
    jitter_ns: hdrhistogram::Histogram<u64>,
    /// Pose-to-force lag, ns.
    lag_ns: hdrhistogram::Histogram<u64>,
    /// Periods recorded.
    periods: u64,
    /// Periods longer than 1.5 targets.
    pub(crate) overruns: u64,
}

impl TickTiming {
    pub(crate) fn new() -> TickTiming {
        let h = || {
            let mut h = hdrhistogram::Histogram::new_with_bounds(1, MAX_RECORDED_NS, 3)
                .expect("valid histogram bounds");
            h.auto(false);
            h
        };
        TickTiming {
            jitter_ns: h(),
            lag_ns: h(),
            periods: 0,
            overruns: 0,
        }
    }

    /// One period of `period_s` s against the target `target_s` s.
    pub(crate) fn period(&mut self, period_s: f64, target_s: f64) {
        self.periods += 1;
        self.overruns += (period_s > 1.5 * target_s) as u64;
        self.jitter_ns
            .saturating_record(to_ns((period_s - target_s).abs()));
    }

    /// One pose-to-force lag, s.
    fn lag(&mut self, lag_s: f64) {
        self.lag_ns.saturating_record(to_ns(lag_s));
    }

    /// Period jitter `|period - target|`: median, 99th percentile and largest, us.
    pub(crate) fn jitter_us(&self) -> (f64, f64, f64) {
        let (p50, p99, max) = percentiles_ns(&self.jitter_ns);
        (p50 * 1e-3, p99 * 1e-3, max * 1e-3)
    }

    fn memory_bytes(&self) -> usize {
        (self.jitter_ns.distinct_values() + self.lag_ns.distinct_values()) * 8
    }
}

/// Seconds to whole nanoseconds, clamped to `[0, MAX_RECORDED_NS]` (NaN counts as 0).
fn to_ns(s: f64) -> u64 {
    let ns = s * 1e9;
    if ns.is_nan() || ns <= 0.0 {
        0
    } else {
        (ns as u64).min(MAX_RECORDED_NS)
    }
}

/// Median, 99th percentile and maximum of `h`, ns (zeros when empty).
fn percentiles_ns(h: &hdrhistogram::Histogram<u64>) -> (f64, f64, f64) {
    if h.is_empty() {
        return (0.0, 0.0, 0.0);
    }
    (
        h.value_at_quantile(0.5) as f64,
        h.value_at_quantile(0.99) as f64,
        h.max() as f64,
    )
}
