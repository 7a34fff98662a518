//! A haptic session: the servo loop on its own thread (or the device's scheduler), the
//! physics on another, joined by two triple buffers, neither ever waiting on the other.
//!
//! The physics thread keeps simulated time equal to the device clock: it advances one
//! output sample's worth of steps at a time while it is behind, sleeps briefly while it is
//! ahead (or before the device's first pose), applies the device's pose at its simulated time (interpolated in the pose
//! history, extrapolated along the velocity past the newest pose, see [`pose_at`] and
//! [`crate::stepper::ToolState`]) and publishes each finished sample's force on the driven
//! tool with the newest pose it had seen (for the pose-to-force lag).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use glam::{DQuat, DVec3};

use super::clock::{Clock, RealClock, SimClock};
use super::device::HapticDevice;
use super::servo::{DeviceMap, ForceMsg, LoopStats, PoseMsg, ServoCore, ServoSettings, TickRecord};
use crate::error::{Error, Result};
use crate::keyframes::{quat_wxyz, wxyz};
use crate::scene::{PenaltyKind, Scene};
use crate::stepper::{LiveParams, Sample, Stepper, ToolState};

/// The scene's `[haptic]` settings resolved for a device.
#[derive(Debug, Clone, PartialEq)]
pub struct HapticSetup {
    /// Scene index of the driven tool.
    pub tool: usize,
    /// Device to scene mapping.
    pub map: DeviceMap,
    /// Servo settings.
    pub settings: ServoSettings,
    /// Whether the physics drops its backlog when it falls behind (`[haptic] on_lag =
    /// "slow"`, the default) rather than let the servo loop fault at `max_lag`.
    pub slow_down: bool,
}

impl HapticSetup {
    /// Resolves the scene's `[haptic]` table (or its defaults) against a device's specs.
    pub fn new(scene: &Scene, specs: &super::DeviceSpecs) -> Result<HapticSetup> {
        let h = scene.haptic.clone().unwrap_or_default();
        let tool = match &h.tool {
            Some(name) => scene.tools.iter().position(|t| &t.name == name),
            None => scene
                .tools
                .iter()
                .position(|t| t.penalty != PenaltyKind::Nodes)
                .or((!scene.tools.is_empty()).then_some(0)),
        }
        .ok_or_else(|| Error::invalid("haptic.tool", "the scene has no tool to drive"))?;
        let k = scene.tools[tool].keyframes[0];
        let q = h.rotation.unwrap_or([1.0, 0.0, 0.0, 0.0]);
        let base = scene.tools[tool]
            .orientation
            .as_ref()
            .and_then(|o| o.first())
            .map_or(DQuat::IDENTITY, |r| {
                super::mapping::quat([r[1], r[2], r[3], r[4]])
            });
        let map = DeviceMap {
            scale: h.scale.unwrap_or(1.0),
            offset_m: DVec3::from_array(h.offset.unwrap_or([k[1], k[2], k[3]])),
            rotation: quat_wxyz(q).normalize(),
            base_orientation: base,
        };
        let force_scale = h.force_scale.unwrap_or(1.0);
        let max_force = h
            .max_force
            .unwrap_or(specs.max_force_n)
            .min(specs.max_force_n);
        let rate_hz = h.rate.unwrap_or(1000.0);
        // The device renders stiffness k_dev = force_scale * k_scene * scale.
        let k_scene = specs.max_stiffness_n_per_m / (force_scale * map.scale);
        let coupling = match h.coupling {
            Some(crate::scene::CouplingKind::Virtual) => Some(
                super::coupling::CouplingParams::for_device(k_scene, rate_hz, h.tool_mass),
            ),
            _ => None,
        };
        // Buttons 1 and 2 by default, unless one of them is given to the other role.
        let clutch = h
            .clutch_button
            .unwrap_or(if h.pause_button == Some(1) { 2 } else { 1 });
        let pause = h
            .pause_button
            .unwrap_or(if h.clutch_button == Some(2) { 1 } else { 2 });
        let mask = |b: u32| if b == 0 { 0 } else { 1u32 << (b - 1) };
        let settings = ServoSettings {
            rate_hz,
            force_scale,
            max_force_n: max_force,
            max_force_rate_n_per_s: h.max_force_rate.unwrap_or(1000.0),
            ramp_in_s: h.ramp_in.unwrap_or(0.5),
            max_lag_s: h.max_lag.unwrap_or(0.1),
            max_local_stiffness_n_per_m: k_scene,
            max_torque_n_m: h
                .max_torque
                .unwrap_or(specs.max_torque_n_m)
                .min(specs.max_torque_n_m),
            coupling,
            passivity_control: h.passivity_control.unwrap_or(true),
            clutch_buttons: if clutch == pause { 0 } else { mask(clutch) },
            pause_buttons: mask(pause),
        };
        Ok(HapticSetup {
            tool,
            map,
            settings,
            slow_down: h.on_lag != Some(crate::scene::LagPolicy::Stop),
        })
    }
}

/// Poses in flight from the servo loop to the physics at most (4 s at 1 kHz).
const POSE_QUEUE: usize = 4096;
/// Pose history the physics keeps, s.
const POSE_HISTORY_S: f64 = 1.0;

/// The pose at simulated time `t` (s) from a time-ordered history: interpolated between
/// the two poses around `t`, extrapolated along the newest one's velocity past it (at most
/// [`ToolState::MAX_EXTRAPOLATION_S`]), the oldest before it.
pub fn pose_at(history: &VecDeque<PoseMsg>, t: f64) -> Option<ToolState> {
    let newest = history.back()?;
    let state = |p: &PoseMsg| ToolState {
        position_m: p.position_m,
        velocity_m_s: p.velocity_m_s,
        time_s: p.time_s,
        orientation: p.orientation,
        angular_velocity_rad_s: p.angular_velocity_rad_s,
    };
    if t >= newest.time_s {
        return Some(state(newest));
    }
    let j = history.partition_point(|p| p.time_s <= t);
    if j == 0 {
        let mut s = state(&history[0]);
        s.time_s = t;
        return Some(s);
    }
    let (a, b) = (&history[j - 1], &history[j]);
    let w = (t - a.time_s) / (b.time_s - a.time_s).max(1e-12);
    let lerp = |x: [f64; 3], y: [f64; 3]| std::array::from_fn(|k| x[k] + w * (y[k] - x[k]));
    let orientation = match (a.orientation, b.orientation) {
        (Some(qa), Some(qb)) => Some(wxyz(quat_wxyz(qa).slerp(quat_wxyz(qb), w))),
        (qa, qb) => qb.or(qa),
    };
    Some(ToolState {
        position_m: lerp(a.position_m, b.position_m),
        velocity_m_s: lerp(a.velocity_m_s, b.velocity_m_s),
        time_s: t,
        orientation,
        angular_velocity_rad_s: lerp(a.angular_velocity_rad_s, b.angular_velocity_rad_s),
    })
}

/// What a running session shares with a viewer: live parameter changes in, the newest
/// sample, the force record, the driven tool's position, rates and (for the CPU backend)
/// node displacements out. The physics thread only ever try-locks or briefly locks these.
#[derive(Debug, Default)]
pub struct SessionControl {
    /// Parameters to apply before the next physics chunk.
    pub params: Mutex<Option<LiveParams>>,
    /// The last refusal of a parameter change.
    pub params_error: Mutex<Option<String>>,
    /// The newest physics sample.
    pub latest: Mutex<Option<Sample>>,
    /// Per physics sample: its time (s) and every tool's force (N).
    pub record: Mutex<Vec<(f64, Vec<[f64; 3]>)>>,
    /// When set, node displacements (m) are copied into `displacements` every 10 ms of
    /// simulated time (a CPU-backend viewer's upload).
    pub want_displacements: AtomicBool,
    /// The newest copy of the node displacements, m, and its simulated time, s.
    pub displacements: Mutex<(f64, Vec<[f64; 3]>)>,
    /// The driven tool's position in the scene at the newest chunk, m.
    pub tool_position: Mutex<Option<[f64; 3]>>,
    /// Servo ticks so far.
    pub ticks: AtomicU64,
    /// Physics samples so far.
    pub samples: AtomicU64,
    /// The newest pose-to-force lag seen by the physics thread, s (as f64 bits).
    pub lag_bits: AtomicU64,
    /// Device time the physics skipped to keep up, s, over every session that shared this
    /// control (as f64 bits; see [`HapticSetup::slow_down`]).
    pub skipped_bits: AtomicU64,
}

impl SessionControl {
    /// The newest pose-to-force lag, s.
    pub fn lag_s(&self) -> f64 {
        f64::from_bits(self.lag_bits.load(Ordering::Relaxed))
    }

    /// Device time the physics skipped so far, s.
    pub fn skipped_s(&self) -> f64 {
        f64::from_bits(self.skipped_bits.load(Ordering::Relaxed))
    }
}

/// What a session produced.
#[derive(Debug, Clone)]
pub struct SessionReport {
    /// Loop statistics.
    pub stats: LoopStats,
    /// Per servo tick (when recording).
    pub ticks: Vec<TickRecord>,
    /// Every physics sample, in order (when recording).
    pub physics: Vec<Sample>,
    /// The physics chunks that ran more than one servo period past the newest pose they
    /// had (the servo loop stalled or its pose came late), as `(stepper time at the
    /// chunk's start, s; how far past, s)` (when recording). There the tool moved on along
    /// the last pose's velocity, as the module docs say.
    pub extrapolated: Vec<(f64, f64)>,
    /// Device time the physics skipped to keep up, s (0 when it kept real time; see
    /// [`HapticSetup::slow_down`]).
    pub skipped_s: f64,
}

/// Runs a session until `stop` is set, `duration_s` of device time has passed or a fault
/// stops it. The force is zero when it ends. With `record`, every servo tick and physics
/// sample is kept for the report (memory grows with the session's length).
pub fn run_session(
    stepper: Box<dyn Stepper>,
    device: Box<dyn HapticDevice>,
    setup: &HapticSetup,
    duration_s: Option<f64>,
    stop: Arc<AtomicBool>,
    record: bool,
) -> Result<SessionReport> {
    run_session_with(stepper, device, setup, duration_s, stop, record, None).map(|(r, _)| r)
}

/// [`run_session`] sharing its state with a viewer through `control`, and handing the
/// stepper back when it ends (a viewer pauses by ending a session and resumes with a new
/// one from the same state: the stepper's time goes on from where it was).
#[allow(clippy::too_many_arguments)]
pub fn run_session_with(
    stepper: Box<dyn Stepper>,
    device: Box<dyn HapticDevice>,
    setup: &HapticSetup,
    duration_s: Option<f64>,
    stop: Arc<AtomicBool>,
    record: bool,
    control: Option<Arc<SessionControl>>,
) -> Result<(SessionReport, Box<dyn Stepper>)> {
    session(
        stepper, device, setup, duration_s, stop, record, control, None,
    )
}

/// [`run_session`] on a simulated clock (recording): the servo loop advances `clock` one
/// period per tick and each tick waits for the physics to catch up, so the result does
/// not depend on the machine's load. The device reads its time from the clock.
pub fn run_session_simulated(
    stepper: Box<dyn Stepper>,
    device: Box<dyn HapticDevice>,
    setup: &HapticSetup,
    duration_s: f64,
    clock: Arc<SimClock>,
) -> Result<SessionReport> {
    session(
        stepper,
        device,
        setup,
        Some(duration_s),
        Arc::new(AtomicBool::new(false)),
        true,
        None,
        Some(clock),
    )
    .map(|(r, _)| r)
}

#[allow(clippy::too_many_arguments)]
fn session(
    mut stepper: Box<dyn Stepper>,
    mut device: Box<dyn HapticDevice>,
    setup: &HapticSetup,
    duration_s: Option<f64>,
    stop: Arc<AtomicBool>,
    record: bool,
    control: Option<Arc<SessionControl>>,
    sim: Option<Arc<SimClock>>,
) -> Result<(SessionReport, Box<dyn Stepper>)> {
    let tool = setup.tool;
    if tool >= stepper.model().tool_count() {
        return Err(Error::invalid("haptic.tool", "no such tool in the model"));
    }
    let (pose_in, pose_out) = std::sync::mpsc::sync_channel::<PoseMsg>(POSE_QUEUE);
    let (force_in, force_out) = triple_buffer::triple_buffer(&ForceMsg::default());
    device.open()?;
    let clock: Arc<dyn Clock> = match &sim {
        Some(c) => c.clone(),
        None => Arc::new(RealClock::start()),
    };
    if sim.is_some() {
        device.use_clock(clock.clone());
    }
    let rate = setup.settings.rate_hz;
    let servo_stop = Arc::new(AtomicBool::new(false));
    let physics_stop = Arc::new(AtomicBool::new(false));
    let mut core = ServoCore::new(
        setup.settings,
        setup.map,
        pose_in,
        force_out,
        servo_stop.clone(),
        record,
    );
    let steps_per_sample = stepper.model().steps_per_sample;
    let h = stepper.step_s();
    let pstop = physics_stop.clone();
    let pcontrol = control.clone();
    let pclock = clock.clone();
    // Dropping the backlog at half the servo's limit keeps the servo's check for a
    // physics that stalls outright (no new force at all) as it is.
    let catch_up_s = setup
        .slow_down
        .then_some(0.5 * setup.settings.max_lag_s)
        .filter(|_| sim.is_none());
    let physics = std::thread::Builder::new()
        .name("rheotouch physics".into())
        .spawn(move || {
            let samples = physics_loop(
                stepper.as_mut(),
                tool,
                pose_out,
                record,
                force_in,
                pclock.as_ref(),
                steps_per_sample,
                h,
                1.0 / rate,
                &pstop,
                pcontrol.as_deref(),
                catch_up_s,
            );
            pclock.close();
            (samples, stepper)
        })
        .map_err(|e| Error::Device(format!("cannot start the physics thread: {e}")))?;
    let sstop = servo_stop.clone();
    let ssim = sim.clone();
    let servo = std::thread::Builder::new()
        .name("rheotouch servo".into())
        .spawn(move || {
            let mut tick = |r| {
                let out = core.tick(r);
                if let Some(c) = &control {
                    c.ticks.fetch_add(1, Ordering::Relaxed);
                }
                out
            };
            let served = match &ssim {
                None => device.serve(rate, &mut tick),
                Some(c) => lockstep(device.as_mut(), c, rate, duration_s, &sstop, &mut tick),
            };
            let closed = device.close();
            (core, served.and(closed))
        })
        .map_err(|e| Error::Device(format!("cannot start the servo thread: {e}")))?;
    // Wait for the end: duration, an outside stop, or the servo loop ending by itself.
    loop {
        if servo.is_finished() {
            break;
        }
        let t = clock.now_s();
        // On a simulated clock the servo loop ends itself at the duration.
        if stop.load(Ordering::Relaxed) || (sim.is_none() && duration_s.is_some_and(|d| t >= d)) {
            servo_stop.store(true, Ordering::Relaxed);
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let (core, served) = servo
        .join()
        .map_err(|_| Error::Device("the servo thread panicked".into()))?;
    physics_stop.store(true, Ordering::Relaxed);
    let ((physics, extrapolated, skipped_s), stepper) = physics
        .join()
        .map_err(|_| Error::Device("the physics thread panicked".into()))?;
    served?;
    Ok((
        SessionReport {
            stats: core.stats(),
            ticks: core.log,
            physics,
            extrapolated,
            skipped_s,
        },
        stepper,
    ))
}

/// The servo loop on a simulated clock: tick `n` at `n / rate_hz` s, the clock advanced
/// (and the physics caught up) before each; the last tick, at the duration, is told to
/// stop (zero force). As [`HapticDevice::serve`], a zero force is sent last.
fn lockstep(
    device: &mut dyn HapticDevice,
    clock: &SimClock,
    rate_hz: f64,
    duration_s: Option<f64>,
    stop: &AtomicBool,
    tick: &mut super::device::Tick<'_>,
) -> Result<()> {
    let period = 1.0 / rate_hz;
    for n in 0u64.. {
        let t = n as f64 * period;
        clock.advance_to(t);
        if duration_s.is_some_and(|d| t >= d - 0.5 * period) {
            stop.store(true, Ordering::Relaxed);
        }
        let (wrench, go_on) = tick(device.read());
        let sent = device.write_wrench(&wrench);
        if !go_on || sent.is_err() {
            let _ = device.write_wrench(&super::device::Wrench::ZERO);
            // No more advances: the physics must not wait for one.
            clock.close();
            return sent;
        }
    }
    Ok(())
}

/// Hands the servo loop a physics fault (it zeroes the force and latches it).
fn send_fault(forces: &mut triple_buffer::Input<ForceMsg>, seq: &mut u64, e: &crate::Error) {
    *seq += 1;
    forces.write(ForceMsg {
        seq: *seq,
        fault: Some(e.to_string()),
        ..ForceMsg::default()
    });
}

/// The physics side (module docs). Returns every sample it took and the chunks it
/// extrapolated (see [`SessionReport::extrapolated`]), when recording, and the device
/// time it skipped (s): with `catch_up_s`, whenever it is more than that behind real time
/// it moves its mapping from device to simulated time on, so that it is one chunk behind
/// and the tool takes the device's newest pose (simulated time then runs slower than real
/// time; the servo loop sees fresh forces).
#[allow(clippy::too_many_arguments)]
fn physics_loop(
    stepper: &mut dyn Stepper,
    tool: usize,
    poses: std::sync::mpsc::Receiver<PoseMsg>,
    record: bool,
    mut forces: triple_buffer::Input<ForceMsg>,
    clock: &dyn Clock,
    steps_per_sample: u64,
    h: f64,
    servo_period_s: f64,
    stop: &AtomicBool,
    control: Option<&SessionControl>,
    catch_up_s: Option<f64>,
) -> (Vec<Sample>, Vec<(f64, f64)>, f64) {
    let mut samples = Vec::new();
    let mut extrapolated = Vec::new();
    // Simulated time less device time: the stepper's time when the session started,
    // less the device time skipped since.
    let mut offset = stepper.time_s();
    let mut skipped_s = 0.0;
    let mut next_copy = offset;
    let mut in_flight: VecDeque<(u64, PoseMsg)> = VecDeque::new();
    let mut history: VecDeque<PoseMsg> = VecDeque::new();
    let mut seq = 0u64;
    let chunk_s = steps_per_sample as f64 * h;
    while !stop.load(Ordering::Relaxed) {
        while let Ok(p) = poses.try_recv() {
            history.push_back(p);
        }
        if let Some(c) = control
            && let Some(p) = c.params.lock().ok().and_then(|mut g| g.take())
            && let Err(e) = stepper.set_live_parameters(&p)
            && let Ok(mut slot) = c.params_error.lock()
        {
            *slot = Some(e.to_string());
        }
        while history.len() > 2
            && history.back().map_or(0.0, |b| b.time_s) - history[0].time_s > POSE_HISTORY_S
        {
            history.pop_front();
        }
        // Real time, but never more than the extrapolation limit past the newest pose:
        // if the servo loop stalls, the physics waits rather than invent the motion.
        let mut target = offset + clock.now_s();
        if let Some(p) = history.back() {
            target = target.min(offset + p.time_s + ToolState::MAX_EXTRAPOLATION_S);
        }
        let mut behind = target - stepper.time_s();
        if let Some(limit) = catch_up_s
            && !history.is_empty()
            && behind > limit.max(2.0 * chunk_s)
        {
            let skip = behind - chunk_s;
            offset -= skip;
            skipped_s += skip;
            behind = chunk_s;
            if let Some(c) = control {
                let total = c.skipped_s() + skip;
                c.skipped_bits.store(total.to_bits(), Ordering::Relaxed);
            }
        }
        if history.is_empty() || behind < chunk_s {
            // Ahead of the device, or before its first pose (the tool's motion is not
            // known yet): wait.
            let wait_s = if history.is_empty() {
                2e-4
            } else {
                (chunk_s - behind).min(2e-4)
            };
            clock.wait(wait_s);
        } else {
            // The device's pose at this chunk's simulated time, moving on along its
            // velocity through the chunk.
            let t = stepper.time_s();
            if record
                && let Some(p) = history.back()
                && t - offset + chunk_s > p.time_s + servo_period_s
            {
                extrapolated.push((t, t - offset + chunk_s - p.time_s));
            }
            let state = pose_at(&history, t - offset);
            if let Some(mut st) = state {
                st.time_s += offset;
                stepper.set_tool_state(tool, Some(st));
                if let Some(c) = control
                    && let Ok(mut g) = c.tool_position.lock()
                {
                    *g = Some(st.position_m);
                }
            }
            let used = history.back().copied().unwrap_or_default();
            in_flight.push_back((stepper.step_count(), used));
            if let Err(e) = stepper.advance_sampled(steps_per_sample) {
                send_fault(&mut forces, &mut seq, &e);
                break;
            }
        }
        let polled = match stepper.poll_samples() {
            Ok(v) => v,
            Err(e) => {
                send_fault(&mut forces, &mut seq, &e);
                break;
            }
        };
        for s in polled {
            while in_flight.len() > 1 && in_flight[0].0 < s.step {
                in_flight.pop_front();
            }
            let pose = in_flight.front().map(|p| p.1).unwrap_or_default();
            seq += 1;
            forces.write(ForceMsg {
                seq,
                pose,
                force_n: s.tool_force_n.get(tool).copied().unwrap_or([0.0; 3]),
                torque_n_m: s.tool_torque_n_m.get(tool).copied().unwrap_or([0.0; 3]),
                sim_time_s: s.time_s - offset,
                steps: stepper.step_count(),
                fault: None,
            });
            if let Some(c) = control {
                let lag = clock.now_s() - pose.time_s;
                c.lag_bits.store(lag.to_bits(), Ordering::Relaxed);
                c.samples.fetch_add(1, Ordering::Relaxed);
                if let Ok(mut r) = c.record.lock() {
                    r.push((s.time_s, s.tool_force_n.clone()));
                }
                if let Ok(mut l) = c.latest.lock() {
                    *l = Some(s.clone());
                }
            }
            if record {
                samples.push(s);
            }
        }
        if let Some(c) = control
            && c.want_displacements.load(Ordering::Relaxed)
            && stepper.time_s() >= next_copy
        {
            next_copy = stepper.time_s() + 0.01;
            match stepper.displacements_m() {
                Ok(disp) => {
                    if let Ok(mut d) = c.displacements.lock() {
                        *d = (stepper.time_s(), disp);
                    }
                }
                Err(e) => {
                    send_fault(&mut forces, &mut seq, &e);
                    break;
                }
            }
        }
    }
    let _ = stepper.finish();
    if record {
        samples.extend(stepper.poll_samples().unwrap_or_default());
    }
    (samples, extrapolated, skipped_s)
}
