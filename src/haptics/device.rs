//! The haptic device abstraction, in SI units (m, m/s, N, s).

use std::time::{Duration, Instant};

use crate::error::Result;

/// What a device can do.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DeviceSpecs {
    /// Model name.
    pub name: String,
    /// Peak force, N.
    pub max_force_n: f64,
    /// Force it can hold continuously, N.
    pub max_continuous_force_n: f64,
    /// Stiffest spring it renders stably, N/m.
    pub max_stiffness_n_per_m: f64,
    /// Usable workspace, lower and upper corners in the device frame, m.
    pub workspace_m: [[f64; 3]; 2],
}

impl DeviceSpecs {
    /// A PHANToM Omni / Geomagic Touch class device: 3.3 N peak, 0.88 N continuous,
    /// 1.26 N/mm, a 160 x 120 x 70 mm workspace centred on the origin.
    pub fn phantom_touch() -> DeviceSpecs {
        DeviceSpecs {
            name: "PHANToM Omni / Touch class".into(),
            max_force_n: 3.3,
            max_continuous_force_n: 0.88,
            max_stiffness_n_per_m: 1260.0,
            workspace_m: [[-0.08, -0.06, -0.035], [0.08, 0.06, 0.035]],
        }
    }
}

/// One reading of the device.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DeviceState {
    /// Time since the device was opened, s.
    pub time_s: f64,
    /// Stylus tip position in the device frame, m.
    pub position_m: [f64; 3],
    /// Its velocity, m/s.
    pub velocity_m_s: [f64; 3],
    /// Buttons held, one bit each.
    pub buttons: u32,
}

/// The paced loop wakes this long (us) before a deadline and spins the rest.
pub const SPIN_US: u64 = 250;

/// Asks the kernel for precise sleeps on the calling thread (Linux timer slack 1 ns
/// instead of 50 us) and, where allowed (root or CAP_SYS_NICE), real-time scheduling
/// (SCHED_FIFO) so that other threads do not preempt the servo loop. Returns whether
/// real-time scheduling was granted.
pub fn precise_sleeps() -> bool {
    #[cfg(target_os = "linux")]
    // SAFETY: both calls only change the calling thread's scheduling.
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong);
        let param = libc::sched_param { sched_priority: 80 };
        libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0
    }
    #[cfg(not(target_os = "linux"))]
    false
}

/// The servo loop's body as a device drives it: called once per servo period with the
/// reading (or the device's error), it returns the force to send (N, device frame) and
/// whether to go on.
pub type Tick<'a> = dyn FnMut(Result<DeviceState>) -> ([f64; 3], bool) + Send + 'a;

/// A haptic device. The servo loop never calls it from more than one thread at a time.
pub trait HapticDevice: Send {
    /// What the device can do.
    fn specs(&self) -> DeviceSpecs;
    /// Opens the device; its clock starts here.
    fn open(&mut self) -> Result<()>;
    /// Reads the current state.
    fn read(&mut self) -> Result<DeviceState>;
    /// Sends a force, N, device frame. The caller has clamped and checked it.
    fn write_force(&mut self, force_n: [f64; 3]) -> Result<()>;
    /// Sends zero force and closes the device.
    fn close(&mut self) -> Result<()>;

    /// Takes the device's time from `clock` from now on (a session on a simulated clock;
    /// see [`super::clock`]). Real devices keep their own and ignore it.
    fn use_clock(&mut self, _clock: std::sync::Arc<dyn super::clock::Clock>) {}

    /// Runs `tick` once per period of `rate_hz` until it returns `false`, sending each force
    /// it returns. The default paces a loop on the calling thread against absolute
    /// deadlines (sleep until [`SPIN_US`] before, then spin), reading before and writing
    /// after each tick; a device with its own scheduler (OpenHaptics) runs the ticks on it.
    /// A zero force is sent last.
    fn serve(&mut self, rate_hz: f64, tick: &mut Tick<'_>) -> Result<()> {
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let spin = Duration::from_micros(SPIN_US);
        precise_sleeps();
        let mut deadline = Instant::now() + period;
        loop {
            let state = self.read();
            let (force, go_on) = tick(state);
            let sent = self.write_force(force);
            if !go_on || sent.is_err() {
                let _ = self.write_force([0.0; 3]);
                return sent;
            }
            let now = Instant::now();
            if deadline > now + spin {
                std::thread::sleep(deadline - now - spin);
            }
            while Instant::now() < deadline {
                std::hint::spin_loop();
            }
            deadline += period;
            // After an overrun, keep the phase but do not try to catch up with bursts.
            let now = Instant::now();
            if deadline + period < now {
                deadline = now + period;
            }
        }
    }
}
