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
    /// Peak torque it can output, N*m; 0 for a device without torque output (3-DoF force
    /// feedback, as the Touch): the servo loop then sends no torque.
    pub max_torque_n_m: f64,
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
            max_torque_n_m: 0.0,
        }
    }
}

/// What the servo loop sends each period: a force and, for a device with torque output, a
/// torque (device frame).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Wrench {
    /// Force, N.
    pub force_n: [f64; 3],
    /// Torque, N*m (zero for a device without torque output).
    pub torque_n_m: [f64; 3],
}

impl Wrench {
    /// Zero force and torque.
    pub const ZERO: Wrench = Wrench {
        force_n: [0.0; 3],
        torque_n_m: [0.0; 3],
    };

    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.force_n
            .iter()
            .chain(&self.torque_n_m)
            .all(|c| c.is_finite())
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
    /// Stylus orientation in the device frame (stylus frame to device, quaternion `[w, x,
    /// y, z]`), where the device reports one (`None`: the tool keeps its keyframed
    /// orientation).
    pub orientation: Option<[f64; 4]>,
    /// Buttons held, one bit each (bit 0 is button 1).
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
/// reading (or the device's error), it returns the force and torque to send (device
/// frame) and whether to go on.
pub type Tick<'a> = dyn FnMut(Result<DeviceState>) -> (Wrench, bool) + Send + 'a;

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
    /// Sends a force and a torque (device frame; clamped and checked). The default sends
    /// the force alone: a device without torque output ([`DeviceSpecs::max_torque_n_m`]
    /// 0) is never given a torque.
    fn write_wrench(&mut self, w: &Wrench) -> Result<()> {
        self.write_force(w.force_n)
    }
    /// Sends zero force and closes the device.
    fn close(&mut self) -> Result<()>;

    /// Takes the device's time from `clock` from now on (a session on a simulated clock;
    /// see [`super::clock`]). Real devices keep their own and ignore it.
    fn use_clock(&mut self, _clock: std::sync::Arc<dyn super::clock::Clock>) {}

    /// Runs `tick` once per period of `rate_hz` until it returns `false`, sending each
    /// force and torque it returns. The default paces a loop on the calling thread against absolute
    /// deadlines (sleep until [`SPIN_US`] before, then spin), reading before and writing
    /// after each tick; a device with its own scheduler (OpenHaptics) runs the ticks on it.
    /// A zero force and torque are sent last.
    fn serve(&mut self, rate_hz: f64, tick: &mut Tick<'_>) -> Result<()> {
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let spin = Duration::from_micros(SPIN_US);
        precise_sleeps();
        let mut deadline = Instant::now() + period;
        loop {
            let state = self.read();
            let (wrench, go_on) = tick(state);
            let sent = self.write_wrench(&wrench);
            if !go_on || sent.is_err() {
                let _ = self.write_wrench(&Wrench::ZERO);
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

/// Loads a vendor's shared library at run time (libloading): `install` says what to do
/// when it is missing, after the loader's own reason.
pub(crate) fn load_library(path: &str, what: &str, install: &str) -> Result<libloading::Library> {
    // SAFETY: loading a shared library runs its initialisers; a vendor's are the
    // vendor's, the test suite's fakes have none.
    unsafe { libloading::Library::new(path) }.map_err(|e| {
        // libloading's message is "dlopen failed"; the loader's reason is its source.
        let reason = std::error::Error::source(&e).map_or(e.to_string(), |s| s.to_string());
        crate::error::Error::Device(format!(
            "cannot load the {what} library {path:?} ({reason}); {install}"
        ))
    })
}

/// The entry point `name` (NUL-terminated) of `lib`, loaded from `path`, as `T`.
///
/// # Safety
/// `T` must be the symbol's true signature.
pub(crate) unsafe fn symbol<T: Copy>(
    lib: &libloading::Library,
    name: &[u8],
    path: &str,
    what: &str,
) -> Result<T> {
    // SAFETY: the caller vouches for the signature.
    unsafe { lib.get::<T>(name) }.map(|s| *s).map_err(|e| {
        crate::error::Error::Device(format!(
            "{path:?} has no {}: not {what} ({e})",
            String::from_utf8_lossy(&name[..name.len().saturating_sub(1)])
        ))
    })
}
