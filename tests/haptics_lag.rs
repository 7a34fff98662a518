//! A physics that cannot keep up with real time, in a real-time session (the scripted
//! device on the machine's clock): with `[haptic] on_lag = "slow"` (the default) the
//! session goes on, the physics drops its backlog (the skipped device time is reported)
//! and every force sent is finite and within the device's limit; with `"stop"` the session
//! ends with the "fell behind" fault and a zero force. The lattice (20 x 10 x 14 at
//! 5e-5 s, the test build) steps far below real time on any of our machines, however
//! busy: the outcome does not depend on the machine's speed.

mod common;

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use glam::DVec3;
use rheotouch::haptics::{DeviceSpecs, HapticSetup, ScriptedDevice, run_session};
use rheotouch::scene::{HapticSpec, LagPolicy};
use rheotouch::{CpuStepper, Model, Stepper};

fn session(policy: Option<LagPolicy>) -> (rheotouch::haptics::SessionReport, Vec<[f64; 3]>) {
    let mut scene = common::default_scene_until(10.0);
    scene.object.divisions = [20, 10, 14];
    scene.simulation.dt = 5e-5;
    scene.haptic = Some(HapticSpec {
        max_lag: Some(1.0),
        on_lag: policy,
        ..Default::default()
    });
    let setup = HapticSetup::new(&scene, &DeviceSpecs::phantom_touch()).unwrap();
    let device = ScriptedDevice::replaying_tool(&scene, &setup, DeviceSpecs::phantom_touch());
    let received = device.received();
    let stepper: Box<dyn Stepper> = Box::new(CpuStepper::new(Model::from_scene(&scene).unwrap()));
    let report = run_session(
        stepper,
        Box::new(device),
        &setup,
        Some(3.0),
        Arc::new(AtomicBool::new(false)),
        false,
    )
    .unwrap();
    let forces = received.lock().unwrap().iter().map(|(_, f)| *f).collect();
    (report, forces)
}

#[test]
fn a_slow_physics_slows_the_session_down_unless_the_scene_asks_to_stop() {
    let (slow, forces) = session(None);
    eprintln!(
        "slow: {:.3} s skipped in {:.2} s, fault {:?}",
        slow.skipped_s, slow.stats.duration_s, slow.stats.fault
    );
    assert!(slow.stats.fault.is_none(), "{:?}", slow.stats.fault);
    assert!(
        slow.skipped_s > 0.3 && slow.skipped_s < slow.stats.duration_s,
        "{} s skipped in {} s",
        slow.skipped_s,
        slow.stats.duration_s
    );
    assert!(forces.iter().all(|f| f.iter().all(|c| c.is_finite())
        && DVec3::from_array(*f).length() <= DeviceSpecs::phantom_touch().max_force_n + 1e-12));
    assert_eq!(*forces.last().unwrap(), [0.0; 3]);

    let (stop, forces) = session(Some(LagPolicy::Stop));
    let fault = stop.stats.fault.clone().unwrap_or_default();
    eprintln!("stop: fault {fault:?} after {:.2} s", stop.stats.duration_s);
    assert!(fault.contains("fell behind"), "{:?}", stop.stats);
    assert_eq!(stop.skipped_s, 0.0);
    assert_eq!(*forces.last().unwrap(), [0.0; 3]);
}
