//! The torque of the contact on a volume tool about its centre: a box pressed
//! into a rigid block's top face while it overhangs the block's +x edge, against the closed
//! form, on the CPU and the GPU, and through the CSV record.

mod common;

use glam::DVec3;
use rheotouch::{Model, Stepper};

/// Millimetre.
const MM: f64 = 1e-3;
/// The penalty, N/m^3.
const LAMBDA: f64 = 1e8;

/// The block (4 cm cube, every node fixed: the object stays in its rest shape) and a
/// 1 cm box tool of 1 mm voxels whose centre is `dx` (m) in from the block's +x face and
/// whose bottom is 2 mm below the top face, turned `turn` (rad) about z.
fn scene(dx: f64, turn: f64) -> rheotouch::Scene {
    let side = common::SIDE;
    let (c, s) = ((turn / 2.0).cos(), (turn / 2.0).sin());
    let tool = format!(
        "name = \"box\"\nshape = {{ kind = \"box\", size = [0.01, 0.01, 0.01] }}\n\
         keyframes = [[0.0, {x}, {y}, {z}]]\norientation = [[0.0, {c}, 0.0, 0.0, {s}]]\n\
         penalty = \"volume\"\nvoxel = 0.001\nlambda = {LAMBDA}\nmu = 1.0\n",
        x = side - dx,
        y = side / 2.0,
        z = side + 3.0 * MM,
    );
    common::block_scene(&tool, true)
}

/// The closed form for a centre `dx` in from the +x face (dx < 5 mm: the box overhangs by
/// 5 mm - dx): the overlap is a slab `(5 mm + dx) x 10 mm x 2 mm`; the volume's gradient
/// is the tool's boundary inside the object, its bottom (area `(5 + dx) x 10 mm^2`, normal
/// -z) and its -x face (10 x 2 mm^2, normal -x), so the tool is pushed along `(20, 0,
/// 10 (5 + dx) mm)` normalised with `lambda V`, at the slab's centroid, `(dx - 5 mm) / 2`
/// in x and 4 mm below the box's centre.
fn closed_form(dx: f64) -> (DVec3, DVec3) {
    let len = 5.0 * MM + dx;
    let volume = len * 10.0 * MM * 2.0 * MM;
    let grad = DVec3::new(10.0 * MM * 2.0 * MM, 0.0, len * 10.0 * MM);
    let force = LAMBDA * volume * grad.normalize();
    let r = DVec3::new(-(5.0 * MM - dx) / 2.0, 0.0, -4.0 * MM);
    (force, r.cross(force))
}

fn cpu_sample(s: &rheotouch::Scene) -> rheotouch::Sample {
    let mut st = common::stepper(s);
    st.sample().unwrap()
}

#[test]
fn a_box_pressed_off_centre_feels_the_closed_form_torque() {
    for (dx, turn) in [
        (2.0 * MM, 0.0),
        (1.0 * MM, 0.0),
        (2.0 * MM, std::f64::consts::PI),
    ] {
        let s = scene(dx, turn);
        let got = cpu_sample(&s);
        let (force, torque) = closed_form(dx);
        let f = DVec3::from_array(got.tool_force_n[0]);
        let t = DVec3::from_array(got.tool_torque_n_m[0]);
        eprintln!(
            "dx {dx} m, turn {turn}: force {f:?} N (closed form {force:?}), torque {t:?} N*m ({torque:?})"
        );
        // Voxel faces fall on the object's faces here, so the voxel count is exact; the
        // rest is f64 rounding.
        assert!(
            (f - force).length() <= 1e-9 * force.length(),
            "{f:?} against {force:?}"
        );
        assert!(
            (t - torque).length() <= 1e-9 * torque.length(),
            "{t:?} against {torque:?}"
        );
        assert!(
            torque.y.abs() > 1e-3,
            "the case must have a torque: {torque:?}"
        );
    }
    // Centred on the face: no torque.
    let mut s = scene(0.0, 0.0);
    s.tools[0].keyframes[0][1] = common::SIDE / 2.0;
    let got = cpu_sample(&s);
    assert!(DVec3::from_array(got.tool_torque_n_m[0]).length() < 1e-12);
    assert!(DVec3::from_array(got.tool_force_n[0]).z > 1.0);
}

#[test]
fn the_torque_is_in_the_csv_record_for_volume_tools_only() {
    let s = scene(2.0 * MM, 0.0);
    let model = Model::from_scene(&s).unwrap();
    let h = rheotouch::output::csv_out::header(&model);
    let at = |name: &str| h.iter().position(|c| c == name).unwrap();
    let row = rheotouch::output::csv_out::row(&model, &cpu_sample(&s));
    let (_, torque) = closed_form(2.0 * MM);
    for (a, c) in ["box_tx", "box_ty", "box_tz"].iter().enumerate() {
        assert!((row[at(c)] - torque[a]).abs() <= 1e-9 * torque.length());
    }
    // A point tool has no torque columns.
    let p = common::block_scene(
        "name = \"p\"\nshape = { kind = \"point\" }\nkeyframes = [[0.0, 0.02, 0.02, 0.039]]\n\
         penalty = \"distance\"\nlambda = 100.0\nmu = 0.0\n",
        true,
    );
    assert!(
        !rheotouch::output::csv_out::header(&Model::from_scene(&p).unwrap())
            .iter()
            .any(|c| c.ends_with("_tx"))
    );
}

#[test]
fn gpu_torque_agrees_with_the_closed_form() {
    let Some(ctx) = common::gpu() else { return };
    let s = scene(2.0 * MM, 0.0);
    let mut gpu = rheotouch::gpu::GpuStepper::new(ctx, Model::from_scene(&s).unwrap()).unwrap();
    let got = gpu.sample().unwrap();
    let (force, torque) = closed_form(2.0 * MM);
    let t = DVec3::from_array(got.tool_torque_n_m[0]);
    eprintln!("GPU torque {t:?} N*m against {torque:?}");
    // f32: positions near 4 cm rounded at 2.4e-9 m; the torque's lever (mm) and the force
    // each to about 1e-6 relative.
    assert!(
        (t - torque).length() <= 1e-5 * torque.length(),
        "{t:?} against {torque:?}"
    );
    let f = DVec3::from_array(got.tool_force_n[0]);
    assert!((f - force).length() <= 1e-5 * force.length());
}

#[test]
fn a_live_turning_pose_agrees_between_the_backends() {
    // The box pressed into a free block (not fixed) and turned by a live pose about z at
    // 2 rad/s (as a stylus does), 0.05 s: the CPU and GPU see the same turning tool.
    let Some(ctx) = common::gpu() else { return };
    let mut s = scene(2.0 * MM, 0.0);
    s.constraints.clear();
    let model = Model::from_scene(&s).unwrap();
    let mut cpu = rheotouch::CpuStepper::new(model.clone());
    let mut gpu = rheotouch::gpu::GpuStepper::new(ctx, model).unwrap();
    let k = s.tools[0].keyframes[0];
    let pose = rheotouch::ToolState {
        orientation: Some([1.0, 0.0, 0.0, 0.0]),
        angular_velocity_rad_s: [0.0, 0.0, 2.0],
        ..rheotouch::ToolState::at_position([k[1], k[2], k[3]], [0.0; 3], 0.0)
    };
    let (mut worst, mut peak) = (0.0f64, 0.0f64);
    for chunk in 0..50 {
        let t = chunk as f64 * 1e-3;
        // A fresh pose each chunk, at the turned orientation (within the extrapolation cap).
        let q = glam::DQuat::from_rotation_z(2.0 * t);
        let live = rheotouch::ToolState {
            orientation: Some([q.w, q.x, q.y, q.z]),
            time_s: t,
            ..pose
        };
        for st in [&mut cpu as &mut dyn Stepper, &mut gpu] {
            st.set_tool_state(0, Some(live));
        }
        let a = cpu.sample().unwrap();
        let b = gpu.sample().unwrap();
        let (ta, tb) = (
            DVec3::from_array(a.tool_torque_n_m[0]),
            DVec3::from_array(b.tool_torque_n_m[0]),
        );
        worst = worst.max((ta - tb).length());
        peak = peak.max(ta.length());
        cpu.advance(10).unwrap();
        gpu.advance(10).unwrap();
    }
    eprintln!("live turn: torque CPU against GPU worst {worst:.3e} of peak {peak:.3e} N*m");
    assert!(peak > 1e-3);
    // f32: positions near 4 cm round at 2.4e-9 m, which moves a 1 mm voxel's fractional
    // occupancy by about 2.4e-6 of a voxel and the lever by as much of a mm; over the
    // voxels and steps that stays well inside 1e-4 of the peak (measured 6e-6).
    assert!(worst <= 1e-4 * peak, "{worst} of {peak}");
}
