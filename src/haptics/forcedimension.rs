//! Force Dimension devices (omega, sigma, delta, lambda; the Novint Falcon through the
//! same SDK) through the SDK's `libdhd`, loaded at run time with libloading (`libdhd.so`,
//! `--libdhd PATH` or `RHEOTOUCH_LIBDHD`), so that rheotouch builds and runs without it.
//!
//! The SDK works in SI units and in the device's own frame: positions in m, velocities in
//! m/s (`dhdGetLinearVelocity`, the SDK's estimate), forces in N and torques in N*m; the
//! wrist's orientation is a rotation matrix (`dhdGetOrientationFrame`, rows of
//! `double[3][3]`), read where the device has a wrist (`dhdHasWrist`); buttons are the
//! bit mask of `dhdGetButtonMask` (bit 0 is button 1). A device with an actuated wrist
//! (`dhdHasActiveWrist`) is sent force and torque with `dhdSetForceAndTorque`, any other
//! the force alone with `dhdSetForce`: a 3-DoF device never gets a torque call. The
//! gripper of an omega.7 or sigma.7 is left alone: no gripper force is commanded and its
//! opening is not read. Every call that returns a negative value is an error with the
//! SDK's own text (`dhdErrorGetLastStr`). The specs come from [`specs_for`]: a table by
//! system type (`dhdGetSystemType`), lowered to the SDK's force limit where one is set
//! (`dhdGetMaxForce` positive).

use std::ffi::{CStr, c_char, c_int, c_uint};
use std::time::Instant;

use super::device::{DeviceSpecs, DeviceState, HapticDevice, Wrench};
use crate::error::{Error, Result};

/// The entry points used, resolved once.
struct DhdApi {
    _lib: libloading::Library,
    open: unsafe extern "C" fn() -> c_int,
    open_id: unsafe extern "C" fn(c_char) -> c_int,
    close: unsafe extern "C" fn(c_char) -> c_int,
    enable_force: unsafe extern "C" fn(bool, c_char) -> c_int,
    system_type: unsafe extern "C" fn(c_char) -> c_int,
    system_name: unsafe extern "C" fn(c_char) -> *const c_char,
    error_last: unsafe extern "C" fn() -> *const c_char,
    has_wrist: unsafe extern "C" fn(c_char) -> bool,
    has_active_wrist: unsafe extern "C" fn(c_char) -> bool,
    max_force: unsafe extern "C" fn(c_char) -> f64,
    position: unsafe extern "C" fn(*mut f64, *mut f64, *mut f64, c_char) -> c_int,
    velocity: unsafe extern "C" fn(*mut f64, *mut f64, *mut f64, c_char) -> c_int,
    orientation: unsafe extern "C" fn(*mut [[f64; 3]; 3], c_char) -> c_int,
    buttons: unsafe extern "C" fn(c_char) -> c_uint,
    set_force: unsafe extern "C" fn(f64, f64, f64, c_char) -> c_int,
    set_force_and_torque: unsafe extern "C" fn(f64, f64, f64, f64, f64, f64, c_char) -> c_int,
}

impl DhdApi {
    fn load(path: &str) -> Result<DhdApi> {
        let lib = super::device::load_library(
            path,
            "Force Dimension",
            "install the Force Dimension SDK (libdhd.so) and give --libdhd PATH or set RHEOTOUCH_LIBDHD, or use --device scripted",
        )?;
        macro_rules! sym {
            ($name:literal) => {
                // SAFETY: the symbol has the signature of the Force Dimension DHD API.
                unsafe {
                    super::device::symbol(&lib, $name, path, "a Force Dimension DHD library")
                }?
            };
        }
        Ok(DhdApi {
            open: sym!(b"dhdOpen\0"),
            open_id: sym!(b"dhdOpenID\0"),
            close: sym!(b"dhdClose\0"),
            enable_force: sym!(b"dhdEnableForce\0"),
            system_type: sym!(b"dhdGetSystemType\0"),
            system_name: sym!(b"dhdGetSystemName\0"),
            error_last: sym!(b"dhdErrorGetLastStr\0"),
            has_wrist: sym!(b"dhdHasWrist\0"),
            has_active_wrist: sym!(b"dhdHasActiveWrist\0"),
            max_force: sym!(b"dhdGetMaxForce\0"),
            position: sym!(b"dhdGetPosition\0"),
            velocity: sym!(b"dhdGetLinearVelocity\0"),
            orientation: sym!(b"dhdGetOrientationFrame\0"),
            buttons: sym!(b"dhdGetButtonMask\0"),
            set_force: sym!(b"dhdSetForce\0"),
            set_force_and_torque: sym!(b"dhdSetForceAndTorque\0"),
            _lib: lib,
        })
    }

    /// The SDK's text for its last error.
    fn last_error(&self) -> String {
        // SAFETY: dhdErrorGetLastStr returns a static, NUL-terminated string (or null).
        let p = unsafe { (self.error_last)() };
        if p.is_null() {
            return "no error text".into();
        }
        // SAFETY: non-null, NUL-terminated, owned by the SDK.
        unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
    }
}

/// What rheotouch assumes of a Force Dimension system type: the vendor's nominal figures
/// (peak force, N; stiffness the device renders, N/m; the translation workspace as the
/// box around its cylinder, m; peak torque of an actuated wrist, N*m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SystemFigures {
    /// The SDK's system type (`DHD_DEVICE_*`).
    pub system_type: i32,
    /// Its name.
    pub name: &'static str,
    /// Peak force, N.
    pub max_force_n: f64,
    /// Renderable stiffness, N/m.
    pub stiffness_n_per_m: f64,
    /// Workspace diameter and height, m.
    pub workspace_m: [f64; 2],
    /// Peak torque, N*m (0: no actuated wrist).
    pub max_torque_n_m: f64,
}

/// The system types rheotouch knows (Force Dimension's data sheets; the Falcon's from
/// Novint's): omega.3/6/7 (right and left), delta.3/6, sigma.7 (right and left), Falcon.
pub const SYSTEMS: [SystemFigures; 10] = {
    const fn s(
        system_type: i32,
        name: &'static str,
        max_force_n: f64,
        stiffness_n_per_m: f64,
        workspace_m: [f64; 2],
        max_torque_n_m: f64,
    ) -> SystemFigures {
        SystemFigures {
            system_type,
            name,
            max_force_n,
            stiffness_n_per_m,
            workspace_m,
            max_torque_n_m,
        }
    }
    [
        s(33, "omega.3", 12.0, 14_500.0, [0.160, 0.110], 0.0),
        s(34, "omega.6", 12.0, 14_500.0, [0.160, 0.110], 0.0),
        s(36, "omega.6 (left)", 12.0, 14_500.0, [0.160, 0.110], 0.0),
        s(35, "omega.7", 12.0, 14_500.0, [0.160, 0.110], 0.0),
        s(37, "omega.7 (left)", 12.0, 14_500.0, [0.160, 0.110], 0.0),
        s(63, "delta.3", 20.0, 14_500.0, [0.400, 0.260], 0.0),
        s(64, "delta.6", 20.0, 14_500.0, [0.400, 0.260], 0.15),
        s(104, "sigma.7", 20.0, 14_500.0, [0.190, 0.130], 0.4),
        s(105, "sigma.7 (left)", 20.0, 14_500.0, [0.190, 0.130], 0.4),
        s(60, "Novint Falcon", 8.9, 1_000.0, [0.102, 0.102], 0.0),
    ]
};

/// The specs for system type `system_type` named `name` by the SDK, with an actuated wrist
/// or not, under the SDK's force limit `sdk_limit_n` (ignored unless positive). A type not
/// in [`SYSTEMS`] gets conservative figures: 3 N, 1000 N/m, a 10 cm cube, and torque
/// only up to 0.1 N*m where it has an actuated wrist.
pub fn specs_for(
    system_type: i32,
    name: &str,
    active_wrist: bool,
    sdk_limit_n: f64,
) -> DeviceSpecs {
    let known = SYSTEMS.iter().find(|s| s.system_type == system_type);
    let f = known.copied().unwrap_or(SystemFigures {
        system_type,
        name: "unknown Force Dimension system",
        max_force_n: 3.0,
        stiffness_n_per_m: 1000.0,
        workspace_m: [0.1, 0.1],
        max_torque_n_m: 0.1,
    });
    let mut max_force_n = f.max_force_n;
    if sdk_limit_n.is_finite() && sdk_limit_n > 0.0 {
        max_force_n = max_force_n.min(sdk_limit_n);
    }
    let (r, h) = (0.5 * f.workspace_m[0], 0.5 * f.workspace_m[1]);
    DeviceSpecs {
        name: format!("Force Dimension {name} (system type {system_type})"),
        max_force_n,
        max_continuous_force_n: max_force_n,
        max_stiffness_n_per_m: f.stiffness_n_per_m,
        workspace_m: [[-r, -r, -h], [r, r, h]],
        max_torque_n_m: if active_wrist { f.max_torque_n_m } else { 0.0 },
    }
}

/// A Force Dimension device through libdhd.
pub struct ForceDimensionDevice {
    path: String,
    want_id: Option<i8>,
    api: Option<DhdApi>,
    id: i8,
    specs: DeviceSpecs,
    wrist: bool,
    start: Instant,
}

impl ForceDimensionDevice {
    /// A device to be opened through the DHD library at `path` (default `libdhd.so`, or
    /// `RHEOTOUCH_LIBDHD`): the first device found, or device `id` (0, 1, ...).
    pub fn new(path: Option<String>, id: Option<u8>) -> Result<ForceDimensionDevice> {
        let want_id = match id {
            Some(i) if i < 8 => Some(i as i8),
            Some(i) => {
                return Err(Error::invalid(
                    "--device-id",
                    format!("{i}: the SDK numbers devices 0 to 7"),
                ));
            }
            None => None,
        };
        let path = path
            .or_else(|| std::env::var("RHEOTOUCH_LIBDHD").ok())
            .unwrap_or_else(|| "libdhd.so".into());
        Ok(ForceDimensionDevice {
            path,
            want_id,
            api: None,
            id: -1,
            specs: specs_for(0, "device", false, 0.0),
            wrist: false,
            start: Instant::now(),
        })
    }

    fn api(&self) -> Result<&DhdApi> {
        self.api
            .as_ref()
            .ok_or_else(|| Error::Device("the Force Dimension device is not open".into()))
    }

    /// An error of `call` on this device, with the SDK's text.
    fn fail(&self, api: &DhdApi, call: &str) -> Error {
        Error::Device(format!(
            "{} (device {}): {call} failed: {}",
            self.specs.name,
            self.id,
            api.last_error()
        ))
    }

    fn check(&self, api: &DhdApi, code: c_int, call: &str) -> Result<()> {
        if code < 0 {
            Err(self.fail(api, call))
        } else {
            Ok(())
        }
    }
}

/// The rotation of a row-major 3 x 3 matrix as a unit quaternion `[w, x, y, z]`; `None`
/// when it is not a rotation.
pub fn rotation_of_rows(m: &[[f64; 3]; 3]) -> Option<[f64; 4]> {
    // Column-major 4 x 4 with the same rotation, as OpenHaptics gives it.
    let mut t = [0.0f64; 16];
    for (i, row) in m.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            t[4 * j + i] = *v;
        }
    }
    t[15] = 1.0;
    super::openhaptics::rotation_of(&t)
}

impl HapticDevice for ForceDimensionDevice {
    fn specs(&self) -> DeviceSpecs {
        self.specs.clone()
    }

    fn open(&mut self) -> Result<()> {
        let api = DhdApi::load(&self.path)?;
        // SAFETY (all calls below): the DHD API with the device the SDK returned.
        let id = match self.want_id {
            Some(i) => unsafe { (api.open_id)(i as c_char) },
            None => unsafe { (api.open)() },
        };
        if id < 0 {
            return Err(Error::Device(format!(
                "cannot open a Force Dimension device{} through {:?}: {}",
                self.want_id.map(|i| format!(" {i}")).unwrap_or_default(),
                self.path,
                api.last_error()
            )));
        }
        self.id = id as i8;
        let c = self.id as c_char;
        let system = unsafe { (api.system_type)(c) };
        let name_ptr = unsafe { (api.system_name)(c) };
        let name = if name_ptr.is_null() {
            "device".to_string()
        } else {
            unsafe { CStr::from_ptr(name_ptr) }
                .to_string_lossy()
                .into_owned()
        };
        let active = unsafe { (api.has_active_wrist)(c) };
        self.wrist = unsafe { (api.has_wrist)(c) };
        let limit = unsafe { (api.max_force)(c) };
        self.specs = specs_for(system, &name, active, limit);
        let enabled = unsafe { (api.enable_force)(true, c) };
        if let Err(e) = self.check(&api, enabled, "dhdEnableForce") {
            unsafe { (api.close)(c) };
            return Err(e);
        }
        self.api = Some(api);
        self.start = Instant::now();
        Ok(())
    }

    fn read(&mut self) -> Result<DeviceState> {
        let api = self.api()?;
        let c = self.id as c_char;
        let (mut p, mut v) = ([0.0f64; 3], [0.0f64; 3]);
        // SAFETY: the DHD API writes three doubles through the three pointers.
        let r = unsafe { (api.position)(&mut p[0], &mut p[1], &mut p[2], c) };
        self.check(api, r, "dhdGetPosition")?;
        let r = unsafe { (api.velocity)(&mut v[0], &mut v[1], &mut v[2], c) };
        self.check(api, r, "dhdGetLinearVelocity")?;
        let orientation = if self.wrist {
            let mut m = [[0.0f64; 3]; 3];
            // SAFETY: the DHD API writes a double[3][3].
            let r = unsafe { (api.orientation)(&mut m, c) };
            self.check(api, r, "dhdGetOrientationFrame")?;
            rotation_of_rows(&m)
        } else {
            None
        };
        // SAFETY: a plain query.
        let buttons = unsafe { (api.buttons)(c) };
        Ok(DeviceState {
            time_s: self.start.elapsed().as_secs_f64(),
            position_m: p,
            velocity_m_s: v,
            orientation,
            buttons,
        })
    }

    fn write_force(&mut self, force_n: [f64; 3]) -> Result<()> {
        self.write_wrench(&Wrench {
            force_n,
            torque_n_m: [0.0; 3],
        })
    }

    fn write_wrench(&mut self, w: &Wrench) -> Result<()> {
        let api = self.api()?;
        let c = self.id as c_char;
        let [fx, fy, fz] = w.force_n;
        // SAFETY: the DHD API on the open device; 0 or DHD_MOTOR_SATURATED is success.
        if self.specs.max_torque_n_m > 0.0 {
            let [tx, ty, tz] = w.torque_n_m;
            let r = unsafe { (api.set_force_and_torque)(fx, fy, fz, tx, ty, tz, c) };
            self.check(api, r, "dhdSetForceAndTorque")
        } else {
            let r = unsafe { (api.set_force)(fx, fy, fz, c) };
            self.check(api, r, "dhdSetForce")
        }
    }

    fn close(&mut self) -> Result<()> {
        let sent = if self.api.is_some() {
            self.write_wrench(&Wrench::ZERO)
        } else {
            Ok(())
        };
        if let Some(api) = self.api.take() {
            // SAFETY: the DHD API on the device opened by `open`.
            unsafe { (api.close)(self.id as c_char) };
        }
        self.id = -1;
        sent
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_follow_the_system_type_and_the_sdk_limit() {
        let s = specs_for(104, "sigma.7", true, 0.0);
        assert_eq!(s.max_force_n, 20.0);
        assert_eq!(s.max_torque_n_m, 0.4);
        assert!((s.workspace_m[1][0] - 0.095).abs() < 1e-12);
        // The SDK's limit lowers the force; a disabled (negative) one does not.
        assert_eq!(specs_for(104, "sigma.7", true, 5.0).max_force_n, 5.0);
        assert_eq!(specs_for(104, "sigma.7", true, -1.0).max_force_n, 20.0);
        // Without an actuated wrist, no torque whatever the type.
        assert_eq!(specs_for(104, "sigma.7", false, 0.0).max_torque_n_m, 0.0);
        assert_eq!(specs_for(33, "omega.3", true, 0.0).max_torque_n_m, 0.0);
        // Unknown: conservative.
        let u = specs_for(999, "new thing", false, 0.0);
        assert_eq!(u.max_force_n, 3.0);
        assert!(u.name.contains("new thing") && u.name.contains("999"));
    }

    #[test]
    fn the_orientation_frame_is_read_by_rows() {
        let (c, s) = (0.4f64.cos(), 0.4f64.sin());
        // Rows of a turn of 0.4 rad about z.
        let m = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
        let q = rotation_of_rows(&m).unwrap();
        let got = glam::DQuat::from_xyzw(q[1], q[2], q[3], q[0]);
        assert!(got.angle_between(glam::DQuat::from_rotation_z(0.4)) < 1e-12);
    }
}
