//! The haptic servo loop: the scripted device against the offline run, the OpenHaptics
//! binding against a fake libHD built here, the safety chain, and a servo loop that keeps
//! its rate while the physics is slow. These tests run real-time sessions one at a time.

mod common;

use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};

use glam::{DQuat, DVec3};
use rheotouch::haptics::servo::{ForceMsg, PoseMsg, ServoCore};
use rheotouch::haptics::{
    DeviceMap, DeviceSpecs, DeviceState, HapticDevice, HapticSetup, OpenHapticsDevice,
    ScriptedDevice, ServoSettings, SimClock, run_session, run_session_simulated,
};
use rheotouch::{CpuStepper, Error, Model, Sample, Scene, Stepper};

/// Real-time sessions must not compete with each other for the two cores.
static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn scripted_for(scene: &Scene, setup: &HapticSetup) -> ScriptedDevice {
    ScriptedDevice::replaying_tool(scene, setup, DeviceSpecs::phantom_touch())
}

fn cpu(scene: &Scene) -> Box<dyn Stepper> {
    Box::new(CpuStepper::new(Model::from_scene(scene).unwrap()))
}

#[test]
fn scripted_session_reproduces_the_offline_run() {
    let _g = serial();
    let mut scene = common::default_scene_until(1.3);
    scene.haptic = Some(rheotouch::scene::HapticSpec {
        tool: Some("plate_left".into()),
        max_lag: Some(2.0),
        ..Default::default()
    });
    let setup = HapticSetup::new(&scene, &DeviceSpecs::phantom_touch()).unwrap();
    let device = scripted_for(&scene, &setup);
    let received = device.received();
    // On a simulated clock: every sample of the 1.3 s is simulated whatever the machine's
    // load (on the wall clock a loaded machine's physics falls behind and fewer are).
    let report = run_session_simulated(
        cpu(&scene),
        Box::new(device),
        &setup,
        1.3,
        Arc::new(SimClock::new()),
    )
    .unwrap();
    assert_eq!(report.stats.fault, None);
    let mut offline = common::stepper(&scene);
    let (reference, _) = rheotouch::run::record_samples(&scene, &mut offline).unwrap();
    let by_step: std::collections::HashMap<u64, &Sample> =
        reference.iter().map(|s| (s.step, s)).collect();
    let peak = reference
        .iter()
        .map(|s| s.tool_force_n[0][0].abs())
        .fold(0.0, f64::max);
    let (mut worst, mut compared) = (0.0f64, 0);
    for s in &report.physics {
        // The pose changes direction at the keyframe t = 1 s: the first millisecond after
        // it the extrapolated pose overshoots until the next pose arrives.
        if (s.time_s - 1.0).abs() < 0.01 || s.time_s < 0.01 {
            continue;
        }
        if let Some(r) = by_step.get(&s.step) {
            worst = worst.max((s.tool_force_n[0][0] - r.tool_force_n[0][0]).abs());
            compared += 1;
        }
    }
    eprintln!(
        "scripted vs offline: {compared} samples, worst {worst:.2e} N of peak {peak:.3} N; {:?}",
        report.stats
    );
    // Every 1 ms sample of the 1.3 s but the 20 ms left out above (at t < 0.01 s and
    // within 0.01 s of the corner at 1 s): 1301 - 10 - 20 = 1271, give or take the window
    // edges.
    assert!(compared >= 1265, "only {compared} samples compared");
    // Tolerance: the plate's pose reaches the physics once per servo tick and moves on
    // along its velocity, so between keyframe corners it is exact up to the f64 rounding
    // of a few ms of extrapolation; 1e-3 of the peak bounds that with a wide margin.
    assert!(worst < 1e-3 * peak, "worst {worst} N against peak {peak} N");
    // The device received finite forces within its limit, ramped in from zero.
    let got = received.lock().unwrap();
    // A force per servo tick (1301 from 0 to 1.3 s), and the zero ones of the session's
    // end.
    assert_eq!(report.ticks.len(), 1301);
    assert!(got.len() >= report.ticks.len(), "{}", got.len());
    assert!(
        got.iter().all(|(_, f)| f.iter().all(|c| c.is_finite())
            && DVec3::from_array(*f).length() <= 3.3 + 1e-12)
    );
    assert!(DVec3::from_array(got[0].1).length() < 0.1);
}

fn settings() -> ServoSettings {
    ServoSettings::direct(1000.0, 3.3, 1000.0, 0.0, 0.1, 1000.0)
}

fn core() -> (
    ServoCore,
    std::sync::mpsc::Receiver<PoseMsg>,
    triple_buffer::Input<ForceMsg>,
) {
    let (pi, po) = std::sync::mpsc::sync_channel(64);
    let (fi, fo) = triple_buffer::triple_buffer(&ForceMsg::default());
    let map = DeviceMap {
        scale: 1.0,
        offset_m: DVec3::ZERO,
        rotation: DQuat::IDENTITY,
        base_orientation: DQuat::IDENTITY,
    };
    let c = ServoCore::new(
        settings(),
        map,
        pi,
        fo,
        Arc::new(AtomicBool::new(false)),
        true,
    );
    (c, po, fi)
}

fn reading(t: f64) -> rheotouch::Result<DeviceState> {
    Ok(DeviceState {
        time_s: t,
        ..Default::default()
    })
}

fn force_msg(seq: u64, f: [f64; 3]) -> ForceMsg {
    ForceMsg {
        seq,
        pose: PoseMsg {
            seq: 1,
            ..Default::default()
        },
        force_n: f,
        ..Default::default()
    }
}

#[test]
fn safety_clamps_limits_and_faults_to_zero() {
    // Over the limit: clamped to 3.3 N, reached at most 1 N per tick.
    let (mut c, _po, mut fi) = core();
    fi.write(force_msg(1, [10.0, 0.0, 0.0]));
    let mut last = [0.0; 3];
    for k in 0..10 {
        let (f, go) = c.tick(reading(0.001 * k as f64));
        let f = f.force_n;
        assert!(go);
        let d = DVec3::from_array(f) - DVec3::from_array(last);
        assert!(d.length() <= 1.0 + 1e-12 && DVec3::from_array(f).length() <= 3.3 + 1e-12);
        last = f;
    }
    assert!((last[0] - 3.3).abs() < 1e-12);
    assert!(c.stats().clamp_events > 0 && c.stats().rate_limit_events > 0);

    // A NaN from the physics: zero at once, and the loop stops.
    fi.write(force_msg(2, [f64::NAN, 0.0, 0.0]));
    let (f, go) = c.tick(reading(0.02));
    let f = f.force_n;
    assert_eq!(f, [0.0; 3]);
    assert!(!go);
    assert!(c.stats().fault.unwrap().contains("non-finite"));

    // A physics fault (divergence).
    let (mut c, _po, mut fi) = core();
    fi.write(force_msg(1, [1.0, 0.0, 0.0]));
    c.tick(reading(0.0));
    fi.write(ForceMsg {
        seq: 2,
        fault: Some("simulation diverged".into()),
        ..Default::default()
    });
    let (f, go) = c.tick(reading(0.001));
    let f = f.force_n;
    assert_eq!((f, go), ([0.0; 3], false));
    assert!(c.stats().fault.unwrap().contains("diverged"));

    // A device error.
    let (mut c, _po, mut fi) = core();
    fi.write(force_msg(1, [1.0, 0.0, 0.0]));
    let (f, go) = c.tick(Err(Error::Device("cable unplugged".into())));
    let f = f.force_n;
    assert_eq!((f, go), ([0.0; 3], false));
    assert!(c.stats().fault.unwrap().contains("cable unplugged"));

    // Physics too far behind real time.
    let (mut c, _po, mut fi) = core();
    fi.write(ForceMsg {
        sim_time_s: 0.0,
        ..force_msg(1, [1.0, 0.0, 0.0])
    });
    let (f, go) = c.tick(reading(0.5));
    let f = f.force_n;
    assert_eq!((f, go), ([0.0; 3], false));
    assert!(c.stats().fault.unwrap().contains("behind real time"));

    // Physics stalled: no new force for more than max_lag.
    let (mut c, _po, mut fi) = core();
    fi.write(force_msg(1, [1.0, 0.0, 0.0]));
    c.tick(reading(0.0));
    let (f, _) = c.tick(reading(0.05));
    let f = f.force_n;
    assert!(f[0] > 0.0);
    let (f, go) = c.tick(reading(0.2));
    let f = f.force_n;
    assert_eq!((f, go), ([0.0; 3], false));
    assert!(c.stats().fault.unwrap().contains("fell behind"));
}

#[test]
fn ramp_in_and_the_local_model() {
    let (pi, _po) = std::sync::mpsc::sync_channel(64);
    let (mut fi, fo) = triple_buffer::triple_buffer(&ForceMsg::default());
    let map = DeviceMap {
        scale: 1.0,
        offset_m: DVec3::ZERO,
        rotation: DQuat::IDENTITY,
        base_orientation: DQuat::IDENTITY,
    };
    let mut s = settings();
    s.ramp_in_s = 0.1;
    s.max_force_rate_n_per_s = 1e9;
    s.max_lag_s = 10.0;
    let mut c = ServoCore::new(s, map, pi, fo, Arc::new(AtomicBool::new(false)), false);
    // Two physics updates 1 mm apart, 0.5 N apart: a 500 N/m contact pushing +x.
    let msg = |seq, x: f64, f: f64| ForceMsg {
        seq,
        pose: PoseMsg {
            seq,
            position_m: [x, 0.0, 0.0],
            ..Default::default()
        },
        force_n: [f, 0.0, 0.0],
        ..Default::default()
    };
    let at = |t: f64, x: f64| {
        Ok(DeviceState {
            time_s: t,
            position_m: [x, 0.0, 0.0],
            ..Default::default()
        })
    };
    fi.write(msg(1, 0.0, 1.0));
    let (f, _) = c.tick(at(0.05, 0.0));
    let f = f.force_n;
    assert!((f[0] - 0.5).abs() < 1e-12, "half ramped: {f:?}");
    fi.write(msg(2, -0.001, 1.5));
    c.tick(at(0.2, -0.001));
    // Between updates the stylus goes 1 mm deeper: the local model adds k * 1 mm.
    let (f, _) = c.tick(at(0.201, -0.002));
    let f = f.force_n;
    assert!(f[0] > 1.5 && f[0] < 1.5 + 0.5 + 1e-9, "{f:?}");
}

#[test]
fn a_diverging_simulation_sends_zero_never_the_bad_value() {
    let _g = serial();
    let mut scene = common::default_scene_until(1.0);
    // Far over the critical step: diverges within a fraction of a second.
    scene.simulation.dt = 5e-3;
    scene.output.every = Some(5e-3);
    scene.material.c1 = Some(0.0);
    scene.haptic = Some(rheotouch::scene::HapticSpec {
        ramp_in: Some(1e-3),
        max_force_rate: Some(1e6),
        ..Default::default()
    });
    let setup = HapticSetup::new(&scene, &DeviceSpecs::phantom_touch()).unwrap();
    let device = scripted_for(&scene, &setup);
    let received = device.received();
    let report = run_session(
        cpu(&scene),
        Box::new(device),
        &setup,
        Some(1.0),
        Arc::new(AtomicBool::new(false)),
        false,
    )
    .unwrap();
    let fault = report.stats.fault.clone().unwrap_or_default();
    assert!(fault.contains("diverged"), "{:?}", report.stats);
    let got = received.lock().unwrap();
    assert!(
        got.iter().all(|(_, f)| f.iter().all(|c| c.is_finite())
            && DVec3::from_array(*f).length() <= 3.3 + 1e-12)
    );
    assert_eq!(got.last().unwrap().1, [0.0; 3]);
}

/// Builds the fake libHD under a name of its own (each copy has its own state).

#[test]
fn openhaptics_binding_against_a_fake_libhd() {
    let _g = serial();
    // A missing library: a clear message, no force.
    let mut d = OpenHapticsDevice::new(Some("/nonexistent/libHD.so".into()));
    let e = d.open().unwrap_err().to_string();
    assert!(e.contains("cannot load the OpenHaptics library"), "{e}");

    let dir = std::env::temp_dir().join(format!("rheotouch-fakehd-{}", std::process::id()));
    // SAFETY (env): these tests run one at a time (SERIAL), and the fake reads its
    // variables when it is called.
    let log = dir.join("calls.log");
    let lib = common::fake_libhd("ok");
    unsafe {
        std::env::set_var("FAKE_HD_LOG", dir.join("calls-specs.log"));
        std::env::remove_var("FAKE_HD_FAIL");
    }
    let mut scene = common::default_scene_until(1.0);
    // The binding, not the speed: the debug build's physics on the default lattice runs
    // near real time beside the fake's scheduler thread (6300-7600 of 10 000 steps/s
    // measured), so the lag limit is wide.
    scene.haptic = Some(rheotouch::scene::HapticSpec {
        tool: Some("plate_left".into()),
        ramp_in: Some(0.05),
        max_lag: Some(30.0),
        ..Default::default()
    });
    // The specifications, read at open (from a copy of its own, whose log goes elsewhere).
    let mut probe = OpenHapticsDevice::new(Some(common::fake_libhd("specs").display().to_string()));
    probe.open().unwrap();
    let specs = probe.specs();
    probe.close().unwrap();
    let dev = OpenHapticsDevice::new(Some(lib.display().to_string()));
    assert_eq!(specs.max_force_n, 3.3);
    assert!((specs.max_stiffness_n_per_m - 1260.0).abs() < 1e-9);
    assert!((specs.workspace_m[1][0] - 0.08).abs() < 1e-12);
    let setup = HapticSetup::new(&scene, &specs).unwrap();
    unsafe { std::env::set_var("FAKE_HD_LOG", &log) };
    let report = run_session(
        cpu(&scene),
        Box::new(dev),
        &setup,
        Some(0.5),
        Arc::new(AtomicBool::new(false)),
        true,
    )
    .unwrap();
    assert_eq!(report.stats.fault, None, "{:?}", report.stats);
    let text = std::fs::read_to_string(&log).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let order: Vec<&str> = lines
        .iter()
        .map(|l| l.split(' ').next().unwrap())
        .filter(|w| *w != "force")
        .collect();
    // Initialised, force output enabled, scheduled at the top priority, started; stopped,
    // unscheduled and disabled in that order.
    assert_eq!(
        order,
        [
            "init",
            "enable",
            "schedule",
            "start",
            "stop",
            "unschedule",
            "disable"
        ],
        "{text}"
    );
    assert!(lines.contains(&"enable 16384") && lines.contains(&"schedule 65535"));
    // The forces the loop computed are the ones libHD received, in order.
    let sent: Vec<[f64; 3]> = lines
        .iter()
        .filter_map(|l| l.strip_prefix("force "))
        .map(|l| {
            let v: Vec<f64> = l.split(' ').map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    let computed: Vec<[f64; 3]> = report.ticks.iter().map(|t| t.force_n).collect();
    assert!(sent.len() >= computed.len() && computed.len() > 300);
    assert_eq!(&sent[..computed.len()], &computed[..]);
    assert_eq!(sent.last().unwrap(), &[0.0; 3]);
    assert!(sent.iter().any(|f| f[0] < -0.1), "the plate was never felt");
    // Millimetres became metres: the fake stylus moves at 20 mm/s along x.
    let (a, b) = (report.ticks[50], report.ticks[300]);
    let speed = (b.device_position_m[0] - a.device_position_m[0]) / (b.time_s - a.time_s);
    assert!((speed - 0.02).abs() < 2e-3, "{speed} m/s");
    // A 3-DoF device (the fake's default) reports no torque output and is sent none.
    assert_eq!(specs.max_torque_n_m, 0.0);
    assert!(!lines.iter().any(|l| l.starts_with("torque")), "{text}");

    // An HD error at initialisation: a clear message, nothing scheduled.
    let lib = common::fake_libhd("init");
    unsafe { std::env::set_var("FAKE_HD_FAIL", "init") };
    let mut dev = OpenHapticsDevice::new(Some(lib.display().to_string()));
    let e = dev.open().unwrap_err().to_string();
    assert!(
        e.contains("OpenHaptics error 0x0201") && e.contains("hdInitDevice"),
        "{e}"
    );

    // An HD error while running: the session ends with it and the last force is zero.
    let lib = common::fake_libhd("frame");
    let log2 = dir.join("calls-frame.log");
    unsafe {
        std::env::set_var("FAKE_HD_FAIL", "frame");
        std::env::set_var("FAKE_HD_LOG", &log2);
    }
    let dev = OpenHapticsDevice::new(Some(lib.display().to_string()));
    let r = run_session(
        cpu(&scene),
        Box::new(dev),
        &setup,
        Some(1.0),
        Arc::new(AtomicBool::new(false)),
        false,
    );
    unsafe { std::env::remove_var("FAKE_HD_FAIL") };
    let e = r.unwrap_err().to_string();
    assert!(e.contains("OpenHaptics error 0x0304"), "{e}");
    let text = std::fs::read_to_string(&log2).unwrap();
    let last_force = text
        .lines()
        .rev()
        .find(|l| l.starts_with("force "))
        .unwrap();
    assert_eq!(last_force, "force 0 0 0");
}

#[test]
fn the_mouse_device_drives_the_tool_through_the_servo_loop_like_the_offline_run() {
    use rheotouch::haptics::MouseDevice;
    let _g = serial();
    let duration = 1.2;
    let mut scene = common::default_scene_until(duration);
    scene.haptic = Some(rheotouch::scene::HapticSpec {
        tool: Some("plate_left".into()),
        max_lag: Some(2.0),
        ..Default::default()
    });
    let specs = MouseDevice::specs_default();
    let setup = HapticSetup::new(&scene, &specs).unwrap();
    let path = Model::from_scene(&scene).unwrap().plates[0].track.clone();
    let (device, handle) = MouseDevice::new(setup.map, DVec3::from_array(path.at(0.0)));
    // Simulated input on a simulated clock: a drag event every 16 ms (a 60 Hz display)
    // moving the target along the plate's keyframed press, in jumps as a mouse does. The
    // servo loop advances the clock a period per tick and waits for the physics each
    // time, so the result does not depend on the machine's load.
    let max_jump = Arc::new(std::sync::Mutex::new(0.0f64));
    let clock = {
        let (handle, max_jump, path) = (handle.clone(), max_jump.clone(), path.clone());
        let mut next_event = 0.0;
        Arc::new(SimClock::with_hook(Box::new(move |t| {
            if t + 1e-12 >= next_event {
                next_event += 0.016;
                let jump = DVec3::from_array(path.at(t)) - handle.scene_target();
                let mut m = max_jump.lock().unwrap();
                *m = m.max(jump.length());
                handle.move_scene(jump);
            }
        })))
    };
    let report =
        run_session_simulated(cpu(&scene), Box::new(device), &setup, duration, clock).unwrap();
    let max_jump = *max_jump.lock().unwrap();
    assert_eq!(report.stats.fault, None);
    // The offline run of the same motion: the stylus positions the servo loop read, as the
    // plate's keyframes.
    let mut offline_scene = scene.clone();
    let mut keys: Vec<[f64; 4]> = Vec::new();
    for t in &report.ticks {
        if keys.last().is_none_or(|k| t.time_s > k[0] + 1e-6) {
            let p = t.scene_position_m;
            keys.push([t.time_s, p[0], p[1], p[2]]);
        }
    }
    offline_scene.tools[0].keyframes = keys;
    offline_scene.validate().unwrap();
    let mut offline = common::stepper(&offline_scene);
    let (reference, _) = rheotouch::run::record_samples(&offline_scene, &mut offline).unwrap();
    let by_step: std::collections::HashMap<u64, &Sample> =
        reference.iter().map(|s| (s.step, s)).collect();
    let peak = reference
        .iter()
        .map(|s| s.tool_force_n[0][0].abs())
        .fold(0.0, f64::max);
    // Where the physics ran past the newest pose it had (the servo thread stalled, or its
    // pose came late: the OS did not run it), the session moved the tool on along the last
    // pose's velocity, by design; the offline run interpolates, knowing the poses that came
    // after. Those samples are not comparable, nor those right after while the surface
    // nodes' difference decays: the plate penalty on one node is a damped oscillator of
    // mass m and damping mu, whose envelope decays with time constant 2 m / mu; three of
    // those after the chunk.
    let model = Model::from_scene(&scene).unwrap();
    let chunk_s = scene.sample_interval_s();
    let settle_s = 3.0 * 2.0 * model.lattice.mass_kg[0] / model.plates[0].mu;
    let stalls: Vec<(f64, f64)> = report
        .extrapolated
        .iter()
        .map(|&(t, _)| (t, t + chunk_s + settle_s))
        .collect();
    let (mut worst, mut compared, mut excluded) = (0.0f64, 0, 0);
    for s in &report.physics {
        if s.time_s < 0.01 {
            continue;
        }
        if stalls.iter().any(|&(a, b)| s.time_s >= a && s.time_s <= b) {
            excluded += 1;
            continue;
        }
        if let Some(r) = by_step.get(&s.step) {
            let d = (s.tool_force_n[0][0] - r.tool_force_n[0][0]).abs();
            worst = worst.max(d);
            compared += 1;
        }
    }
    // Tolerance: the session's plate moves with the follower's exact velocity (interpolated
    // between readings), the offline one with the chord between readings; they differ by
    // up to the follower's acceleration times a reading's 1 ms, at most w^2 * (the largest
    // mouse jump) * 1 ms after a mouse event, which the plate penalty's mu = 1 N*s/m on
    // its 48 surface nodes turns into force; 1.5 times that, plus 1e-3 of the peak.
    let w = 1.0 / rheotouch::haptics::mouse::FOLLOW_TAU_S;
    let tolerance = 1.5 * 1.0 * 48.0 * w * w * max_jump * 1e-3 + 1e-3 * peak;
    eprintln!(
        "mouse vs offline: {compared} samples ({excluded} after {} extrapolated chunks left out), worst \
         {worst:.2e} N of peak {peak:.3} N (largest jump {:.3} mm, tolerance {tolerance:.3} N)",
        stalls.len(),
        max_jump * 1e3
    );
    assert!(peak > 1.0, "the mouse never pressed: peak {peak} N");
    assert!(compared > 500, "only {compared} samples compared");
    assert!(
        excluded * 4 < compared,
        "{excluded} samples in servo stalls against {compared} compared: the loop barely ran"
    );
    assert!(worst < tolerance, "worst {worst} N against peak {peak} N");
    // The force it "sent" is there to be shown: the object pushing the plate back (-x),
    // zero at the end of the session.
    let max_sent = report
        .ticks
        .iter()
        .map(|t| DVec3::from_array(t.force_n).length())
        .fold(0.0, f64::max);
    assert!(max_sent > 1.0, "{max_sent}");
    assert_eq!(handle.scene_force_n(), DVec3::ZERO);
}

#[test]
fn a_session_on_a_simulated_clock_gives_the_same_result_on_a_busy_machine() {
    // The servo loop's logic on a clock it is given: the same samples and ticks, bit for
    // bit, whether the machine is quiet or both cores are kept busy by other threads.
    let _g = serial();
    let mut scene = common::default_scene_until(0.4);
    scene.haptic = Some(rheotouch::scene::HapticSpec {
        tool: Some("plate_left".into()),
        max_lag: Some(2.0),
        ..Default::default()
    });
    let setup = HapticSetup::new(&scene, &DeviceSpecs::phantom_touch()).unwrap();
    let session = || {
        let device = scripted_for(&scene, &setup);
        run_session_simulated(
            cpu(&scene),
            Box::new(device),
            &setup,
            0.4,
            Arc::new(SimClock::new()),
        )
        .unwrap()
    };
    let quiet = session();
    let busy = Arc::new(AtomicBool::new(true));
    let load: Vec<_> = (0..4)
        .map(|_| {
            let busy = busy.clone();
            std::thread::spawn(move || {
                let mut x = 0u64;
                while busy.load(std::sync::atomic::Ordering::Relaxed) {
                    x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
                }
                x
            })
        })
        .collect();
    let loaded = session();
    busy.store(false, std::sync::atomic::Ordering::Relaxed);
    for l in load {
        l.join().unwrap();
    }
    assert_eq!(quiet.stats.fault, None);
    assert_eq!(quiet.ticks.len(), 401, "a tick per ms, 0 to 0.4 s");
    assert_eq!(quiet.ticks.len(), loaded.ticks.len());
    for (a, b) in quiet.ticks.iter().zip(&loaded.ticks) {
        assert_eq!(a.time_s, b.time_s);
        assert_eq!(a.force_n, b.force_n, "at {} s", a.time_s);
    }
    assert_eq!(quiet.physics.len(), loaded.physics.len());
    for (a, b) in quiet.physics.iter().zip(&loaded.physics) {
        assert_eq!(a.tool_force_n, b.tool_force_n, "at {} s", a.time_s);
    }
    let peak = quiet
        .ticks
        .iter()
        .map(|t| DVec3::from_array(t.force_n).length())
        .fold(0.0, f64::max);
    assert!(peak > 0.5, "the plate pressed: {peak} N");
    assert_eq!(
        quiet.ticks.last().unwrap().force_n,
        [0.0; 3],
        "zero at the end"
    );
}
