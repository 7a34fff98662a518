//! The volume penalty on a block whose surface cells are compressed or stretched along the
//! face normal: as a box and a sphere go deeper at constant speed, the overlap
//! volume grows at every step, at the closed-form rate (the box's footprint area times
//! the speed; the sphere's cap), and the force's stiffness never drops to zero. On the
//! CPU (f64) and the GPU (f32). The occupancy ramp measured distances with the rest
//! spacing before: in a cell compressed by `s = h_rest / h` the volume then stood still for
//! `1 - 1/s` of every voxel of travel.

mod common;

use std::f64::consts::PI;
use std::sync::Arc;

use common::{SIDE, block_scene, gpu};
use rheotouch::gpu::{GpuPipelines, GpuStepper};
use rheotouch::{CpuStepper, Model, Stepper};

/// Cell edge of the 4 x 4 x 4 block, m.
const H: f64 = SIDE / 4.0;
/// Voxel edge, m, and the travel between evaluations (an eighth of a voxel), m.
const VOXEL: f64 = 5e-4;
const DZ: f64 = VOXEL / 8.0;
const LAMBDA: f64 = 1e6;
/// The box tool's footprint, m^2.
const AREA: f64 = 1e-4;
const RADIUS: f64 = 0.006;

#[derive(Clone, Copy, Debug)]
enum Shape {
    Box,
    Sphere,
}

/// Displacements (m) that move the top layer of nodes by `strain * H` along z (negative:
/// the top cells compressed by `s = 1 / (1 + strain)`), and the surface height, m.
fn top_layer(n: usize, rest: &[[f64; 3]], strain: f64) -> (Vec<[f64; 3]>, f64) {
    let u = (0..n)
        .map(|i| {
            let top = (rest[i][2] - SIDE).abs() < 1e-9;
            [0.0, 0.0, if top { strain * H } else { 0.0 }]
        })
        .collect();
    (u, SIDE + strain * H)
}

/// The tool's scene table with its reference point placed at `depth_m` below the surface
/// at height `surface_m`.
fn tool(shape: Shape, surface_m: f64, depth_m: f64) -> String {
    let (spec, centre_z) = match shape {
        Shape::Box => (
            "{ kind = \"box\", size = [0.01, 0.01, 0.02] }".to_string(),
            surface_m + 0.01 - depth_m,
        ),
        Shape::Sphere => (
            format!("{{ kind = \"sphere\", radius = {RADIUS} }}"),
            surface_m + RADIUS - depth_m,
        ),
    };
    format!(
        "name = \"t\"\nshape = {spec}\nkeyframes = [[0.0, 0.0213, 0.0187, {centre_z}]]\n\
         penalty = \"volume\"\nlambda = {LAMBDA}\nmu = 0.0\nvoxel = {VOXEL}\n"
    )
}

/// Depths at which the tool is evaluated, m: 0.5 mm to 2.5 mm (box) or 1 mm to 3 mm
/// (sphere), every eighth of a voxel; all within the surface cell (at least 7 mm thick).
fn depths(shape: Shape) -> Vec<f64> {
    let d0 = match shape {
        Shape::Box => 5e-4,
        Shape::Sphere => 1e-3,
    };
    (0..=32).map(|k| d0 + k as f64 * DZ).collect()
}

/// Overlap volume (m^3) and force along +z (N) for one tool position on the deformed
/// block, by `eval` (a backend).
type Eval<'a> = dyn FnMut(&rheotouch::Scene, &[[f64; 3]]) -> (f64, f64) + 'a;

/// `(V, F_z)` along the press, for a strain of the top cells.
fn press(shape: Shape, strain: f64, eval: &mut Eval) -> Vec<(f64, f64, f64)> {
    let probe = block_scene(&tool(shape, SIDE, 0.0), false);
    let model = Model::from_scene(&probe).unwrap();
    let (u, surface) = top_layer(model.lattice.node_count(), &model.lattice.rest_m, strain);
    depths(shape)
        .into_iter()
        .map(|d| {
            let s = block_scene(&tool(shape, surface, d), false);
            let (v, f) = eval(&s, &u);
            (d, v, f)
        })
        .collect()
}

/// Cap volume of the sphere at depth `d`, m^3.
fn cap(d: f64) -> f64 {
    PI * d * d * (3.0 * RADIUS - d) / 3.0
}

/// Checks one press: every step adds volume and force, at the closed-form rate within
/// `tol` for the box (per step). The sphere's voxels form a staircase that gains whole
/// rings of columns at once, so its rate per step is its own, not the cap's: that of the
/// same sphere at the same depth on the undeformed block (`flat`, CPU), within `tol`, and
/// over the whole travel the cap's within 3 %.
fn check(name: &str, shape: Shape, run: &[(f64, f64, f64)], flat: &[(f64, f64, f64)], tol: f64) {
    for (k, w) in run.windows(2).enumerate() {
        let ((d0, v0, f0), (d1, v1, f1)) = (w[0], w[1]);
        let dv = v1 - v0;
        let expect = match shape {
            Shape::Box => AREA * (d1 - d0),
            Shape::Sphere => flat[k + 1].1 - flat[k].1,
        };
        assert!(
            dv > 0.0,
            "{name}: V stalls from depth {d0} to {d1}: {v0} -> {v1}"
        );
        // mu = 0 and nothing moves: the force is lambda V, its stiffness lambda dV/dx.
        assert!(
            f1 - f0 > 0.5 * LAMBDA * expect,
            "{name}: dF {} at depth {d1} (expected about {})",
            f1 - f0,
            LAMBDA * expect
        );
        assert!(
            (dv / expect - 1.0).abs() < tol,
            "{name}: dV/dx {} vs {} at depth {d1}",
            dv / (d1 - d0),
            expect / (d1 - d0)
        );
    }
    if let Shape::Sphere = shape {
        let (first, last) = (run[0], run[run.len() - 1]);
        let secant = (last.1 - first.1) / (cap(last.0) - cap(first.0));
        assert!(
            (secant - 1.0).abs() < 0.03,
            "{name}: mean dV/dx off by {secant}"
        );
    }
}

fn cpu_eval(s: &rheotouch::Scene, u: &[[f64; 3]]) -> (f64, f64) {
    let mut st = CpuStepper::new(Model::from_scene(s).unwrap());
    let n = u.len();
    let ext = vec![0.0; st.model().lattice.slot_count()];
    st.set_state(u, &vec![[0.0; 3]; n], &ext).unwrap();
    let smp = st.sample().unwrap();
    (smp.tool_penetration[0], smp.tool_force_n[0][2])
}

/// Compressed by 5, 15 and 30 % and stretched by 5 and 30 %.
const STRAINS: [f64; 5] = [-0.05, -0.15, -0.30, 0.05, 0.30];

#[test]
fn cpu_volume_grows_at_every_step_on_compressed_and_stretched_cells() {
    for shape in [Shape::Box, Shape::Sphere] {
        let flat = press(shape, 0.0, &mut cpu_eval);
        for strain in STRAINS {
            let run = press(shape, strain, &mut cpu_eval);
            // The top cells stay boxes (affine): each voxel's distance to the surface, and
            // so the rate, is exact to rounding.
            check(
                &format!("cpu {shape:?} strain {strain}"),
                shape,
                &run,
                &flat,
                1e-6,
            );
        }
    }
}

#[test]
fn gpu_volume_grows_at_every_step_on_compressed_and_stretched_cells() {
    let Some(ctx) = gpu() else { return };
    let pipes = Arc::new(GpuPipelines::new(&ctx).unwrap());
    let mut eval = |s: &rheotouch::Scene, u: &[[f64; 3]]| {
        let model = Model::from_scene(s).unwrap();
        let ext = vec![0.0; model.lattice.slot_count()];
        let mut st = GpuStepper::with_pipelines(ctx.clone(), pipes.clone(), model, None).unwrap();
        st.set_state(u, &vec![[0.0; 3]; u.len()], &ext).unwrap();
        let smp = st.sample().unwrap();
        (smp.tool_penetration[0], smp.tool_force_n[0][2])
    };
    for (shape, strain) in [
        (Shape::Box, -0.30),
        (Shape::Box, 0.30),
        (Shape::Sphere, -0.15),
    ] {
        let run = press(shape, strain, &mut eval);
        let flat = press(shape, 0.0, &mut cpu_eval);
        // f32 positions and occupancies in 1/65536 units: 1 % on the rate.
        check(
            &format!("gpu {shape:?} strain {strain}"),
            shape,
            &run,
            &flat,
            0.01,
        );
    }
}

/// The paper's prism pressed into the dough block (`scenes/prism.toml`, 2 cm/s for 0.25 s):
/// the overlap volume at every 1 ms sample of the press exceeds the one before. The rest
/// spacing as the ramp's measure held it at exactly 1e-7 m^3 from 0.103 to 0.105 s and at
/// 2e-7 m^3 from 0.209 to 0.215 s (the surface cell under the prism compressed to s = 1.03).
fn prism_volume_rises_through_the_press(stepper: &mut dyn Stepper, backend: &str) {
    let mut scene = prism();
    scene.simulation.duration = 0.25;
    let (samples, _) = rheotouch::run::record_samples(&scene, stepper).unwrap();
    let v: Vec<(f64, f64)> = samples
        .iter()
        .map(|s| (s.time_s, s.tool_penetration[0]))
        .collect();
    assert!(v.len() > 200, "{} samples", v.len());
    for w in v.windows(2).filter(|w| w[0].0 >= 0.005) {
        assert!(
            w[1].1 > w[0].1,
            "{backend}: V stalls from {} s to {} s at {} m^3",
            w[0].0,
            w[1].0,
            w[0].1
        );
    }
}

fn prism() -> rheotouch::Scene {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/prism.toml");
    rheotouch::Scene::from_path(std::path::Path::new(path)).unwrap()
}

#[test]
fn cpu_prism_volume_rises_through_the_press() {
    let mut st = CpuStepper::new(Model::from_scene(&prism()).unwrap());
    prism_volume_rises_through_the_press(&mut st, "cpu");
}

#[test]
fn gpu_prism_volume_rises_through_the_press() {
    let Some(ctx) = gpu() else { return };
    let mut st = GpuStepper::new(ctx, Model::from_scene(&prism()).unwrap()).unwrap();
    prism_volume_rises_through_the_press(&mut st, "gpu");
}
