//! The PHANToM / Geomagic Touch through the OpenHaptics HD API, loaded at run time with
//! libloading (`libHD.so`, or the path in `RHEOTOUCH_LIBHD`), so that rheotouch builds and
//! runs without it. The servo loop runs on HD's own scheduler as OpenHaptics intends:
//! `hdInitDevice`, `hdEnable(HD_FORCE_OUTPUT)`, `hdScheduleAsynchronous` at the highest
//! priority, `hdStartScheduler`; each callback is `hdBeginFrame`, `hdGetDoublev` of the
//! position and velocity, the tick, `hdSetDoublev(HD_CURRENT_FORCE)`, `hdEndFrame`, errors
//! through `hdGetError`. The stylus orientation comes from `HD_CURRENT_TRANSFORM` (the
//! rotation part of its column-major 4 x 4 matrix); a device that reports 6 output degrees
//! of freedom (`HD_OUTPUT_DOF`) also gets the torque (`HD_CURRENT_TORQUE`), bounded by
//! `HD_NOMINAL_MAX_TORQUE_FORCE`. OpenHaptics works in millimetres: positions and
//! velocities are converted to metres, stiffness from N/mm to N/m and torques from N*mm to
//! N*m at this boundary.

use std::ffi::{c_char, c_void};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use super::device::{DeviceSpecs, DeviceState, HapticDevice, Tick, Wrench};
use crate::error::{Error, Result};

const HD_DEFAULT_DEVICE: *const c_char = std::ptr::null();
const HD_INVALID_HANDLE: u32 = 0xFFFF_FFFF;
const HD_SUCCESS: u32 = 0;
const HD_CALLBACK_DONE: u32 = 0;
const HD_CALLBACK_CONTINUE: u32 = 1;
const HD_MAX_SCHEDULER_PRIORITY: u16 = 0xFFFF;
const HD_FORCE_OUTPUT: u32 = 0x4000;
const HD_CURRENT_BUTTONS: u32 = 0x2000;
const HD_CURRENT_POSITION: u32 = 0x2050;
const HD_CURRENT_VELOCITY: u32 = 0x2051;
const HD_CURRENT_TRANSFORM: u32 = 0x2052;
const HD_CURRENT_FORCE: u32 = 0x2700;
const HD_CURRENT_TORQUE: u32 = 0x2701;
const HD_OUTPUT_DOF: u32 = 0x2554;
const HD_NOMINAL_MAX_TORQUE_FORCE: u32 = 0x2622;
const HD_USABLE_WORKSPACE_DIMENSIONS: u32 = 0x2551;
const HD_NOMINAL_MAX_STIFFNESS: u32 = 0x2602;
const HD_NOMINAL_MAX_FORCE: u32 = 0x2603;
const HD_NOMINAL_MAX_CONTINUOUS_FORCE: u32 = 0x2604;

/// `HDErrorInfo`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
struct HdErrorInfo {
    error_code: u32,
    internal_error_code: i32,
    hhd: u32,
}

type Callback = extern "C" fn(*mut c_void) -> u32;

/// The entry points used, resolved once.
struct HdApi {
    _lib: libloading::Library,
    init_device: unsafe extern "C" fn(*const c_char) -> u32,
    disable_device: unsafe extern "C" fn(u32),
    enable: unsafe extern "C" fn(u32),
    get_error: unsafe extern "C" fn() -> HdErrorInfo,
    schedule_asynchronous: unsafe extern "C" fn(Callback, *mut c_void, u16) -> u64,
    unschedule: unsafe extern "C" fn(u64),
    start_scheduler: unsafe extern "C" fn(),
    stop_scheduler: unsafe extern "C" fn(),
    begin_frame: unsafe extern "C" fn(u32),
    end_frame: unsafe extern "C" fn(u32),
    get_doublev: unsafe extern "C" fn(u32, *mut f64),
    get_integerv: unsafe extern "C" fn(u32, *mut i32),
    set_doublev: unsafe extern "C" fn(u32, *const f64),
}

impl HdApi {
    fn load(path: &str) -> Result<HdApi> {
        let lib = super::device::load_library(
            path,
            "OpenHaptics",
            "install OpenHaptics (libHD.so) or set RHEOTOUCH_LIBHD to its path, or use --device scripted",
        )?;
        macro_rules! sym {
            ($name:literal) => {
                // SAFETY: the symbol has the signature of the OpenHaptics HD API.
                unsafe { super::device::symbol(&lib, $name, path, "an OpenHaptics HD library") }?
            };
        }
        Ok(HdApi {
            init_device: sym!(b"hdInitDevice\0"),
            disable_device: sym!(b"hdDisableDevice\0"),
            enable: sym!(b"hdEnable\0"),
            get_error: sym!(b"hdGetError\0"),
            schedule_asynchronous: sym!(b"hdScheduleAsynchronous\0"),
            unschedule: sym!(b"hdUnschedule\0"),
            start_scheduler: sym!(b"hdStartScheduler\0"),
            stop_scheduler: sym!(b"hdStopScheduler\0"),
            begin_frame: sym!(b"hdBeginFrame\0"),
            end_frame: sym!(b"hdEndFrame\0"),
            get_doublev: sym!(b"hdGetDoublev\0"),
            get_integerv: sym!(b"hdGetIntegerv\0"),
            set_doublev: sym!(b"hdSetDoublev\0"),
            _lib: lib,
        })
    }

    /// The pending HD error, if any.
    fn error(&self, during: &str) -> Result<()> {
        // SAFETY: hdGetError takes nothing and returns a plain struct.
        let e = unsafe { (self.get_error)() };
        if e.error_code == HD_SUCCESS {
            Ok(())
        } else {
            Err(Error::Device(format!(
                "OpenHaptics error 0x{:04x} (internal {}) during {during}",
                e.error_code, e.internal_error_code
            )))
        }
    }
}

/// A PHANToM / Touch through OpenHaptics.
pub struct OpenHapticsDevice {
    path: String,
    api: Option<HdApi>,
    handle: u32,
    specs: DeviceSpecs,
    start: Instant,
}

impl OpenHapticsDevice {
    /// A device to be opened through the HD library at `path` (default `libHD.so`, or
    /// `RHEOTOUCH_LIBHD`).
    pub fn new(path: Option<String>) -> OpenHapticsDevice {
        let path = path
            .or_else(|| std::env::var("RHEOTOUCH_LIBHD").ok())
            .unwrap_or_else(|| "libHD.so".into());
        OpenHapticsDevice {
            path,
            api: None,
            handle: HD_INVALID_HANDLE,
            specs: DeviceSpecs::phantom_touch(),
            start: Instant::now(),
        }
    }

    fn api(&self) -> Result<&HdApi> {
        self.api
            .as_ref()
            .ok_or_else(|| Error::Device("the OpenHaptics device is not open".into()))
    }

    fn get3(api: &HdApi, what: u32) -> [f64; 3] {
        let mut v = [0.0f64; 3];
        // SAFETY: the HD API writes three doubles for position and velocity.
        unsafe { (api.get_doublev)(what, v.as_mut_ptr()) };
        v
    }

    /// The stylus orientation from `HD_CURRENT_TRANSFORM` (`[w, x, y, z]`); `None` when
    /// the matrix is not a rotation.
    fn orientation(api: &HdApi) -> Option<[f64; 4]> {
        let mut m = [0.0f64; 16];
        // SAFETY: the HD API writes sixteen doubles for the transform.
        unsafe { (api.get_doublev)(HD_CURRENT_TRANSFORM, m.as_mut_ptr()) };
        rotation_of(&m)
    }

    /// Sets the force and, for a device with torque output (`torque`), the torque (N*m,
    /// sent in N*mm), inside a frame.
    fn set_wrench(api: &HdApi, w: &Wrench, torque: bool) {
        // SAFETY: the HD API reads three doubles each.
        unsafe { (api.set_doublev)(HD_CURRENT_FORCE, w.force_n.as_ptr()) };
        if torque {
            let mnm = w.torque_n_m.map(|c| c * 1e3);
            unsafe { (api.set_doublev)(HD_CURRENT_TORQUE, mnm.as_ptr()) };
        }
    }
}

/// The rotation part of a column-major 4 x 4 transform as a unit quaternion `[w, x, y,
/// z]`; `None` when it is not a rotation (to 1e-3) or not finite.
pub fn rotation_of(m: &[f64; 16]) -> Option<[f64; 4]> {
    let r = glam::DMat3::from_cols(
        glam::DVec3::new(m[0], m[1], m[2]),
        glam::DVec3::new(m[4], m[5], m[6]),
        glam::DVec3::new(m[8], m[9], m[10]),
    );
    let ortho = (r.transpose() * r - glam::DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .all(|c| c.abs() < 1e-3);
    if !r.is_finite() || !ortho || r.determinant() <= 0.0 {
        return None;
    }
    Some(crate::keyframes::wxyz(
        glam::DQuat::from_mat3(&r).normalize(),
    ))
}

/// What the scheduler callback needs.
struct Frame<'a, 'b> {
    api: &'a HdApi,
    handle: u32,
    start: Instant,
    tick: &'a mut Tick<'b>,
    done: &'a AtomicBool,
    error: Option<Error>,
    /// The device has torque output.
    torque: bool,
}

/// One servo period on HD's scheduler thread.
extern "C" fn servo_callback(user: *mut c_void) -> u32 {
    // SAFETY: `user` is the `Frame` that `serve` keeps alive until the scheduler stopped.
    let f = unsafe { &mut *(user as *mut Frame) };
    let api = f.api;
    // SAFETY (all calls below): the HD API inside a frame of the current device.
    unsafe { (api.begin_frame)(f.handle) };
    let pos = OpenHapticsDevice::get3(api, HD_CURRENT_POSITION);
    let vel = OpenHapticsDevice::get3(api, HD_CURRENT_VELOCITY);
    let orientation = OpenHapticsDevice::orientation(api);
    let mut buttons = 0i32;
    unsafe { (api.get_integerv)(HD_CURRENT_BUTTONS, &mut buttons) };
    let reading = api.error("reading the device").map(|_| DeviceState {
        time_s: f.start.elapsed().as_secs_f64(),
        position_m: pos.map(|c| c * 1e-3),
        velocity_m_s: vel.map(|c| c * 1e-3),
        orientation,
        buttons: buttons as u32,
    });
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| (f.tick)(reading)));
    let (w, go_on) = match outcome {
        Ok((w, true)) if w.is_finite() => (w, true),
        // The last frame (or a bad force) leaves the device at zero force and torque.
        _ => (Wrench::ZERO, false),
    };
    OpenHapticsDevice::set_wrench(api, &w, f.torque);
    unsafe { (api.end_frame)(f.handle) };
    if let Err(e) = api.error("sending the force") {
        // Leave the device at zero force and torque.
        unsafe { (api.begin_frame)(f.handle) };
        OpenHapticsDevice::set_wrench(api, &Wrench::ZERO, f.torque);
        unsafe { (api.end_frame)(f.handle) };
        f.error = Some(e);
        f.done.store(true, Ordering::Release);
        return HD_CALLBACK_DONE;
    }
    if go_on {
        HD_CALLBACK_CONTINUE
    } else {
        f.done.store(true, Ordering::Release);
        HD_CALLBACK_DONE
    }
}

impl HapticDevice for OpenHapticsDevice {
    fn specs(&self) -> DeviceSpecs {
        self.specs.clone()
    }

    fn open(&mut self) -> Result<()> {
        let api = HdApi::load(&self.path)?;
        // SAFETY: the HD API; HD_DEFAULT_DEVICE is the null configuration name.
        let handle = unsafe { (api.init_device)(HD_DEFAULT_DEVICE) };
        api.error("hdInitDevice")?;
        if handle == HD_INVALID_HANDLE {
            return Err(Error::Device("hdInitDevice returned no device".into()));
        }
        unsafe { (api.enable)(HD_FORCE_OUTPUT) };
        api.error("hdEnable(HD_FORCE_OUTPUT)")?;
        let mut one = 0.0f64;
        let mut ws = [0.0f64; 6];
        let mut get1 = |what: u32| {
            unsafe { (api.get_doublev)(what, &mut one) };
            one
        };
        let max_force = get1(HD_NOMINAL_MAX_FORCE);
        let continuous = get1(HD_NOMINAL_MAX_CONTINUOUS_FORCE);
        let stiffness_n_per_mm = get1(HD_NOMINAL_MAX_STIFFNESS);
        unsafe { (api.get_doublev)(HD_USABLE_WORKSPACE_DIMENSIONS, ws.as_mut_ptr()) };
        api.error("reading the device's specifications")?;
        let mut dof = 0i32;
        unsafe { (api.get_integerv)(HD_OUTPUT_DOF, &mut dof) };
        // A device that does not answer has no torque output.
        let max_torque_n_m = if api.error("HD_OUTPUT_DOF").is_ok() && dof >= 6 {
            let mut t = 0.0f64;
            unsafe { (api.get_doublev)(HD_NOMINAL_MAX_TORQUE_FORCE, &mut t) };
            match api.error("HD_NOMINAL_MAX_TORQUE_FORCE") {
                Ok(()) if t.is_finite() && t > 0.0 => t * 1e-3,
                _ => 0.0,
            }
        } else {
            0.0
        };
        let d = DeviceSpecs::phantom_touch();
        let pick = |v: f64, default: f64| if v.is_finite() && v > 0.0 { v } else { default };
        self.specs = DeviceSpecs {
            name: format!("OpenHaptics device ({})", self.path),
            max_force_n: pick(max_force, d.max_force_n),
            max_continuous_force_n: pick(continuous, d.max_continuous_force_n),
            max_stiffness_n_per_m: pick(stiffness_n_per_mm * 1e3, d.max_stiffness_n_per_m),
            workspace_m: if ws.iter().all(|v| v.is_finite()) && ws[3] > ws[0] {
                [
                    [ws[0] * 1e-3, ws[1] * 1e-3, ws[2] * 1e-3],
                    [ws[3] * 1e-3, ws[4] * 1e-3, ws[5] * 1e-3],
                ]
            } else {
                d.workspace_m
            },
            max_torque_n_m,
        };
        self.handle = handle;
        self.api = Some(api);
        self.start = Instant::now();
        Ok(())
    }

    fn read(&mut self) -> Result<DeviceState> {
        let api = self.api()?;
        unsafe { (api.begin_frame)(self.handle) };
        let pos = Self::get3(api, HD_CURRENT_POSITION);
        let vel = Self::get3(api, HD_CURRENT_VELOCITY);
        let orientation = Self::orientation(api);
        let mut buttons = 0i32;
        unsafe { (api.get_integerv)(HD_CURRENT_BUTTONS, &mut buttons) };
        unsafe { (api.end_frame)(self.handle) };
        api.error("reading the device")?;
        Ok(DeviceState {
            time_s: self.start.elapsed().as_secs_f64(),
            position_m: pos.map(|c| c * 1e-3),
            velocity_m_s: vel.map(|c| c * 1e-3),
            orientation,
            buttons: buttons as u32,
        })
    }

    fn write_force(&mut self, force_n: [f64; 3]) -> Result<()> {
        self.write_wrench(&Wrench {
            force_n,
            torque_n_m: [0.0; 3],
        })
    }

    fn write_wrench(&mut self, w: &Wrench) -> Result<()> {
        let torque = self.specs.max_torque_n_m > 0.0;
        let api = self.api()?;
        unsafe { (api.begin_frame)(self.handle) };
        Self::set_wrench(api, w, torque);
        unsafe { (api.end_frame)(self.handle) };
        api.error("sending a force")
    }

    fn close(&mut self) -> Result<()> {
        if let Some(api) = &self.api {
            // SAFETY: the HD API on the device opened by `open`.
            unsafe { (api.disable_device)(self.handle) };
        }
        self.api = None;
        self.handle = HD_INVALID_HANDLE;
        Ok(())
    }

    fn serve(&mut self, _rate_hz: f64, tick: &mut Tick<'_>) -> Result<()> {
        let handle = self.handle;
        let start = self.start;
        let torque = self.specs.max_torque_n_m > 0.0;
        let api = self.api()?;
        let done = AtomicBool::new(false);
        let mut frame = Frame {
            api,
            handle,
            start,
            tick,
            done: &done,
            error: None,
            torque,
        };
        let user = &mut frame as *mut Frame as *mut c_void;
        // SAFETY: `frame` outlives the callback: the scheduler is stopped and the callback
        // unscheduled before `frame` goes out of scope.
        let id =
            unsafe { (api.schedule_asynchronous)(servo_callback, user, HD_MAX_SCHEDULER_PRIORITY) };
        api.error("hdScheduleAsynchronous")?;
        unsafe { (api.start_scheduler)() };
        if let Err(e) = api.error("hdStartScheduler") {
            unsafe { (api.unschedule)(id) };
            return Err(e);
        }
        while !done.load(Ordering::Acquire) {
            std::thread::sleep(Duration::from_millis(1));
        }
        unsafe {
            (api.stop_scheduler)();
            (api.unschedule)(id);
        }
        match frame.error.take() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::rotation_of;

    #[test]
    fn the_transform_gives_the_stylus_rotation() {
        let (c, s) = (0.3f64.cos(), 0.3f64.sin());
        // Column-major, a turn of 0.3 rad about z and a translation (ignored).
        let m = [
            c, s, 0.0, 0.0, -s, c, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 5.0, 6.0, 7.0, 1.0,
        ];
        let q = rotation_of(&m).unwrap();
        let want = glam::DQuat::from_rotation_z(0.3);
        let got = glam::DQuat::from_xyzw(q[1], q[2], q[3], q[0]);
        assert!(got.angle_between(want) < 1e-12);
        // Not a rotation: scaled, mirrored, zero.
        let mut scaled = m;
        scaled[0] *= 2.0;
        assert!(rotation_of(&scaled).is_none());
        let mut mirrored = m;
        mirrored[10] = -1.0;
        assert!(rotation_of(&mirrored).is_none());
        assert!(rotation_of(&[0.0; 16]).is_none());
    }
}
