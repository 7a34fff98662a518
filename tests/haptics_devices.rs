//! More hands, without hardware: a Force Dimension device through a fake `libdhd` built
//! here (`tests/data/fake_dhd.c`) and a Haply Inverse3 through a mock Inverse Service (a
//! WebSocket server in this test), each driving the default scene's left plate through
//! the servo loop in real time. Asserted: the tool follows the device in the scene's
//! frame (the `[haptic]` mapping), forces reach the device in N in its frame, clamped to
//! `max_force` and ramped in; the last force on every ending is zero where the link still
//! works; a lost device ends the session with an error naming it; a 3-DoF device never
//! gets a torque call. These tests run real-time sessions one at a time.

mod common;

use std::net::TcpListener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rheotouch::haptics::{
    DeviceSpecs, ForceDimensionDevice, HaplyDevice, HapticDevice, HapticSetup, SessionReport,
    run_session,
};
use rheotouch::scene::HapticSpec;
use rheotouch::{CpuStepper, Model, Scene, Stepper};

static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// A real-time session of `duration_s` on the CPU stepper, recording its ticks where
/// `record`.
fn session(
    scene: &Scene,
    device: Box<dyn HapticDevice>,
    setup: &HapticSetup,
    duration_s: f64,
    record: bool,
) -> rheotouch::Result<SessionReport> {
    let stepper: Box<dyn Stepper> = Box::new(CpuStepper::new(Model::from_scene(scene).unwrap()));
    run_session(
        stepper,
        device,
        setup,
        Some(duration_s),
        Arc::new(AtomicBool::new(false)),
        record,
    )
}

/// The default scene, the device driving plate_left at twice its motion, 1 N at most,
/// ramped in over 0.2 s and at most 50 N/s (the plate's force is several newtons: the
/// clamp acts).
fn scene() -> Scene {
    let mut scene = common::default_scene_until(2.0);
    scene.haptic = Some(HapticSpec {
        tool: Some("plate_left".into()),
        scale: Some(2.0),
        max_force: Some(1.0),
        max_force_rate: Some(50.0),
        ramp_in: Some(0.2),
        // The binding, not the speed (the debug build's physics beside the device).
        max_lag: Some(30.0),
        ..Default::default()
    });
    scene
}

/// The ticks' scene positions are the mapped device positions, the forces finite,
/// clamped to 1 N and rate-limited from zero (0.05 N a tick), and the plate was felt.
/// (The first pose moves the plate from its keyframe to the device in one step: the
/// physics' damping answers that jump with a spike, tens of newtons on a busy machine,
/// which the ramp, the clamp and the rate limit keep from the hand.)
fn check_mapping_clamp_and_ramp(report: &SessionReport, setup: &HapticSetup) {
    let offset = setup.map.offset_m;
    assert!(report.ticks.len() > 300, "{} ticks", report.ticks.len());
    let mut prev = [0.0; 3];
    let last = report.ticks.len() - 1;
    for (k, t) in report.ticks.iter().enumerate() {
        for a in 0..3 {
            let want = offset[a] + 2.0 * t.device_position_m[a];
            assert!((t.scene_position_m[a] - want).abs() < 1e-12, "{t:?}");
        }
        let f = glam::DVec3::from_array(t.force_n).length();
        assert!(f.is_finite() && f <= 1.0 + 1e-12, "{t:?}");
        // From zero, at most 50 N/s: 0.05 N a tick at 1 kHz.
        let step = glam::DVec3::from_array(t.force_n) - glam::DVec3::from_array(prev);
        // (The session's last tick zeroes the force at once, by design.)
        assert!(
            k == last || step.length() <= 0.05 + 1e-12,
            "a step of {step} N at {t:?}"
        );
        prev = t.force_n;
    }
    assert!(
        report.ticks.iter().any(|t| t.force_n[0] < -0.5),
        "the plate was never felt"
    );
}

fn log_forces(text: &str, prefix: &str) -> Vec<Vec<f64>> {
    text.lines()
        .filter_map(|l| l.strip_prefix(prefix))
        .map(|l| l.split(' ').map(|x| x.parse().unwrap()).collect())
        .collect()
}

#[test]
fn force_dimension_binding_against_a_fake_libdhd() {
    let _g = serial();
    let dir = std::env::temp_dir().join(format!("rheotouch-fakedhd-{}", std::process::id()));
    // A missing library: a clear message.
    let mut d = ForceDimensionDevice::new(Some("/nonexistent/libdhd.so".into()), None).unwrap();
    let e = d.open().unwrap_err().to_string();
    assert!(e.contains("cannot load the Force Dimension library"), "{e}");
    assert!(ForceDimensionDevice::new(None, Some(9)).is_err());
    // SAFETY (env): these tests run one at a time (SERIAL); the fake reads its variables
    // when it is called.
    unsafe {
        std::env::remove_var("FAKE_DHD_FAIL");
        std::env::remove_var("FAKE_DHD_TYPE");
        std::env::set_var("FAKE_DHD_LIMIT", "-1");
        std::env::set_var("FAKE_DHD_LOG", dir.join("specs.log"));
    }
    // The open fails: the SDK's own text.
    let lib = common::fake_libdhd("open");
    unsafe { std::env::set_var("FAKE_DHD_FAIL", "open") };
    let mut d = ForceDimensionDevice::new(Some(lib.display().to_string()), None).unwrap();
    let e = d.open().unwrap_err().to_string();
    assert!(
        e.contains("cannot open a Force Dimension device") && e.contains("no device found"),
        "{e}"
    );
    unsafe { std::env::remove_var("FAKE_DHD_FAIL") };

    // An omega.3 (3-DoF): its specs by system type, a session, the calls in order.
    let lib = common::fake_libdhd("omega");
    let mut probe = ForceDimensionDevice::new(Some(lib.display().to_string()), None).unwrap();
    probe.open().unwrap();
    let specs = probe.specs();
    probe.close().unwrap();
    assert!(specs.name.contains("omega.3"), "{}", specs.name);
    assert_eq!((specs.max_force_n, specs.max_torque_n_m), (12.0, 0.0));
    let scene = scene();
    let setup = HapticSetup::new(&scene, &specs).unwrap();
    assert_eq!(setup.settings.max_force_n, 1.0);
    let log = dir.join("omega.log");
    unsafe { std::env::set_var("FAKE_DHD_LOG", &log) };
    let dev = ForceDimensionDevice::new(Some(lib.display().to_string()), None).unwrap();
    let report = session(&scene, Box::new(dev), &setup, 0.6, true).unwrap();
    assert_eq!(report.stats.fault, None, "{:?}", report.stats);
    let text = std::fs::read_to_string(&log).unwrap();
    let order: Vec<&str> = text
        .lines()
        .map(|l| l.split(' ').next().unwrap())
        .filter(|w| *w != "force")
        .collect();
    assert_eq!(order, ["open", "enable", "close"], "{text}");
    // The forces the loop computed reached the device in N, in order; zero last.
    let sent = log_forces(&text, "force ");
    let computed: Vec<Vec<f64>> = report.ticks.iter().map(|t| t.force_n.to_vec()).collect();
    assert!(sent.len() >= computed.len());
    assert_eq!(&sent[..computed.len()], &computed[..]);
    assert_eq!(sent.last().unwrap(), &vec![0.0; 3]);
    // Metres in: the fake stylus moves at 20 mm/s along x.
    let (a, b) = (report.ticks[50], report.ticks[300]);
    let speed = (b.device_position_m[0] - a.device_position_m[0]) / (b.time_s - a.time_s);
    assert!((speed - 0.02).abs() < 2e-3, "{speed} m/s");
    check_mapping_clamp_and_ramp(&report, &setup);
    // A 3-DoF device never gets a torque call.
    assert!(!text.contains("wrench"), "{text}");

    // A sigma.7 (actuated wrist): force and torque together, every tick; the SDK's
    // limit lowers its 20 N.
    unsafe {
        std::env::set_var("FAKE_DHD_TYPE", "104");
        std::env::set_var("FAKE_DHD_LIMIT", "8");
        std::env::set_var("FAKE_DHD_LOG", dir.join("sigma-specs.log"));
    }
    let lib = common::fake_libdhd("sigma");
    let mut probe = ForceDimensionDevice::new(Some(lib.display().to_string()), Some(0)).unwrap();
    probe.open().unwrap();
    let specs7 = probe.specs();
    probe.close().unwrap();
    assert_eq!((specs7.max_force_n, specs7.max_torque_n_m), (8.0, 0.4));
    let log7 = dir.join("sigma.log");
    unsafe { std::env::set_var("FAKE_DHD_LOG", &log7) };
    let setup7 = HapticSetup::new(&scene, &specs7).unwrap();
    let dev = ForceDimensionDevice::new(Some(lib.display().to_string()), Some(0)).unwrap();
    let r = session(&scene, Box::new(dev), &setup7, 0.3, true).unwrap();
    assert_eq!(r.stats.fault, None);
    let text = std::fs::read_to_string(&log7).unwrap();
    let wrenches = log_forces(&text, "wrench ");
    assert!(
        wrenches.len() >= r.ticks.len() && !text.contains("\nforce "),
        "{text}"
    );
    assert_eq!(wrenches.last().unwrap(), &vec![0.0; 6]);

    // The device stops answering mid-session: a clear error naming it, force zeroed (the
    // fake still takes forces).
    unsafe {
        std::env::remove_var("FAKE_DHD_TYPE");
        std::env::set_var("FAKE_DHD_FAIL", "lost");
    }
    let lib = common::fake_libdhd("lost");
    let log_lost = dir.join("lost.log");
    unsafe { std::env::set_var("FAKE_DHD_LOG", &log_lost) };
    let dev = ForceDimensionDevice::new(Some(lib.display().to_string()), None).unwrap();
    let r = session(&scene, Box::new(dev), &setup, 2.0, false).unwrap();
    unsafe { std::env::remove_var("FAKE_DHD_FAIL") };
    let fault = r.stats.fault.clone().unwrap_or_default();
    assert!(
        fault.contains("Force Dimension omega.3")
            && fault.contains("dhdGetPosition")
            && fault.contains("device lost"),
        "{fault}"
    );
    assert!(r.stats.duration_s < 1.0, "{:?}", r.stats);
    let text = std::fs::read_to_string(&log_lost).unwrap();
    assert_eq!(log_forces(&text, "force ").last().unwrap(), &vec![0.0; 3]);
}

/// What the mock Inverse Service received and how it behaves.
#[derive(Default)]
struct Mock {
    /// Force commands received: (device id, force N), and whether any carried a torque.
    forces: Mutex<Vec<(String, [f64; 3])>>,
    torque: AtomicBool,
    /// Drop the connection this long after it opened, s.
    drop_after_s: Option<f64>,
}

/// A mock Inverse Service on a free local port: per connection, a state message every
/// `period` (an Inverse3 "04C3" moving along +x at 20 mm/s from the origin, a Verse
/// Grip turned 0.3 rad about z with button c held: buttons 1 and 2 would clutch and pause),
/// the force commands recorded.
fn mock_service(mock: Arc<Mock>, period: Duration) -> String {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("ws://{}", listener.local_addr().unwrap());
    std::thread::spawn(move || {
        for stream in listener.incoming() {
            let Ok(stream) = stream else { return };
            let mock = mock.clone();
            std::thread::spawn(move || serve(stream, &mock, period));
        }
    });
    url
}

fn serve(stream: std::net::TcpStream, mock: &Mock, period: Duration) {
    let Ok(mut ws) = tungstenite::accept(stream) else {
        return;
    };
    let _ = ws
        .get_ref()
        .set_read_timeout(Some(Duration::from_micros(200)));
    let t0 = Instant::now();
    let (s, c) = (0.15f64.sin(), 0.15f64.cos());
    let mut next = t0;
    loop {
        let t = t0.elapsed().as_secs_f64();
        if mock.drop_after_s.is_some_and(|d| t > d) {
            // Dropped without a close frame, as a crashed service or a pulled cable.
            return;
        }
        if Instant::now() >= next {
            next += period;
            let msg = serde_json::json!({
                "inverse3": [{"device_id": "04C3", "state": {
                    "cursor_position": {"x": 0.02 * t, "y": 0.0, "z": 0.0},
                    "cursor_velocity": {"x": 0.02, "y": 0.0, "z": 0.0}}}],
                "wireless_verse_grip": [{"device_id": "1102", "state": {
                    "orientation": {"w": c, "x": 0.0, "y": 0.0, "z": s},
                    "buttons": {"a": false, "b": false, "c": true}}}]
            });
            if ws
                .send(tungstenite::Message::text(msg.to_string()))
                .is_err()
            {
                return;
            }
        }
        match ws.read() {
            Ok(tungstenite::Message::Text(text)) => {
                let v: serde_json::Value = serde_json::from_str(text.as_str()).unwrap();
                let inv = &v["inverse3"][0];
                let cmds = &inv["commands"];
                if cmds.to_string().contains("torque") {
                    mock.torque.store(true, Ordering::Relaxed);
                }
                let f = &cmds["set_cursor_force"]["values"];
                let f = [
                    f["x"].as_f64().unwrap(),
                    f["y"].as_f64().unwrap(),
                    f["z"].as_f64().unwrap(),
                ];
                let id = inv["device_id"].as_str().unwrap_or("").to_string();
                mock.forces.lock().unwrap().push((id, f));
            }
            Ok(tungstenite::Message::Close(_)) => return,
            Ok(_) => {}
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(_) => return,
        }
    }
}

#[test]
fn haply_inverse3_against_a_mock_inverse_service() {
    let _g = serial();
    // Nothing listening: a clear message naming the device and the address.
    let dead = TcpListener::bind("127.0.0.1:0").unwrap();
    let dead_url = format!("ws://{}", dead.local_addr().unwrap());
    drop(dead);
    let e = HaplyDevice::new(Some(dead_url.clone()))
        .open()
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("Haply Inverse3") && e.contains(&dead_url) && e.contains("cannot connect"),
        "{e}"
    );

    // State at 1 kHz; a session of 0.6 s.
    let mock = Arc::new(Mock::default());
    let url = mock_service(mock.clone(), Duration::from_millis(1));
    let specs = HaplyDevice::new(Some(url.clone())).specs();
    assert_eq!(specs.max_torque_n_m, 0.0);
    let scene = scene();
    let setup = HapticSetup::new(&scene, &specs).unwrap();
    let report = session(
        &scene,
        Box::new(HaplyDevice::new(Some(url.clone()))),
        &setup,
        0.6,
        true,
    )
    .unwrap();
    assert_eq!(report.stats.fault, None, "{:?}", report.stats);
    check_mapping_clamp_and_ramp(&report, &setup);
    let (a, b) = (report.ticks[50], report.ticks[400]);
    let speed = (b.device_position_m[0] - a.device_position_m[0]) / (b.time_s - a.time_s);
    assert!((speed - 0.02).abs() < 2e-3, "{speed} m/s");
    // The forces the service got are forces the loop sent (the newest at each answer, in
    // N, the device's frame),
    // for the device it named, never a torque, zero last.
    std::thread::sleep(Duration::from_millis(50));
    let got = mock.forces.lock().unwrap().clone();
    assert!(got.len() > 300, "{} commands", got.len());
    assert!(got.iter().all(|(id, _)| id == "04C3"));
    // (serde_json's parser may land one unit in the last place off the shortest
    // representation it printed: equal to 1e-12 N.)
    let same = |a: &[f64; 3], b: &[f64; 3]| (0..3).all(|c| (a[c] - b[c]).abs() <= 1e-12);
    for (_, f) in &got {
        assert!(
            *f == [0.0; 3] || report.ticks.iter().any(|t| same(&t.force_n, f)),
            "{f:?} was never computed"
        );
    }
    assert!(
        got.iter().any(|(_, f)| f[0] < -0.5),
        "the plate was never felt"
    );
    assert_eq!(got.last().unwrap().1, [0.0; 3]);
    assert!(!mock.torque.load(Ordering::Relaxed));

    // A slower service (100 Hz) still drives the session.
    let slow = Arc::new(Mock::default());
    let slow_url = mock_service(slow.clone(), Duration::from_millis(10));
    let r = session(
        &scene,
        Box::new(HaplyDevice::new(Some(slow_url))),
        &setup,
        0.3,
        true,
    )
    .unwrap();
    assert_eq!(r.stats.fault, None, "{:?}", r.stats);
    assert!(slow.forces.lock().unwrap().len() > 10);

    // The service drops the connection mid-session: the session ends with an error that
    // names the device and its address.
    let dropping = Arc::new(Mock {
        drop_after_s: Some(0.3),
        ..Default::default()
    });
    let drop_url = mock_service(dropping.clone(), Duration::from_millis(1));
    let began = Instant::now();
    let r = session(
        &scene,
        Box::new(HaplyDevice::new(Some(drop_url.clone()))),
        &setup,
        3.0,
        false,
    );
    // The servo loop faults on the failed read; the zero force it then writes fails too
    // (the link is gone), and the session returns that error.
    let fault = match r {
        Err(e) => e.to_string(),
        Ok(r) => r.stats.fault.unwrap_or_default(),
    };
    assert!(
        fault.contains("Haply Inverse3")
            && fault.contains(&drop_url)
            && fault.contains("connection"),
        "{fault}"
    );
    assert!(began.elapsed().as_secs_f64() < 2.0, "{:?}", began.elapsed());
    let _ = DeviceSpecs::phantom_touch();
}

/// The command line: `haptic --device forcedimension` with the fake library runs and names
/// the device; a missing library, a bad device number and an unreachable Inverse Service
/// each give one clear line, no panic.
#[test]
fn the_command_line_drives_both_devices_and_refuses_clearly() {
    let _g = serial();
    let dir = common::scratch("haptics-devices", "cli");
    let scene = dir.join("scene.toml");
    std::fs::write(&scene, common::default_scene_text(0.3)).unwrap();
    let lib = common::fake_libdhd("cli");
    let out = common::bin()
        .args([
            "haptic",
            "--device",
            "forcedimension",
            "--duration",
            "0.3",
            "--backend",
            "cpu",
        ])
        .arg("--libdhd")
        .arg(&lib)
        .arg(&scene)
        .env("FAKE_DHD_LOG", dir.join("cli.log"))
        .env_remove("FAKE_DHD_FAIL")
        .env_remove("FAKE_DHD_TYPE")
        .output()
        .unwrap();
    let (so, se) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "{so}\n{se}");
    assert!(so.contains("device: Force Dimension omega.3"), "{so}");
    assert!(so.contains("servo:"), "{so}");
    for (args, want) in [
        (
            vec![
                "--device",
                "forcedimension",
                "--libdhd",
                "/nonexistent/libdhd.so",
            ],
            "cannot load the Force Dimension library",
        ),
        (
            vec!["--device", "forcedimension", "--device-id", "12"],
            "--device-id",
        ),
        (
            vec!["--device", "haply", "--haply-url", "ws://127.0.0.1:9"],
            "Haply Inverse3 at ws://127.0.0.1:9",
        ),
    ] {
        let out = common::bin()
            .arg("haptic")
            .args(&args)
            .arg(&scene)
            .output()
            .unwrap();
        let se = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}");
        assert!(se.contains(want), "{args:?}: {se}");
        assert!(!se.contains("panicked"), "{se}");
    }
}
