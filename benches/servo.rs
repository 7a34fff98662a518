//! Cost of one servo tick (mapping, pose hand-off, force pick-up, local model, safety):
//! the work the 1 kHz loop does besides waiting for its deadline; and the rate a servo
//! session keeps on the wall clock when the physics is slow.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use criterion::{Criterion, criterion_group, criterion_main};
use glam::{DQuat, DVec3};
use rheotouch::haptics::run_session;
use rheotouch::haptics::servo::{DeviceMap, ForceMsg, PoseMsg, ServoCore, ServoSettings};
use rheotouch::haptics::{DeviceSpecs, DeviceState, HapticSetup, ScriptedDevice};
use rheotouch::{CpuStepper, Model, Sample, Scene, Stepper};

fn servo_tick(c: &mut Criterion) {
    let (pose_in, pose_out) = std::sync::mpsc::sync_channel::<PoseMsg>(4096);
    let (mut force_in, force_out) = triple_buffer::triple_buffer(&ForceMsg::default());
    let settings = ServoSettings {
        force_scale: 0.5,
        ..ServoSettings::direct(1000.0, 3.3, 1000.0, 0.0, 1e9, 1000.0)
    };
    let map = DeviceMap {
        scale: 1.0,
        offset_m: DVec3::ZERO,
        rotation: DQuat::from_rotation_z(0.3),
        base_orientation: DQuat::IDENTITY,
    };
    let mut core = ServoCore::new(
        settings,
        map,
        pose_in,
        force_out,
        Arc::new(AtomicBool::new(false)),
        false,
    );
    let mut t = 0.0;
    let mut seq = 0u64;
    c.bench_function("servo_tick", |b| {
        b.iter(|| {
            seq += 1;
            t += 1e-3;
            if seq.is_multiple_of(10) {
                force_in.write(ForceMsg {
                    seq,
                    force_n: [1.0, 0.2, 0.0],
                    sim_time_s: t,
                    ..ForceMsg::default()
                });
            }
            let r = core.tick(Ok(DeviceState {
                time_s: t,
                position_m: [1e-3 * (t.sin()), 0.0, 0.0],
                ..DeviceState::default()
            }));
            while pose_out.try_recv().is_ok() {}
            r
        })
    });
}

/// A stepper that takes 20 ms for every call, to show the servo loop does not wait.
struct Slow(CpuStepper);

impl Stepper for Slow {
    fn backend_name(&self) -> String {
        "slow".into()
    }
    fn model(&self) -> &Model {
        self.0.model()
    }
    fn time_s(&self) -> f64 {
        self.0.time_s()
    }
    fn step_count(&self) -> u64 {
        self.0.step_count()
    }
    fn step_s(&self) -> f64 {
        self.0.step_s()
    }
    fn advance(&mut self, steps: u64) -> rheotouch::Result<()> {
        std::thread::sleep(std::time::Duration::from_millis(20));
        self.0.advance(steps)
    }
    fn advance_sampled(&mut self, steps: u64) -> rheotouch::Result<()> {
        std::thread::sleep(std::time::Duration::from_millis(20));
        self.0.advance_sampled(steps)
    }
    fn poll_samples(&mut self) -> rheotouch::Result<Vec<Sample>> {
        self.0.poll_samples()
    }
    fn finish(&mut self) -> rheotouch::Result<()> {
        self.0.finish()
    }
    fn latest_sample(&mut self) -> rheotouch::Result<Option<Sample>> {
        self.0.latest_sample()
    }
    fn set_tool_state(&mut self, tool: usize, state: Option<rheotouch::stepper::ToolState>) {
        self.0.set_tool_state(tool, state)
    }
    fn positions_m(&mut self) -> rheotouch::Result<Vec<[f64; 3]>> {
        self.0.positions_m()
    }
    fn velocities_m_s(&mut self) -> rheotouch::Result<Vec<[f64; 3]>> {
        self.0.velocities_m_s()
    }
    fn set_live_parameters(&mut self, p: &rheotouch::LiveParams) -> rheotouch::Result<()> {
        self.0.set_live_parameters(p)
    }
}

/// A servo session of 0.6 s (wall clock) against physics slowed to 1/20 of real time:
/// the loop must keep its 1 kHz, since it never waits on the physics. Printed, not
/// asserted (a timing claim belongs here, not in a test): `achieved_rate_hz` near 1000 and
/// `physics_updates_per_s` under 60.
fn servo_rate_with_slow_physics(c: &mut Criterion) {
    let mut scene = Scene::default_scene();
    scene.simulation.duration = 1.0;
    scene.haptic = Some(rheotouch::scene::HapticSpec {
        max_lag: Some(5.0),
        ..Default::default()
    });
    let setup = HapticSetup::new(&scene, &DeviceSpecs::phantom_touch()).unwrap();
    let mut group = c.benchmark_group("servo_session");
    group.sample_size(10);
    group.bench_function("slow_physics_0.6s", |b| {
        b.iter(|| {
            let device =
                ScriptedDevice::replaying_tool(&scene, &setup, DeviceSpecs::phantom_touch());
            let slow = Box::new(Slow(CpuStepper::new(Model::from_scene(&scene).unwrap())));
            let report = run_session(
                slow,
                Box::new(device),
                &setup,
                Some(0.6),
                Arc::new(AtomicBool::new(false)),
                false,
            )
            .unwrap();
            let st = &report.stats;
            eprintln!(
                "servo with physics at 1/20 real time: {:.0} Hz achieved, {:.0} physics \
                 updates/s, {} overruns, fault {:?}",
                st.achieved_rate_hz, st.physics_updates_per_s, st.overruns, st.fault
            );
        })
    });
    group.finish();
}

criterion_group!(benches, servo_tick, servo_rate_with_slow_physics);
criterion_main!(benches);
