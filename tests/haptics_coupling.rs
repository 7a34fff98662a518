//! The servo loop's coupling, buttons and orientation on a simulated clock:
//! virtual coupling keeps the device passive against a stiff object where direct
//! rendering does not; the clutch holds the tool and re-indexes the workspace; the pause
//! button toggles the force; the stylus turns a volume tool as its keyframes would; a
//! 6-DoF device (the fake libHD in its 6-DoF mode) gets the torque.

mod common;

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use glam::DVec3;
use rheotouch::haptics::{
    DeviceSpecs, HapticDevice, HapticSetup, OpenHapticsDevice, ScriptedDevice, SessionReport,
    SimClock, run_session, run_session_simulated,
};
use rheotouch::keyframes::Track;
use rheotouch::scene::{CouplingKind, HapticSpec};
use rheotouch::{CpuStepper, Model, Scene};

/// Every test of this binary holds it: one of them sets environment variables for the
/// fake libHD, which no other thread may read meanwhile (`std::env::set_var`'s safety).
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// A rigid block (every node fixed) under a point probe of `lambda` N/m and no damping,
/// 2 mm above the top face's centre, the servo's physics updated every 1 ms.
fn wall_scene(lambda: f64, coupling: CouplingKind) -> Scene {
    let side = common::SIDE;
    let tool = format!(
        "name = \"probe\"\nshape = {{ kind = \"point\" }}\n\
         keyframes = [[0.0, {h}, {h}, {z}]]\npenalty = \"distance\"\nlambda = {lambda}\nmu = 0.0\n",
        h = side / 2.0,
        z = side + 0.002,
    );
    let mut s = common::block_scene(&tool, true);
    s.output.every = Some(1e-3);
    s.simulation.duration = 10.0;
    s.haptic = Some(HapticSpec {
        tool: Some("probe".into()),
        coupling: Some(coupling),
        ramp_in: Some(0.0),
        max_lag: Some(10.0),
        ..Default::default()
    });
    s
}

fn session(scene: &Scene, device: ScriptedDevice, duration_s: f64) -> SessionReport {
    let setup = HapticSetup::new(scene, &HapticDevice::specs(&device)).unwrap();
    let stepper = Box::new(CpuStepper::new(Model::from_scene(scene).unwrap()));
    run_session_simulated(
        stepper,
        Box::new(device),
        &setup,
        duration_s,
        Arc::new(SimClock::new()),
    )
    .unwrap()
}

/// Work done on the hand by the forces sent (J): each tick's force held while the device
/// moves to the next tick's position, `sum F_k . (x_{k+1} - x_k)`.
fn energy_into_device(r: &SessionReport) -> f64 {
    r.ticks
        .windows(2)
        .map(|w| {
            let dx = DVec3::from_array(w[1].device_position_m)
                - DVec3::from_array(w[0].device_position_m);
            DVec3::from_array(w[0].force_n).dot(dx)
        })
        .sum()
}

/// Down 2.5 mm (0.5 mm into the face) and back up, `loops` times at `speed` (m/s), then
/// at rest: the track and the times each loop closes (s).
fn press_loops(loops: usize, speed: f64) -> (Track, Vec<f64>) {
    let half = 0.0025 / speed;
    let mut rows = vec![[0.0, 0.0, 0.0, 0.0]];
    let mut ends = Vec::new();
    let mut t = 0.0;
    for _ in 0..loops {
        rows.push([t + half, 0.0, 0.0, -0.0025]);
        rows.push([t + 2.0 * half, 0.0, 0.0, 0.0]);
        t += 2.0 * half;
        ends.push(t);
    }
    (Track::new(&rows), ends)
}

/// The largest force sent to the device, N.
fn peak_force_n(r: &SessionReport) -> f64 {
    r.ticks
        .iter()
        .map(|t| DVec3::from_array(t.force_n).length())
        .fold(0.0, f64::max)
}

/// The energy into the device (J) up to each of `times` (s).
fn energy_at(r: &SessionReport, times: &[f64]) -> Vec<f64> {
    times
        .iter()
        .map(|&t| {
            let upto: Vec<_> = r
                .ticks
                .iter()
                .filter(|k| k.time_s <= t + 1e-9)
                .copied()
                .collect();
            energy_into_device(&SessionReport {
                ticks: upto,
                ..r.clone()
            })
        })
        .collect()
}

#[test]
fn the_virtual_coupling_is_passive_where_direct_rendering_is_not() {
    let _g = serial();
    // The probe's penalty is four (and sixteen) times what the device renders stably
    // (1260 N/m), so the servo's local model is capped below it and the 1-2 ms old
    // physics force leads the rendered one out of the wall: direct rendering returns more
    // energy on the way out than it took on the way in. With the coupling the hand feels
    // at most the coupling's stiffness in series with the wall, and its damper takes out
    // what the lag puts in.
    for (lambda, speed) in [
        (5000.0, 0.05),
        (5000.0, 0.15),
        (20000.0, 0.05),
        (20000.0, 0.15),
    ] {
        let (track, ends) = press_loops(3, speed);
        let end = ends[2] + 0.05;
        let mut energies = Vec::new();
        for coupling in [CouplingKind::Direct, CouplingKind::Virtual] {
            let s = wall_scene(lambda, coupling);
            let r = session(
                &s,
                ScriptedDevice::new(track.clone(), DeviceSpecs::phantom_touch()),
                end,
            );
            assert_eq!(r.stats.fault, None);
            let peak = peak_force_n(&r);
            let w = energy_at(&r, &ends);
            eprintln!(
                "lambda {lambda} N/m, {speed} m/s, {coupling:?}: energy into the device after each \
                 loop {:?} J, peak force {peak:.3} N; passivity controller on {} ticks, took \
                 {:.3e} J",
                w.iter().map(|e| format!("{e:.3e}")).collect::<Vec<_>>(),
                r.stats.passivity_ticks,
                r.stats.passivity_dissipated_j
            );
            assert!(peak > 0.3, "{coupling:?}: the wall was felt: {peak} N");
            if coupling == CouplingKind::Virtual {
                // Never positive at any tick, not only at the loops' ends.
                let mut e = 0.0f64;
                for k in r.ticks.windows(2) {
                    let dx = DVec3::from_array(k[1].device_position_m)
                        - DVec3::from_array(k[0].device_position_m);
                    e += DVec3::from_array(k[0].force_n).dot(dx);
                    assert!(e <= 1e-12 * peak, "positive at {} s: {e} J", k[1].time_s);
                }
                assert!(
                    (e - r.stats.energy_into_device_j).abs() < 1e-9,
                    "the observer's sum"
                );
            }
            energies.push((w, peak));
        }
        let (direct, _) = &energies[0];
        let (virt, peak) = &energies[1];
        // The test can fail: direct rendering of the same case is active.
        assert!(
            direct[2] > 1e-5,
            "direct rendering should be active here: {direct:?} J"
        );
        // Rounding: forces of a few N over mm of travel summed in f64.
        for w in virt {
            assert!(
                *w <= 1e-12 * peak,
                "the virtual coupling gave the hand {w} J"
            );
        }
    }
}

/// The tick at time `t` (s).
fn tick_at(r: &SessionReport, t: f64) -> rheotouch::haptics::TickRecord {
    *r.ticks
        .iter()
        .min_by(|a, b| (a.time_s - t).abs().total_cmp(&(b.time_s - t).abs()))
        .unwrap()
}

#[test]
fn the_clutch_holds_the_tool_and_the_pause_button_toggles_the_force() {
    let _g = serial();
    // Into the face by 0.3 mm; clutch (button 1) from 0.2 to 0.35 s while the stylus rises
    // 3 mm; after the release it goes down 1 mm, taking the tool 1 mm deeper from where the
    // clutch held it; pause (button 2) pressed at 0.5 s and again at 0.6 s.
    let track = Track::new(&[
        [0.0, 0.0, 0.0, 0.0],
        [0.1, 0.0, 0.0, -0.0023],
        [0.2, 0.0, 0.0, -0.0023],
        [0.3, 0.0, 0.0, 0.0007],
        [0.36, 0.0, 0.0, 0.0007],
        [0.45, 0.0, 0.0, -0.0003],
    ]);
    let buttons = [
        (0.0, 0),
        (0.2, 1),
        (0.35, 0),
        (0.5, 2),
        (0.51, 0),
        (0.6, 2),
        (0.61, 0),
    ];
    let s = wall_scene(1000.0, CouplingKind::Direct);
    let device = ScriptedDevice::new(track, DeviceSpecs::phantom_touch()).with_buttons(&buttons);
    let r = session(&s, device, 0.7);
    assert_eq!(r.stats.fault, None);
    let z = |t: f64| tick_at(&r, t).scene_position_m[2];
    let fz = |t: f64| tick_at(&r, t).force_n[2];
    let surface = common::SIDE;
    let held = z(0.2);
    assert!((held - (surface - 0.0003)).abs() < 1e-9, "{held}");
    assert!(fz(0.19) > 0.25, "the wall pushes back: {} N", fz(0.19));
    // Clutched: the tool stays, the force is off within the rate limit (1 N per tick).
    for t in [0.21, 0.25, 0.3, 0.34] {
        assert_eq!(z(t), held, "at {t} s");
        assert_eq!(fz(t), 0.0, "at {t} s");
    }
    // Released: the tool goes on from where it was held, and moves with the stylus.
    assert!((z(0.36) - held).abs() < 1e-12, "{} against {held}", z(0.36));
    assert!((z(0.45) - (held - 0.001)).abs() < 1e-12, "{}", z(0.45));
    assert!((fz(0.48) - 1.3).abs() < 0.05, "1.3 mm deep: {} N", fz(0.48));
    // Paused from the first press to the second.
    assert!(fz(0.49) > 1.0);
    for t in [0.505, 0.55, 0.595] {
        assert_eq!(fz(t), 0.0, "paused at {t} s");
    }
    assert!(fz(0.65) > 1.0, "resumed: {} N", fz(0.65));
    assert!(r.stats.clutched_ticks >= 149 && r.stats.clutched_ticks <= 151);
}

#[test]
fn the_stylus_turns_a_volume_tool_as_its_keyframes_would() {
    let _g = serial();
    // The prism scene's box pressed 3 mm into the block's +x face, turned 20 degrees about
    // z over 0.3 s by the stylus (a corner digs in: the overlap becomes a wedge, off the
    // axis); against the same turn as orientation keyframes.
    let half = (10f64).to_radians();
    let turn = [
        [0.0, 1.0, 0.0, 0.0, 0.0],
        [0.3, half.cos(), 0.0, 0.0, half.sin()],
    ];
    let mut s = Scene::from_toml_str(
        &std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/prism.toml"))
            .unwrap(),
        "prism",
    )
    .unwrap();
    s.tools[0].keyframes = vec![[0.0, 0.103, 0.025, 0.035]];
    s.simulation.duration = 0.4;
    let mut offline = s.clone();
    offline.tools[0].orientation = Some(turn.to_vec());
    s.haptic = Some(HapticSpec {
        max_lag: Some(10.0),
        ..Default::default()
    });
    let device = ScriptedDevice::new(Track::constant([0.0; 3]), DeviceSpecs::phantom_touch())
        .with_orientation(rheotouch::keyframes::OrientationTrack::new(&turn));
    let r = session(&s, device, 0.4);
    assert_eq!(r.stats.fault, None);
    let mut st = common::stepper(&offline);
    let (reference, _) = rheotouch::run::record_samples(&offline, &mut st).unwrap();
    let by_step: std::collections::HashMap<u64, &rheotouch::Sample> =
        reference.iter().map(|x| (x.step, x)).collect();
    let peak_t = reference
        .iter()
        .map(|x| x.tool_torque_n_m[0][2].abs())
        .fold(0.0, f64::max);
    let peak_f = reference
        .iter()
        .map(|x| DVec3::from_array(x.tool_force_n[0]).length())
        .fold(0.0, f64::max);
    let (mut worst_t, mut worst_f, mut n) = (0.0f64, 0.0f64, 0);
    for x in &r.physics {
        // The turn stops at 0.3 s: the first tick after it still turns on at the old rate.
        if (x.time_s - 0.3).abs() < 0.005 {
            continue;
        }
        if let Some(y) = by_step.get(&x.step) {
            worst_t = worst_t.max(
                (DVec3::from_array(x.tool_torque_n_m[0]) - DVec3::from_array(y.tool_torque_n_m[0]))
                    .length(),
            );
            worst_f = worst_f.max(
                (DVec3::from_array(x.tool_force_n[0]) - DVec3::from_array(y.tool_force_n[0]))
                    .length(),
            );
            n += 1;
        }
    }
    eprintln!(
        "stylus-turned against keyframed: {n} samples, torque worst {worst_t:.3e} of peak \
         {peak_t:.3e} N*m, force worst {worst_f:.3e} of peak {peak_f:.3e} N"
    );
    assert!(n > 350, "{n}");
    assert!(
        peak_t > 2e-5,
        "the turn makes a torque about z: {peak_t} N*m"
    );
    // The servo's pose is exact at every tick and turns on at the angular velocity of the
    // last two readings, which is exact for this constant-rate turn, except over the first
    // tick (no earlier reading: 1.2 mrad behind for 1 ms): the viscoelastic block keeps a
    // trace of that (measured 2e-6 N of 0.6 N, 4e-5 of the torque).
    assert!(worst_t <= 2e-4 * peak_t && worst_f <= 2e-5 * peak_f);
}

#[test]
fn a_six_dof_device_gets_the_torque_and_turns_the_tool() {
    let _g = serial();
    let dir = std::env::temp_dir().join(format!("rheotouch-fakehd-{}", std::process::id()));
    let lib = common::fake_libhd("6dof");
    let log = dir.join("calls-6dof.log");
    // SAFETY (env): every test of this binary holds SERIAL, so no other thread reads the
    // environment while it is set.
    unsafe {
        std::env::set_var("FAKE_HD_LOG", &log);
        std::env::set_var("FAKE_HD_DOF", "6");
        std::env::set_var("FAKE_HD_CLUTCH", "0.15,0.25");
        std::env::remove_var("FAKE_HD_FAIL");
    }
    let mut probe = OpenHapticsDevice::new(Some(lib.display().to_string()));
    probe.open().unwrap();
    let specs = probe.specs();
    probe.close().unwrap();
    // 500 N*mm reported: 0.5 N*m.
    assert!((specs.max_torque_n_m - 0.5).abs() < 1e-12, "{specs:?}");
    // The prism pressed into the block: the fake stylus moves along device +x at 20 mm/s
    // and turns about z at 0.5 rad/s; a half turn about z maps device +x to scene -x, into
    // the block's +x face, and the turn tilts the prism's end so that a corner digs in.
    let mut scene = Scene::from_toml_str(
        &std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/prism.toml"))
            .unwrap(),
        "prism",
    )
    .unwrap();
    scene.simulation.duration = 0.4;
    // Through the virtual coupling, with the clutch (button 1) held from 0.15 to 0.25 s.
    scene.haptic = Some(rheotouch::scene::HapticSpec {
        rotation: Some([0.0, 0.0, 0.0, 1.0]),
        ramp_in: Some(0.01),
        max_lag: Some(30.0),
        coupling: Some(CouplingKind::Virtual),
        ..Default::default()
    });
    let setup = HapticSetup::new(&scene, &specs).unwrap();
    assert!((setup.settings.max_torque_n_m - 0.5).abs() < 1e-12);
    let dev = OpenHapticsDevice::new(Some(lib.display().to_string()));
    let report = run_session(
        Box::new(CpuStepper::new(Model::from_scene(&scene).unwrap())),
        Box::new(dev),
        &setup,
        Some(0.4),
        Arc::new(AtomicBool::new(false)),
        true,
    )
    .unwrap();
    unsafe {
        std::env::remove_var("FAKE_HD_DOF");
        std::env::remove_var("FAKE_HD_CLUTCH");
    }
    assert_eq!(report.stats.fault, None, "{:?}", report.stats);
    let text = std::fs::read_to_string(&log).unwrap();
    // The torques libHD received (N*mm) are the ones the loop computed (N*m), in order,
    // the last one zero.
    let sent: Vec<[f64; 3]> = text
        .lines()
        .filter_map(|l| l.strip_prefix("torque "))
        .map(|l| {
            let v: Vec<f64> = l.split(' ').map(|x| x.parse().unwrap()).collect();
            [v[0] * 1e-3, v[1] * 1e-3, v[2] * 1e-3]
        })
        .collect();
    let computed: Vec<[f64; 3]> = report.ticks.iter().map(|t| t.torque_n_m).collect();
    // As many as the loop ran (how many a loaded machine fits into the 0.4 s of wall clock
    // is not this test's business).
    assert!(sent.len() >= computed.len() && !computed.is_empty());
    for (a, b) in sent.iter().zip(&computed) {
        for k in 0..3 {
            assert!(
                (a[k] - b[k]).abs() <= 1e-15 + 1e-12 * b[k].abs(),
                "{a:?} against {b:?}"
            );
        }
    }
    assert_eq!(sent.last().unwrap(), &[0.0; 3]);
    // The turned prism is felt as a torque about z, within the device's limit: the physics
    // saw the stylus's turn (pressed straight, the prism's torque about z is zero by
    // symmetry).
    let peak = computed.iter().map(|t| t[2].abs()).fold(0.0, f64::max);
    eprintln!(
        "6-DoF fake: peak torque {peak:.3e} N*m over {} ticks",
        computed.len()
    );
    assert!(peak > 1e-5 && peak <= 0.5, "{peak}");
    let physics_peak = report
        .physics
        .iter()
        .map(|s| s.tool_torque_n_m[0][2].abs())
        .fold(0.0, f64::max);
    assert!(physics_peak > 1e-5);
    // The clutch: held on the ticks whose device time lies in the fake's window (0.15 to
    // 0.25 s; counted from the ticks, not from the wall clock, so a loaded machine that
    // runs fewer of them agrees too), the force and torque off while it was (after the
    // rate limit's few ticks), passive throughout.
    let st = &report.stats;
    let in_window = report
        .ticks
        .iter()
        .filter(|t| t.time_s >= 0.15 && t.time_s < 0.25)
        .count() as u64;
    assert!(in_window > 0, "no tick in the clutch window");
    assert!(
        st.clutched_ticks.abs_diff(in_window) <= 1,
        "{in_window} ticks in the window: {st:?}"
    );
    for t in report
        .ticks
        .iter()
        .filter(|t| t.time_s > 0.17 && t.time_s < 0.245)
    {
        assert_eq!(t.force_n, [0.0; 3], "at {} s", t.time_s);
        assert_eq!(t.torque_n_m, [0.0; 3], "at {} s", t.time_s);
    }
    assert!(
        report
            .ticks
            .iter()
            .any(|t| t.time_s > 0.3 && t.force_n[0] < -0.05)
    );
    assert!(st.energy_into_device_j <= 1e-9, "{st:?}");
}

#[test]
fn the_setup_resolves_the_coupling_and_the_buttons() {
    let _g = serial();
    let mut s = wall_scene(1000.0, CouplingKind::Virtual);
    let touch = DeviceSpecs::phantom_touch();
    let st = HapticSetup::new(&s, &touch).unwrap().settings;
    let c = st.coupling.unwrap();
    // The Touch's 1260 N/m; the mass for 100 Hz at 1 kHz; critical damping.
    assert!((c.stiffness_n_per_m - 1260.0).abs() < 1e-9);
    assert!((c.tool_mass_kg - 1260.0 / (200.0 * std::f64::consts::PI).powi(2)).abs() < 1e-12);
    assert!((c.damping_n_s_per_m - 2.0 * (1260.0 * c.tool_mass_kg).sqrt()).abs() < 1e-12);
    assert_eq!((st.clutch_buttons, st.pause_buttons), (1, 2));
    // No torque for a device without torque output, whatever the scene asks.
    assert_eq!(st.max_torque_n_m, 0.0);
    let h = s.haptic.as_mut().unwrap();
    h.pause_button = Some(1);
    h.max_torque = Some(0.2);
    h.tool_mass = Some(0.05);
    let six = DeviceSpecs {
        max_torque_n_m: 0.5,
        ..touch.clone()
    };
    let st = HapticSetup::new(&s, &six).unwrap().settings;
    // Pause on button 1 moves the clutch to button 2.
    assert_eq!((st.clutch_buttons, st.pause_buttons), (2, 1));
    assert_eq!(st.max_torque_n_m, 0.2);
    assert_eq!(st.coupling.unwrap().tool_mass_kg, 0.05);
    s.haptic.as_mut().unwrap().coupling = Some(CouplingKind::Direct);
    assert!(
        HapticSetup::new(&s, &six)
            .unwrap()
            .settings
            .coupling
            .is_none()
    );
}

#[test]
fn a_repeated_or_wild_orientation_reading_cannot_spin_the_tool() {
    let _g = serial();
    use rheotouch::haptics::servo::{ForceMsg, MAX_ANGULAR_VELOCITY_RAD_S, PoseMsg, ServoCore};
    use rheotouch::haptics::{DeviceMap, DeviceState, ServoSettings};
    let (pi, po) = std::sync::mpsc::sync_channel::<PoseMsg>(64);
    let (_fi, fo) = triple_buffer::triple_buffer(&ForceMsg::default());
    let map = DeviceMap {
        scale: 1.0,
        offset_m: DVec3::ZERO,
        rotation: glam::DQuat::IDENTITY,
        base_orientation: glam::DQuat::IDENTITY,
    };
    let settings = ServoSettings::direct(1000.0, 3.3, 1000.0, 0.0, 10.0, 1000.0);
    let mut core = ServoCore::new(
        settings,
        map,
        pi,
        fo,
        Arc::new(AtomicBool::new(false)),
        false,
    );
    let at = |t: f64, angle: f64| {
        let q = glam::DQuat::from_rotation_z(angle);
        Ok(DeviceState {
            time_s: t,
            orientation: Some([q.w, q.x, q.y, q.z]),
            ..Default::default()
        })
    };
    let omega = |core: &mut ServoCore, t: f64, angle: f64| {
        core.tick(at(t, angle));
        po.try_iter().last().unwrap().angular_velocity_rad_s[2]
    };
    assert_eq!(omega(&mut core, 0.0, 0.0), 0.0);
    // 2 rad/s, read every 1 ms.
    assert!((omega(&mut core, 0.001, 0.002) - 2.0).abs() < 1e-9);
    // A reading 1 us later, turned 0.01 rad (jitter): the estimate stays.
    assert!((omega(&mut core, 0.001001, 0.012) - 2.0).abs() < 1e-9);
    // A wild jump of 2 rad in 1 ms is bounded.
    let w = omega(&mut core, 0.002, 2.012);
    assert!((w - MAX_ANGULAR_VELOCITY_RAD_S).abs() < 1e-9, "{w}");
}

/// The coupling's own passivity, with the passivity controller off. From the device's
/// port the virtual coupling is a spring K and damper b sampled at the servo period T
/// (the force held over each period), whose other end is the tool's mass under backward
/// Euler pressed into the penalty wall. Colgate and Schenkel's condition for a sampled
/// spring-damper is b > K T / 2; with the coupling's critical damper b = 2 sqrt(K m)
/// that is a tool mass m > K T^2 / 16. Here K = 1260 N/m (the Touch's renderable
/// stiffness), T = 1 ms: K T / 2 = 0.63 N*s/m, m > 7.9e-5 kg; the default mass (coupling
/// frequency rate / 10) is 3.2e-3 kg, 40 times that.
///
/// The bound is necessary, not sufficient: the wall's force reaches the tool from the
/// physics 1-2 ms late, and a delayed stiff wall puts energy in of its own. Measured
/// (energy into the hand after 3 loops, controller off): at 40 m_crit -2.4e-4 J on the
/// soft, slow wall (5000 N/m, 0.05 m/s) but +2.2e-4 J after the first loop on the stiff,
/// fast one (20 000 N/m, 0.15 m/s); at 4 m_crit +3.7e-6 and +7.8e-5 J; at m_crit / 4
/// +1.4e-4 and +8.7e-4 J; at m_crit / 16 +4.0e-4 and +1.2e-3 J. So this test asserts the
/// soft wall's passivity inside the bound, the activity below it, and that the
/// controller is what keeps the port passive there.
#[test]
fn the_coupling_is_passive_by_its_damper_inside_the_sampled_bound_and_by_the_controller_outside() {
    let _g = serial();
    let (k, t) = (1260.0, 1e-3);
    let m_crit = k * t * t / 16.0;
    let default_mass = k / (2.0 * std::f64::consts::PI * 100.0f64).powi(2);
    assert!(default_mass > 30.0 * m_crit);
    let run = |mass: f64, control: bool, lambda: f64, speed: f64| {
        let (track, ends) = press_loops(3, speed);
        let mut s = wall_scene(lambda, CouplingKind::Virtual);
        let h = s.haptic.as_mut().unwrap();
        h.tool_mass = Some(mass);
        h.passivity_control = Some(control);
        let r = session(
            &s,
            ScriptedDevice::new(track, DeviceSpecs::phantom_touch()),
            ends[2] + 0.05,
        );
        assert_eq!(r.stats.fault, None);
        let peak = peak_force_n(&r);
        assert!(peak > 0.3, "the wall was felt: {peak} N");
        (energy_at(&r, &ends), peak, r.stats.clone())
    };
    // Inside the bound, the soft wall: passive by the damper alone, the controller idle.
    let (w, peak, st) = run(default_mass, false, 5000.0, 0.05);
    assert!(w.iter().all(|e| *e <= 1e-12 * peak), "{w:?} J");
    assert_eq!(st.passivity_ticks, 0, "the controller was off");
    for (lambda, speed) in [(5000.0, 0.05), (20000.0, 0.15)] {
        // Below the bound (a quarter of the damper it needs): active without the
        // controller; with it, passive at every loop's end, by what it took out.
        let light = m_crit / 16.0;
        let (off, _, st_off) = run(light, false, lambda, speed);
        assert_eq!(st_off.passivity_ticks, 0);
        assert!(
            off[2] > 1e-5,
            "below the bound the coupling is active: {off:?} J"
        );
        let (on, peak, st_on) = run(light, true, lambda, speed);
        eprintln!(
            "{lambda} N/m, {speed} m/s, m_crit / 16: off {off:?} J; on {on:?} J, {} ticks, \
             {:.3e} J taken",
            st_on.passivity_ticks, st_on.passivity_dissipated_j
        );
        assert!(on.iter().all(|e| *e <= 1e-12 * peak), "{on:?} J");
        assert!(st_on.passivity_ticks > 0, "{st_on:?}");
        // It took out the same order of energy as the free coupling gave the hand
        // (measured 0.91 and 0.66 of it: its own corrections change the motion after).
        let taken = st_on.passivity_dissipated_j;
        assert!(
            taken > 0.5 * off[2] && taken < 1.5 * off[2],
            "took {taken} J where the free coupling gave {} J",
            off[2]
        );
    }
}
