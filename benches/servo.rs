//! Cost of one servo tick (mapping, pose hand-off, force pick-up, local model, safety):
//! the work the 1 kHz loop does besides waiting for its deadline.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use criterion::{Criterion, criterion_group, criterion_main};
use glam::{DQuat, DVec3};
use rheotouch::haptics::DeviceState;
use rheotouch::haptics::servo::{DeviceMap, ForceMsg, PoseMsg, ServoCore, ServoSettings};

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

criterion_group!(benches, servo_tick);
criterion_main!(benches);
