//! The servo loop's body ([`ServoCore::tick`]), its mapping from device to scene, the local
//! contact model between physics updates, the safety chain and the loop statistics.
//!
//! Each tick: map the device pose into the scene and hand it to the physics (a bounded
//! channel, `try_send`: never blocks; the physics keeps the history and interpolates the
//! pose at its own simulated time); take the newest force the physics finished (a triple
//! buffer); render it through a local model (the physics force plus a contact stiffness,
//! estimated from successive physics updates, times the depth gained since the pose that
//! force was computed for), so the force is smooth at the servo rate even when physics
//! updates come slower; then the safety chain, always on: a non-finite force, a physics
//! fault (divergence), a device error or physics falling more than `max_lag` behind zero
//! the force and latch a fault; otherwise the force is ramped in over `ramp_in`, clamped
//! to `max_force` and limited in its rate of change.

use std::time::Instant;

use glam::{DQuat, DVec3};
use std::sync::mpsc::SyncSender;

use triple_buffer::Output;

use super::device::DeviceState;
use crate::error::Result;

/// Device frame to scene frame: `scene = offset + scale * rotation * device`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceMap {
    /// Scene metres per device metre.
    pub scale: f64,
    /// Scene position of the device origin, m.
    pub offset_m: DVec3,
    /// Device axes to scene axes.
    pub rotation: DQuat,
}

impl DeviceMap {
    /// A device position (m) in the scene, m.
    pub fn position(&self, p: [f64; 3]) -> DVec3 {
        self.offset_m + self.scale * (self.rotation * DVec3::from_array(p))
    }

    /// A device velocity (m/s) in the scene, m/s.
    pub fn velocity(&self, v: [f64; 3]) -> DVec3 {
        self.scale * (self.rotation * DVec3::from_array(v))
    }

    /// A scene position (m) in the device frame, m.
    pub fn to_device(&self, p: DVec3) -> DVec3 {
        self.rotation.inverse() * ((p - self.offset_m) / self.scale)
    }
}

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
    /// Tool position in the scene, m.
    pub scene_position_m: [f64; 3],
    /// Force sent to the device, N (device frame).
    pub force_n: [f64; 3],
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
    sent: DVec3,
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
            sent: DVec3::ZERO,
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

    /// One servo tick: see the module docs. Returns the force to send (N, device frame)
    /// and whether the loop goes on.
    pub fn tick(&mut self, reading: Result<DeviceState>) -> ([f64; 3], bool) {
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
                return ([0.0; 3], false);
            }
        };
        let pos = self.map.position(state.position_m);
        let vel = self.map.velocity(state.velocity_m_s);
        self.seq += 1;
        // A full channel (physics stalled) drops the pose; the stall is caught below.
        let _ = self.poses.try_send(PoseMsg {
            seq: self.seq,
            time_s: state.time_s,
            position_m: pos.to_array(),
            velocity_m_s: vel.to_array(),
        });
        let msg = self.forces.read().clone();
        if let Some(f) = &msg.fault {
            self.fault(format!("physics: {f}"));
        }
        let behind = state.time_s - msg.sim_time_s;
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
            self.last_force_at_s = state.time_s;
            self.updates += 1;
            self.steps = msg.steps;
            if msg.pose.seq > 0 {
                self.timing.lag(state.time_s - msg.pose.time_s);
            }
            self.update_stiffness(&msg);
            self.prev = self.current.replace(msg);
        } else {
            let waited = state.time_s - self.last_force_at_s;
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
        let mut force = self.render(pos);
        if !force.is_finite() {
            self.fault("a non-finite force was computed".into());
            force = DVec3::ZERO;
        }
        // A fault, or the last tick of the session: zero force.
        let out = if self.stats.fault.is_some() || !go_on {
            DVec3::ZERO
        } else {
            self.safe(force, state.time_s)
        };
        self.sent = out;
        if self.record {
            self.log.push(TickRecord {
                time_s: state.time_s,
                device_position_m: state.position_m,
                scene_position_m: pos.to_array(),
                force_n: out.to_array(),
            });
        }
        (out.to_array(), go_on && self.stats.fault.is_none())
    }

    /// The local model's force at scene position `pos` (device frame, scaled, N).
    fn render(&self, pos: DVec3) -> DVec3 {
        let Some(m) = &self.current else {
            return DVec3::ZERO;
        };
        let f = DVec3::from_array(m.force_n);
        let mag = f.length();
        if !f.is_finite() {
            return f;
        }
        if mag == 0.0 {
            return DVec3::ZERO;
        }
        let n = f / mag;
        let used = DVec3::from_array(m.pose.position_m);
        // Depth gained since the physics' pose: against the force direction.
        let deeper = -(pos - used).dot(n);
        let scene = (mag + self.k_local * deeper).max(0.0) * n;
        self.settings.force_scale * (self.map.rotation.inverse() * scene)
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

    /// Ramp-in, magnitude clamp and rate limit.
    fn safe(&mut self, force: DVec3, t_s: f64) -> DVec3 {
        let s = &self.settings;
        let ramp = if s.ramp_in_s > 0.0 {
            (t_s / s.ramp_in_s).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let mut f = force * ramp;
        if f.length() > s.max_force_n {
            f *= s.max_force_n / f.length();
            self.stats.clamp_events += 1;
        }
        let step = s.max_force_rate_n_per_s / s.rate_hz;
        let d = f - self.sent;
        if d.length() > step {
            f = self.sent + d * (step / d.length());
            self.stats.rate_limit_events += 1;
        }
        f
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
        if span > 0.0 {
            st.overruns_per_min = st.overruns as f64 * 60.0 / span;
        }
        let (p50, p99, max) = percentiles_ns(&self.timing.jitter_ns);
        (st.jitter_p50_us, st.jitter_p99_us, st.jitter_max_us) =
            (p50 * 1e-3, p99 * 1e-3, max * 1e-3);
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
/// to [`MAX_RECORDED_NS`]): recording a value is a counter increment, no allocation.
struct TickTiming {
    /// `|period - target|`, ns.
    jitter_ns: hdrhistogram::Histogram<u64>,
    /// Pose-to-force lag, ns.
    lag_ns: hdrhistogram::Histogram<u64>,
    /// Periods recorded.
    periods: u64,
    /// Periods longer than 1.5 targets.
    overruns: u64,
}

impl TickTiming {
    fn new() -> TickTiming {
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
    fn period(&mut self, period_s: f64, target_s: f64) {
        self.periods += 1;
        self.overruns += (period_s > 1.5 * target_s) as u64;
        self.jitter_ns
            .saturating_record(to_ns((period_s - target_s).abs()));
    }

    /// One pose-to-force lag, s.
    fn lag(&mut self, lag_s: f64) {
        self.lag_ns.saturating_record(to_ns(lag_s));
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
