//! GPU (f32) against the CPU reference (f64). In CI (the `CI` variable set) these tests
//! fail when no adapter is found; elsewhere they skip with a message.

mod common;

use std::sync::Arc;

use common::{SplitMix, gpu, scene};
use rheotouch::check::{max_force_deviation_n, max_position_deviation_m};
use rheotouch::gpu::{GpuContext, GpuPipelines, GpuStepper};
use rheotouch::{CpuStepper, Error, Model, Scene, Stepper};

/// Initial displacements (m) and velocities (m/s).
type InitialState<'a> = (&'a [[f64; 3]], &'a [[f64; 3]]);

/// f32 unit roundoff.
const U32: f64 = 5.960_464_477_539_063e-8;

/// Position tolerance (m) after `steps` steps of the random lattices (spacing 1 cm, so
/// links at most L = 1.7 cm long). Each step rounds every link vector (the rest vector plus
/// a displacement difference, |.| <= L) at u = 2^-24, and the gather and the update add a
/// few more roundings: c = 8 of size u L per step. The system is damped, so the errors do
/// not grow; independent roundings add up like a random walk, sqrt(N) c u L.
fn position_tolerance(steps: u64) -> f64 {
    (steps as f64).sqrt() * 8.0 * U32 * 0.01 * 3f64.sqrt()
}

/// Runs the same scene and initial state on both backends, sampling every `every` steps.
/// Returns (max position difference m, max force difference N, peak force N, samples).
fn compare(
    ctx: &Arc<GpuContext>,
    s: &Scene,
    steps: u64,
    every: u64,
    init: Option<InitialState>,
    max_groups: Option<u32>,
) -> (f64, f64, f64, usize) {
    let model = Model::from_scene(s).unwrap();
    let mut cpu = CpuStepper::new(model.clone());
    let pipes = Arc::new(GpuPipelines::new(ctx).unwrap());
    let mut gpu = GpuStepper::with_pipelines(ctx.clone(), pipes, model, max_groups).unwrap();
    if let Some((d, v)) = init {
        let ext = vec![0.0; cpu.model().lattice.slot_count()];
        cpu.set_state(d, v, &ext).unwrap();
        gpu.set_state(d, v, &ext).unwrap();
    }
    for _ in 0..steps / every {
        cpu.advance_sampled(every).unwrap();
        gpu.advance_sampled(every).unwrap();
    }
    gpu.finish().unwrap();
    let (a, b) = (cpu.poll_samples().unwrap(), gpu.poll_samples().unwrap());
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.step, y.step);
    }
    let peak = a.iter().map(|x| x.peak_force_n()).fold(0.0, f64::max);
    let df = max_force_deviation_n(&a, &b);
    let dp = max_position_deviation_m(&cpu.positions_m().unwrap(), &gpu.positions_m().unwrap());
    (dp, df, peak, a.len())
}

fn random_scene(seed: u64, divisions: [u64; 3], neighbours: &str) -> (Scene, Vec<[f64; 3]>) {
    let mut r = SplitMix(seed);
    let mut uni = |lo: f64, hi: f64| lo + (hi - lo) * 0.5 * (r.next_signed() + 1.0);
    let (k, c1, c2) = (uni(20.0, 200.0), uni(0.01, 0.1), uni(1.0, 50.0));
    let nodes: u64 = divisions.iter().map(|d| d + 1).product();
    let s = scene(&format!(
        r#"
        [object]
        size = [{sx}, {sy}, {sz}]
        divisions = [{}, {}, {}]
        mass = {mass}
        neighbours = "{neighbours}"
        [material]
        k = {k}
        c1 = {c1}
        c2 = {c2}
        [[constraint]]
        name = "base"
        nodes = [0]
        kind = "fixed"
        [simulation]
        dt = 2e-5
        duration = 1.0
        "#,
        divisions[0],
        divisions[1],
        divisions[2],
        sx = 0.01 * divisions[0] as f64,
        sy = 0.01 * divisions[1] as f64,
        sz = 0.01 * divisions[2] as f64,
        mass = 2e-3 * nodes as f64,
    ));
    let v = (0..nodes)
        .map(|_| {
            [
                0.05 * uni(-1.0, 1.0),
                0.05 * uni(-1.0, 1.0),
                0.05 * uni(-1.0, 1.0),
            ]
        })
        .collect();
    (s, v)
}

#[test]
fn random_lattices_agree_with_cpu() {
    let Some(ctx) = gpu() else { return };
    let cases: [(u64, [u64; 3], &str); 6] = [
        (1, [40, 0, 0], "full"),
        (2, [12, 9, 0], "face"),
        (3, [5, 4, 3], "axis"),
        (4, [6, 5, 4], "face"),
        (5, [7, 6, 5], "full"),
        // 9261 nodes: 145 workgroups of 64, the last one partly filled.
        (6, [20, 20, 20], "full"),
    ];
    let steps = 400;
    for (seed, div, nb) in cases {
        let (s, v) = random_scene(seed, div, nb);
        let n = v.len();
        let zero = vec![[0.0; 3]; n];
        let (dp, df, peak, samples) = compare(&ctx, &s, steps, 20, Some((&zero, &v)), None);
        let tol = position_tolerance(steps);
        eprintln!(
            "{div:?} {nb}: max |dx| {dp:.3e} m (tol {tol:.3e}), max |dF| {df:.3e} N of peak {peak:.3e} N over {samples} samples"
        );
        assert!(
            dp <= tol,
            "{div:?} {nb}: positions differ by {dp:e} m > {tol:e}"
        );
        assert!(
            df <= 1e-4 * peak,
            "{div:?} {nb}: reaction differs by {df:e} N, peak {peak:e} N"
        );
    }
}

#[test]
fn wrapped_dispatch_agrees_with_cpu() {
    let Some(ctx) = gpu() else { return };
    // At most 16 workgroups per dimension: the 1210 nodes need 19 workgroups (16 x 2) and
    // the 15 730 link slots 246 (16 x 16), so both kernels wrap into y.
    let (s, v) = random_scene(9, [10, 10, 9], "full");
    let zero = vec![[0.0; 3]; v.len()];
    let (dp, df, peak, _) = compare(&ctx, &s, 200, 20, Some((&zero, &v)), Some(16));
    let tol = position_tolerance(200);
    assert!(
        dp <= tol && df <= 1e-4 * peak,
        "wrapped dispatch: {dp:e} m, {df:e} N"
    );
}

#[test]
fn default_scene_agrees_with_cpu() {
    let Some(ctx) = gpu() else { return };
    let s = common::default_scene_until(1.5);
    let (dp, df, peak, samples) = compare(&ctx, &s, 15_000, 100, None, None);
    eprintln!(
        "default scene 1.5 s: max |dx| {dp:.3e} m, max |dF| {df:.3e} N of peak {peak:.3e} N over {samples} samples"
    );
    // Forces: the plates' penalty reads absolute positions (rest + displacement) of about
    // 0.02-0.08 m, rounded in f32 at u * 0.1 m = 6e-9 m; lambda (2000 N/m) times that over
    // the 48 nodes of a face is 6e-4 N if the roundings align, 1e-4 of the 7 N peak.
    // Positions: the same rounding, accumulated as a random walk over the 15 000 steps of
    // the stiff plate contact (sqrt(N) * 8 u * 0.1 m = 5e-6 m).
    assert!(
        df <= 2e-4 * peak,
        "plate forces differ by {df:e} N, peak {peak:e} N"
    );
    assert!(
        dp <= 15_000f64.sqrt() * 8.0 * U32 * 0.1,
        "positions differ by {dp:e} m"
    );
}

#[test]
fn gpu_is_identical_run_to_run() {
    let Some(ctx) = gpu() else { return };
    let s = common::default_scene_until(0.3);
    let run = || {
        let mut g = GpuStepper::new(ctx.clone(), Model::from_scene(&s).unwrap()).unwrap();
        let (samples, _) = rheotouch::run::record_samples(&s, &mut g).unwrap();
        let rows: Vec<Vec<f64>> = samples
            .iter()
            .map(|x| rheotouch::output::csv_out::row(g.model(), x))
            .collect();
        (rows, g.positions_m().unwrap())
    };
    let (r1, p1) = run();
    let (r2, p2) = run();
    assert!(r1.last().unwrap()[1] != 0.0);
    assert_eq!(r1.len(), 301);
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for (a, b) in r1.iter().zip(&r2) {
        assert_eq!(bits(a), bits(b));
    }
    for (a, b) in p1.iter().zip(&p2) {
        assert_eq!(bits(a), bits(b));
    }
}

#[test]
fn lattice_over_the_adapter_limits_is_refused() {
    let Some(ctx) = gpu() else { return };
    // Pick a cube whose link-force buffer exceeds the adapter's storage binding limit.
    let binding = ctx
        .limits
        .max_storage_buffer_binding_size
        .min(ctx.limits.max_buffer_size);
    let n = (((binding / 16 / 13) as f64).cbrt() * 1.3).ceil() as u64;
    let s = scene(&format!(
        r#"
        [object]
        size = [1.0, 1.0, 1.0]
        divisions = [{n}, {n}, {n}]
        mass = 1.0
        [material]
        k = 1.0
        c1 = 1.0
        c2 = 1.0
        [simulation]
        dt = 1e-4
        duration = 1.0
        memory_budget = 1e15
        "#
    ));
    let err = rheotouch::gpu::check_scene(&ctx, &s).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, Error::TooLargeForGpu { .. }), "{msg}");
    assert!(
        msg.contains("largest lattice that fits") && msg.contains(&ctx.info.name),
        "{msg}"
    );
}

#[test]
fn divergence_is_caught_on_the_gpu() {
    let Some(ctx) = gpu() else { return };
    let mut s = common::default_scene_until(0.5);
    s.material.c1 = Some(50.0);
    let mut g = GpuStepper::new(ctx, Model::from_scene(&s).unwrap()).unwrap();
    let mut good = 0usize;
    let err = rheotouch::run::run_scene(
        &s,
        &mut g,
        &mut [&mut rheotouch::run::OnSample(|smp: &rheotouch::Sample| {
            assert!(smp.is_finite());
            good += 1;
            Ok(())
        })],
    )
    .unwrap_err();
    assert!(matches!(err, Error::Diverged { .. }), "{err}");
    assert!(good > 0 && good < 500, "{good} good samples");
}

#[test]
fn set_state_refuses_a_short_state_on_both_backends_alike() {
    let model = Model::from_scene(&random_scene(3, [3, 2, 2], "full").0).unwrap();
    let n = model.lattice.node_count();
    let slots = model.lattice.slot_count();
    let mut cpu = CpuStepper::new(model.clone());
    let short = vec![[0.0; 3]; n - 1];
    let full = vec![[0.0; 3]; n];
    let ext = vec![0.0; slots];
    // A state of its own first, so that "nothing changed" can be seen.
    let d0: Vec<[f64; 3]> = (0..n).map(|i| [1e-4 * i as f64, -5e-5, 2e-5]).collect();
    let v0: Vec<[f64; 3]> = (0..n).map(|i| [0.0, 1e-3 * i as f64, 0.0]).collect();
    let same = |a: &[[f64; 3]], b: &[[f64; 3]], tol: f64| {
        a.len() == b.len()
            && a.iter()
                .zip(b)
                .all(|(p, q)| (0..3).all(|k| (p[k] - q[k]).abs() <= tol))
    };
    cpu.set_state(&d0, &v0, &ext).unwrap();
    // What it holds (constrained nodes keep their prescribed motion, not d0).
    let state =
        |st: &mut dyn Stepper| (st.displacements_m().unwrap(), st.velocities_m_s().unwrap());
    let held = state(&mut cpu);
    assert!(
        !same(&held.0, &vec![[0.0; 3]; n], 0.0),
        "the state set is not rest"
    );
    let e_cpu = cpu.set_state(&short, &full, &ext).unwrap_err().to_string();
    assert!(
        e_cpu.contains(&format!("{} displacements", n - 1)),
        "{e_cpu}"
    );
    let e_ext = cpu
        .set_state(&full, &full, &ext[1..])
        .unwrap_err()
        .to_string();
    assert!(e_ext.contains("Voigt extensions"), "{e_ext}");
    let nan = vec![[f64::NAN, 0.0, 0.0]; n];
    assert!(cpu.set_state(&full, &nan, &ext).is_err());
    // Nothing changed: bit for bit the state held before the refusals.
    assert_eq!(state(&mut cpu), held);
    let Some(ctx) = gpu() else { return };
    let mut g = GpuStepper::new(ctx, model).unwrap();
    g.set_state(&d0, &v0, &ext).unwrap();
    let held_gpu = state(&mut g);
    // The GPU holds the same state, to f32 rounding of the positions (u |x|, |x| a few cm).
    let worst = |a: &[[f64; 3]], b: &[[f64; 3]]| {
        a.iter()
            .zip(b)
            .map(|(p, q)| (0..3).map(|k| (p[k] - q[k]).abs()).fold(0.0, f64::max))
            .fold(0.0, f64::max)
    };
    let big = |a: &[[f64; 3]]| a.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    // One f32 rounding of each position (|x| below the 5 cm lattice's extent) and
    // velocity: u |x|, u |v|, doubled.
    let (tol_x, tol_v) = (2.0 * U32 * 0.05, 2.0 * U32 * big(&held.1));
    let (dx, dv) = (worst(&held_gpu.0, &held.0), worst(&held_gpu.1, &held.1));
    eprintln!("gpu state against cpu: {dx:e} m (tol {tol_x:e}), {dv:e} m/s (tol {tol_v:e})");
    assert!(dx <= tol_x && dv <= tol_v);
    let e_gpu = g.set_state(&short, &full, &ext).unwrap_err().to_string();
    assert_eq!(e_cpu, e_gpu);
    assert_eq!(state(&mut g), held_gpu);
}

#[test]
fn gpu_faults_and_failed_readbacks_are_errors_not_data() {
    if gpu().is_none() {
        return;
    }
    // A device of its own: the errors provoked here must not reach the other tests.
    let ctx = Arc::new(GpuContext::new().unwrap());
    // A buffer that cannot be copied from: the readback must fail, not return zeros.
    let buf = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("not copyable"),
        size: 64,
        usage: wgpu::BufferUsages::STORAGE,
        mapped_at_creation: false,
    });
    assert!(rheotouch::gpu::readback::read_buffer(&ctx, &buf, 64).is_err());
    // A GPU validation error while running surfaces from poll_samples.
    let model = Model::from_scene(&random_scene(3, [3, 2, 2], "full").0).unwrap();
    let mut g = GpuStepper::new(ctx.clone(), model).unwrap();
    g.advance_sampled(4).unwrap();
    g.finish().unwrap();
    let _bad = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("invalid usage"),
        size: 64,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::STORAGE,
        mapped_at_creation: false,
    });
    // The sample that came back is handed out; the error comes with the next call.
    assert_eq!(g.poll_samples().unwrap().len(), 1);
    let e = g.poll_samples().unwrap_err().to_string();
    assert!(e.to_lowercase().contains("usage"), "{e}");
}

#[test]
fn the_volume_term_agrees_with_cpu_on_both_integrators() {
    // The default block with bulk = 100 x young and a bulk viscosity, symplectic at 0.1 ms
    // and implicit at 1 ms, over the first 0.3 s of loading (the cells strongly compressed).
    let Some(ctx) = gpu() else { return };
    use rheotouch::model::IntegratorKind;
    for (integrator, dt, steps) in [
        (IntegratorKind::Symplectic, 1e-4, 3000),
        (IntegratorKind::Implicit, 1e-3, 300),
    ] {
        let mut s = common::default_scene_until(0.3);
        s.material.bulk = Some(1.08e6);
        s.material.bulk_viscosity = Some(20.0);
        s.simulation.dt = dt;
        s.simulation.integrator = integrator;
        let integrator = integrator.name();
        let (dp, df, peak, samples) = compare(&ctx, &s, steps, steps / 30, None, None);
        eprintln!(
            "volume term, {integrator}: max |dx| {dp:.3e} m, max |dF| {df:.3e} N of peak {peak:.3e} N over {samples} samples"
        );
        // The same bounds as the default scene's (the plates' f32 positions dominate), with
        // the implicit solve's tolerance (1e-6 relative) on top.
        assert!(
            df <= 2e-4 * peak,
            "{integrator}: forces differ by {df:e} N of {peak:e} N"
        );
        assert!(
            dp <= (steps as f64).sqrt() * 8.0 * U32 * 0.1,
            "{integrator}: positions differ by {dp:e} m"
        );
    }
}

#[test]
fn friction_agrees_with_cpu_on_both_integrators() {
    // Sticky plates on the default block with the volume term (0.3 s of loading), and a
    // block sliding down a friction floor (gravity tilted by 35 degrees, mu_c = 0.5).
    let Some(ctx) = gpu() else { return };
    use rheotouch::model::IntegratorKind;
    for (integrator, dt, steps) in [
        (IntegratorKind::Symplectic, 1e-4, 3000),
        (IntegratorKind::Implicit, 5e-4, 600),
    ] {
        let text = rheotouch::scene::DEFAULT_SCENE_TOML
            .replace(
                "link_weights = \"cell\"\n",
                "link_weights = \"cell\"\nbulk = 1.08e6\n",
            )
            .replace("mu = 1.0 ", "mu = 1.0\nfriction = \"stick\"\n");
        let mut s = scene(&text);
        s.simulation.duration = 0.3;
        s.simulation.dt = dt;
        s.simulation.integrator = integrator;
        let (dp, df, peak, samples) = compare(&ctx, &s, steps, steps / 30, None, None);
        let name = integrator.name();
        eprintln!(
            "sticky plates, {name}: max |dx| {dp:.3e} m, max |dF| {df:.3e} N of peak {peak:.3e} N over {samples} samples"
        );
        // A sticking node's tangential force is the anchor spring (lambda = 2000 N/m) times
        // its offset, so the face's sum takes the nodes' position differences (dp each at
        // most) times lambda, adding like a random walk over the 48 face nodes (their
        // tangential forces cancel by symmetry, their roundings do not): on top of the
        // frictionless bound.
        let tangential = 48f64.sqrt() * 2000.0 * dp;
        assert!(
            df <= 2e-4 * peak + tangential,
            "{name}: forces differ by {df:e} N of {peak:e} N"
        );
        assert!(
            dp <= (steps as f64).sqrt() * 8.0 * U32 * 0.1,
            "{name}: positions differ by {dp:e} m"
        );
        let theta = 35f64.to_radians();
        let slope = common::slope_scene(theta, 0.5, name, dt, 0.3);
        let model = Model::from_scene(&slope).unwrap();
        let mut cpu = CpuStepper::new(model.clone());
        let mut gpu = GpuStepper::new(ctx.clone(), model).unwrap();
        cpu.advance(steps).unwrap();
        gpu.advance(steps).unwrap();
        let dp = max_position_deviation_m(&cpu.positions_m().unwrap(), &gpu.positions_m().unwrap());
        let slid = cpu.positions_m().unwrap()[0][0];
        eprintln!("slope, {name}: max |dx| {dp:.3e} m after sliding {slid:.4} m");
        // Positions near 0.04 m rounded at u 0.04 m per step, as a random walk.
        assert!(slid < -0.02, "{name}: the block should slide: {slid} m");
        assert!(
            dp <= (steps as f64).sqrt() * 8.0 * U32 * 0.1,
            "{name}: positions differ by {dp:e} m"
        );
    }
}

#[test]
fn tool_friction_agrees_with_cpu_on_both_integrators() {
    // The block gripped by two tools (tests/tool_friction.rs): sliding at mu_c = 0.15 and
    // bonded, both tool kinds, 0.06 s from the first touch.
    let Some(ctx) = gpu() else { return };
    for (integrator, dt, steps) in [("symplectic", 1e-4, 600), ("implicit", 5e-4, 120)] {
        for kind in ["volume", "distance"] {
            for friction in ["0.15", "\"stick\""] {
                let s = common::grip_scene(kind, friction, integrator, dt, 0.002);
                let (dp, df, peak, samples) = compare(&ctx, &s, steps, steps / 30, None, None);
                eprintln!(
                    "grip, {kind}, {friction}, {integrator}: max |dx| {dp:.3e} m, max |dF| \
                     {df:.3e} N of peak {peak:.3e} N over {samples} samples"
                );
                // Each tool's tangential spring (lambda = 1000 N/m, or 3e6 N/m^3 times
                // its 4 cm^2 face: 1200 N/m) turns the positions' f32 differences into
                // force differences, on top of the frictionless bound.
                assert!(
                    df <= 2e-4 * peak + 1200.0 * dp,
                    "{kind}, {friction}, {integrator}: forces differ by {df:e} N of {peak:e} N"
                );
                assert!(
                    dp <= (steps as f64).sqrt() * 8.0 * U32 * 0.04,
                    "{kind}, {friction}, {integrator}: positions differ by {dp:e} m"
                );
            }
        }
    }
}

/// `check` on a one-node lattice (the default scene's block shrunk to one mass point,
/// pushed 2 cm by its plate): f32 rounds the node's position at u |x|, with |x| up to
/// 4 cm, far more than the "diagonal" of a lattice with no cells, so the tolerance follows
/// the farthest node (sqrt(N) 8 u |x|). The deviation measured on lavapipe is 1.27e-6 m
/// against 1.82e-6 m; held to the diagonal's 1e-3 m floor it would be 4.8e-8 m.
#[test]
fn check_on_a_one_node_lattice_passes_its_own_tolerance() {
    let Some(ctx) = gpu() else { return };
    let mut s = Scene::default_scene();
    s.object.divisions = [0, 0, 0];
    s.object.neighbours = rheotouch::scene::Neighbourhood::Axis;
    s.simulation.duration = 1.0;
    let r = rheotouch::check::compare_backends(&s, ctx).unwrap();
    eprintln!("one node: {r:?}");
    assert!(
        r.max_position_dev_m > 0.0,
        "f32 and f64 agree exactly: nothing is tested"
    );
    let floor = (r.steps as f64).sqrt() * 8.0 * U32 * 1e-3;
    assert!(r.position_tol_m > 10.0 * floor, "{r:?}");
    assert!(r.pass(), "{r:?}");
}

#[test]
fn a_stiff_press_linearised_in_the_implicit_step_agrees_with_cpu() {
    // The sphere of tests/implicit_contact.rs (lambda 1e9 N/m^3, 0.5 mm voxels) pressed
    // into the real-time lattice, implicit at 1 ms, the first 0.3 s of loading: the tool's
    // penalty in the system on both backends.
    let Some(ctx) = gpu() else { return };
    let s = common::sphere_press(
        [10, 5, 7],
        1e9,
        "dt = 1e-3\nduration = 0.3\nintegrator = \"implicit\"\ntolerance = 1e-6",
    );
    let (dp, df, peak, samples) = compare(&ctx, &s, 300, 10, None, None);
    eprintln!(
        "stiff sphere, implicit: max |dx| {dp:.3e} m, max |dF| {df:.3e} N of peak {peak:.3e} N \
         over {samples} samples"
    );
    assert!(peak > 0.3, "no press: {peak} N");
    // The footprint's stiffness (lambda times about 20 voxel faces, 5e3 N/m at the peak)
    // turns the positions' f32 differences (measured 3.8e-8 m) into force differences:
    // measured 1.8e-4 N, 3.9e-4 of the peak, on lavapipe; the bound is 2.5 times that.
    assert!(df <= 1e-3 * peak, "forces differ by {df:e} N of {peak:e} N");
}
