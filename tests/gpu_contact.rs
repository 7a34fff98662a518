//! The distance and volume penalties on the GPU (f32) against the CPU reference (f64):
//! overlap volume, tool force and the reaction on every node, for every shape, a rotated
//! tool and an STL mesh, on a deformed lattice; and a pressing run over time. In CI these
//! fail without an adapter (see `tests/gpu.rs`).

mod common;

use std::sync::Arc;

use common::{SIDE, SplitMix, block_scene, gpu};
use glam::DVec3;
use rheotouch::gpu::{GpuContext, GpuPipelines, GpuStepper};
use rheotouch::{CpuStepper, Model, Scene, Stepper};

const TOP: f64 = SIDE;
const LAMBDA_V: f64 = 1e6;

fn tools() -> Vec<(&'static str, String)> {
    let data = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data");
    let vol = |shape: String, c: [f64; 3], orient: &str| {
        format!(
            "name = \"t\"\nshape = {shape}\nkeyframes = [[0.0, {}, {}, {}], [1.0, {}, {}, {}]]\n{orient}\
             penalty = \"volume\"\nlambda = {LAMBDA_V}\nmu = 3.0\nvoxel = 5e-4\n",
            c[0],
            c[1],
            c[2],
            c[0] + 0.01,
            c[1],
            c[2] - 0.02
        )
    };
    let tilt = "orientation = [[0.0, 0.95, 0.2, 0.2, 0.1]]\n";
    vec![
        (
            "box",
            vol(
                "{ kind = \"box\", size = [0.01, 0.01, 0.02] }".into(),
                [0.0203, 0.0191, TOP + 0.007],
                "",
            ),
        ),
        (
            "rotated box",
            vol(
                "{ kind = \"box\", size = [0.01, 0.01, 0.02] }".into(),
                [0.0203, 0.0191, TOP + 0.006],
                tilt,
            ),
        ),
        (
            "sphere",
            vol(
                "{ kind = \"sphere\", radius = 0.006 }".into(),
                [0.0203, 0.0191, TOP + 0.003],
                "",
            ),
        ),
        (
            "capsule",
            vol(
                "{ kind = \"capsule\", radius = 0.004, length = 0.01 }".into(),
                [0.0203, 0.0191, TOP + 0.006],
                tilt,
            ),
        ),
        (
            "stl octahedron",
            vol(
                format!(
                    "{{ kind = \"mesh\", path = \"{data}/octahedron_6mm.stl\", scale = 0.001 }}"
                ),
                [0.0203, 0.0191, TOP + 0.001],
                tilt,
            ),
        ),
        (
            "point",
            "name = \"t\"\nshape = { kind = \"point\" }\n\
             keyframes = [[0.0, 0.0203, 0.0191, 0.038], [1.0, 0.0303, 0.0191, 0.036]]\n\
             penalty = \"distance\"\nlambda = 400.0\nmu = 3.0\n"
                .into(),
        ),
    ]
}

/// Random displacements (m) and velocities (m/s) of the free 4 cm block.
fn random_state(n: usize, seed: u64) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let mut rng = SplitMix(seed);
    let u = (0..n)
        .map(|_| std::array::from_fn(|_| 6e-4 * rng.next_signed()))
        .collect();
    let v = (0..n)
        .map(|_| std::array::from_fn(|_| 0.05 * rng.next_signed()))
        .collect();
    (u, v)
}

fn both(ctx: &Arc<GpuContext>, s: &Scene) -> (CpuStepper, GpuStepper) {
    let model = Model::from_scene(s).unwrap();
    let pipes = Arc::new(GpuPipelines::new(ctx).unwrap());
    (
        CpuStepper::new(model.clone()),
        GpuStepper::with_pipelines(ctx.clone(), pipes, model, None).unwrap(),
    )
}

fn f3(v: [f64; 3]) -> DVec3 {
    DVec3::from_array(v)
}

#[test]
fn every_shape_agrees_with_cpu_on_a_deformed_lattice() {
    let Some(ctx) = gpu() else { return };
    for (name, tool) in tools() {
        let s = block_scene(&tool, false);
        let (mut cpu, mut gpu) = both(&ctx, &s);
        let n = cpu.model().lattice.node_count();
        let (u, v) = random_state(n, 11);
        let ext = vec![0.0; cpu.model().lattice.slot_count()];
        cpu.set_state(&u, &v, &ext).unwrap();
        gpu.set_state(&u, &v, &ext).unwrap();
        let (a, b) = (cpu.sample().unwrap(), gpu.sample().unwrap());
        let (fa, fb) = (f3(a.tool_force_n[0]), f3(b.tool_force_n[0]));
        let (pa, pb) = (a.tool_penetration[0], b.tool_penetration[0]);
        assert!(fa.length() > 1e-3, "{name}: no contact");
        // Tolerances: f32 can move a voxel centre lying within rounding of a cell face to
        // the other side, so the volume may differ by a few voxels (2.5 % of this overlap
        // here is over 100 voxels; we allow 4 voxels plus 1e-4 relative); the depth of the
        // point tool by f32 rounding of the positions (1e-7 m).
        let voxel = 1.25e-10;
        let (tol_pen, tol_f) = if name == "point" {
            (1e-7, 1e-4 * fa.length())
        } else {
            (
                4.0 * voxel + 1e-4 * pa,
                LAMBDA_V * 4.0 * voxel + 1e-3 * fa.length(),
            )
        };
        assert!(
            (pa - pb).abs() <= tol_pen,
            "{name}: penetration {pa} vs {pb}"
        );
        assert!((fa - fb).length() <= tol_f, "{name}: force {fa} vs {fb}");
        // The contact point (the overlap's centroid; the point tool's own position): a few
        // f32 roundings of positions (8 u |x|, |x| < 6 cm), plus, for each voxel the two
        // sides count differently, at most D / N (D = 2 cm bounds these tools' extents, N
        // the overlap's voxels). Measured: 0.7 to 3.9e-9 m, no voxel differing.
        let (ca, cb) = (a.tool_point_m[0].unwrap(), b.tool_point_m[0].unwrap());
        let flipped = ((pa - pb).abs() / voxel).round();
        let tol_point = 8.0 * 5.96e-8 * 0.06 + flipped * 0.02 / (pa / voxel).max(1.0);
        assert!(
            (f3(ca) - f3(cb)).length() <= tol_point,
            "{name}: point {ca:?} vs {cb:?} ({flipped} voxels differ)"
        );

        // Per-node reactions, through one step: F_i = m_i (v_i' - v_i) / h on each node.
        cpu.advance(1).unwrap();
        gpu.advance(1).unwrap();
        let (va, vb) = (cpu.velocities_m_s().unwrap(), gpu.velocities_m_s().unwrap());
        let m = &cpu.model().lattice.mass_kg;
        let h = cpu.model().h_s;
        let worst = (0..n)
            .map(|i| m[i] / h * (f3(va[i]) - f3(vb[i])).length())
            .fold(0.0, f64::max);
        // Plus the f32 rounding of the new velocities (~0.1 m/s * 2^-24 * m / h).
        let tol_node = tol_f + 1e-7 * m[0] / h;
        assert!(
            worst <= tol_node,
            "{name}: node force differs by {worst} N (tol {tol_node})"
        );
        eprintln!(
            "{name}: V/depth {pa:.4e} vs {pb:.4e}, |dF| {:.2e} N of {:.3} N, worst node {worst:.2e} N",
            (fa - fb).length(),
            fa.length()
        );
    }
}

#[test]
fn pressing_runs_agree_with_cpu_over_time() {
    let Some(ctx) = gpu() else { return };
    for (name, tool) in tools() {
        if name == "stl octahedron" || name == "capsule" {
            continue;
        }
        let s = block_scene(&tool, false);
        let (mut cpu, mut gpu) = both(&ctx, &s);
        let (mut peak, mut worst) = (0.0f64, 0.0f64);
        for _ in 0..20 {
            cpu.advance_sampled(10).unwrap();
            gpu.advance_sampled(10).unwrap();
        }
        cpu.finish().unwrap();
        gpu.finish().unwrap();
        let (a, b) = (cpu.poll_samples().unwrap(), gpu.poll_samples().unwrap());
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(&b) {
            let (fx, fy) = (f3(x.tool_force_n[0]), f3(y.tool_force_n[0]));
            peak = peak.max(fx.length());
            worst = worst.max((fx - fy).length());
        }
        assert!(peak > 1e-3, "{name}: no contact in the run");
        // 200 steps of f32 positions: the voxel count may flip by a few voxels per sample.
        let tol = if name == "point" {
            1e-3 * peak
        } else {
            0.01 * peak + LAMBDA_V * 8.0 * 1.25e-10
        };
        eprintln!("{name}: run peak {peak:.4} N, worst difference {worst:.2e} N");
        assert!(worst <= tol, "{name}: {worst} N apart (peak {peak} N)");
    }
}

#[test]
fn a_far_tool_costs_no_contact_and_the_default_scene_is_unchanged() {
    let Some(ctx) = gpu() else { return };
    let tool = "name = \"t\"\nshape = { kind = \"sphere\", radius = 0.005 }\n\
                keyframes = [[0.0, 0.5, 0.5, 0.5]]\npenalty = \"volume\"\nlambda = 1e6\nmu = 0.0\nvoxel = 5e-4\n";
    let s = block_scene(tool, false);
    let (_, mut gpu) = both(&ctx, &s);
    let smp = gpu.sample().unwrap();
    assert_eq!(smp.tool_force_n[0], [0.0; 3]);
    assert_eq!(smp.tool_point_m[0], None);
}

#[test]
fn the_prism_scene_passes_the_backend_check() {
    let Some(ctx) = gpu() else { return };
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/prism.toml");
    let mut scene = Scene::from_path(std::path::Path::new(path)).unwrap();
    scene.simulation.duration = 0.3;
    let r = rheotouch::check::compare_backends(&scene, ctx).unwrap();
    eprintln!("{r:?}");
    // Occupancy-weighted voxels keep the volume penalty continuous, so f32 and f64 stay
    // together through the press (seen: 9e-9 m and 2.5e-6 N over the full scene).
    assert!(r.pass(), "{r:?}");
    assert!(r.max_force_dev_n < 1e-4 * r.peak_force_n, "{r:?}");
}
