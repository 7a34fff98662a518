//! The servo tick allocates nothing and its statistics stay the same size however long
//! the session: ten simulated minutes at 1 kHz with a counting allocator.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use glam::{DQuat, DVec3};
use rheotouch::haptics::servo::{ForceMsg, PoseMsg, ServoCore};
use rheotouch::haptics::{DeviceMap, DeviceState, ServoSettings};

/// Counts this thread's allocations (other test threads do not disturb the count).
struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; the counter is a const-initialised
// thread-local `Cell`, which neither allocates nor locks.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: the caller's layout is passed on unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: as for `alloc` and `dealloc`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCATIONS.with(|c| c.get())
}

#[test]
fn servo_tick_allocates_nothing_and_its_statistics_stay_bounded() {
    let settings = ServoSettings::direct(1000.0, 3.3, 1000.0, 0.0, 10.0, 1000.0);
    let map = DeviceMap {
        scale: 1.0,
        offset_m: DVec3::ZERO,
        rotation: DQuat::IDENTITY,
        base_orientation: DQuat::IDENTITY,
    };
    let (pi, po) = std::sync::mpsc::sync_channel::<PoseMsg>(64);
    let (mut fi, fo) = triple_buffer::triple_buffer(&ForceMsg::default());
    let mut core = ServoCore::new(
        settings,
        map,
        pi,
        fo,
        Arc::new(AtomicBool::new(false)),
        false,
    );
    let memory = core.timing_memory_bytes();
    let mut run = |core: &mut ServoCore, from: u64, ticks: u64| {
        for k in from..from + ticks {
            let t = k as f64 * 1e-3;
            if k % 10 == 0 {
                fi.write(ForceMsg {
                    seq: k / 10 + 1,
                    pose: PoseMsg {
                        seq: k / 10 + 1,
                        time_s: t - 2e-3,
                        position_m: [1e-3 * (t.sin()), 0.0, 0.0],
                        ..Default::default()
                    },
                    force_n: [0.5 * t.sin(), 0.0, 0.0],
                    sim_time_s: t,
                    steps: k,
                    ..Default::default()
                });
            }
            while po.try_recv().is_ok() {}
            let state = DeviceState {
                time_s: t,
                position_m: [1e-3 * t.sin(), 0.0, 0.0],
                ..Default::default()
            };
            let (f, go_on) = core.tick(Ok(state));
            let f = f.force_n;
            assert!(go_on && f.iter().all(|x| x.is_finite() && x.abs() <= 3.3));
        }
    };
    // Warm up (the channel's and the buffers' first use), then count.
    run(&mut core, 0, 1000);
    let before = allocations();
    run(&mut core, 1000, 600_000);
    let during = allocations() - before;
    assert_eq!(
        during, 0,
        "the servo tick allocated {during} times in 600 000 ticks"
    );
    assert_eq!(core.timing_memory_bytes(), memory, "the statistics grew");
    let st = core.stats();
    assert_eq!(st.ticks, 601_000);
    assert!(st.lag_p50_ms > 0.0 && st.lag_max_ms.is_finite(), "{st:?}");
}
