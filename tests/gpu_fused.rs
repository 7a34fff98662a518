//! The fused GPU kernels (a whole batch of steps in one dispatch, `shaders/fused*.wgsl`)
//! against the per-phase kernels they replace, on scenes with every feature the fused
//! kernels take: plates with and without friction, the volume term, gravity, the floor,
//! a fixed constraint, both integrators; with a state set by hand (the first step's link
//! state is current), sampled and unsampled batches, a sample without a step and a
//! batch longer than one submission. In CI these tests fail when no adapter is found.

mod common;

use common::{gpu, scene};
use rheotouch::check::{max_force_deviation_n, max_position_deviation_m};
use rheotouch::gpu::GpuStepper;
use rheotouch::gpu::fused::{FusedMode, choose};
use rheotouch::{Model, Scene, Stepper};

/// f32 unit roundoff.
const U32: f64 = 5.960_464_477_539_063e-8;

/// The default scene cut to 0.25 s, with `integrator` at `dt_s`, `material` added to its
/// `[material]` table and gravity when `gravity`.
fn default_with(integrator: &str, dt_s: f64, material: &str, gravity: bool) -> Scene {
    let text = rheotouch::scene::DEFAULT_SCENE_TOML
        .replace(
            "integrator = \"symplectic\"",
            &format!("integrator = \"{integrator}\""),
        )
        .replace("dt = 1e-4", &format!("dt = {dt_s:e}"))
        .replace("duration = 5.0", "duration = 0.25")
        .replace("[material]", &format!("[material]\n{material}"));
    let text = if gravity {
        text.replace("gravity = false", "gravity = [0.0, 0.0, -9.81]")
    } else {
        text
    };
    let s = scene(&text);
    assert_eq!(s.simulation.dt, dt_s);
    assert_eq!(s.simulation.duration, 0.25);
    s
}

/// Dough: sticky plates, the volume term, gravity, a floor with friction and a fixed node.
fn dough_scene() -> Scene {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/dough.toml"))
        .unwrap()
        .replace("gravity = false", "gravity = [0.0, 0.0, -9.81]")
        .replace("duration = 5.0", "duration = 0.25");
    scene(&format!(
        "{text}\n[floor]\npoint = [0.0, 0.0, 0.0]\nnormal = [0.0, 0.0, 1.0]\nlambda = 500.0\n\
         mu = 0.5\nfriction = 0.5\n[[constraint]]\nname = \"pin\"\nnodes = [0]\nkind = \"fixed\"\n"
    ))
}

/// What a run returns: the samples, the final positions (m) and the dispatches per call.
type Run = (Vec<rheotouch::Sample>, Vec<[f64; 3]>, Vec<u64>);

/// Runs `scene` with the fused kernels on or off through the same calls: a state set by
/// hand, sampled batches, an unsampled odd batch, a sample without a step, one sampled
/// step and an unsampled run longer than one submission.
fn run(ctx: &std::sync::Arc<rheotouch::gpu::GpuContext>, scene: &Scene, mode: FusedMode) -> Run {
    let model = Model::from_scene(scene).unwrap();
    let mut st = GpuStepper::new(ctx.clone(), model).unwrap();
    st.set_fused(mode).unwrap();
    assert_eq!(st.fused(), mode == FusedMode::On);
    let n = st.model().lattice.node_count();
    let disp: Vec<[f64; 3]> = (0..n)
        .map(|i| [1e-5 * (i % 7) as f64, -2e-5 * (i % 3) as f64, 0.0])
        .collect();
    let vel: Vec<[f64; 3]> = (0..n).map(|i| [0.0, 0.0, 1e-3 * (i % 5) as f64]).collect();
    let ext = vec![1e-6; st.model().lattice.slot_count()];
    st.set_state(&disp, &vel, &ext).unwrap();
    let per = (scene.sample_interval_s() / st.step_s()).round() as u64;
    let mut counts = Vec::new();
    let mut call = |st: &mut GpuStepper, f: &dyn Fn(&mut GpuStepper)| {
        let d0 = st.dispatches();
        f(st);
        counts.push(st.dispatches() - d0);
    };
    for _ in 0..4 {
        call(&mut st, &|s| s.advance_sampled(per).unwrap());
    }
    call(&mut st, &|s| s.advance(per + 3).unwrap());
    call(&mut st, &|s| s.advance_sampled(0).unwrap());
    call(&mut st, &|s| s.advance_sampled(1).unwrap());
    // Longer than one submission (512 explicit steps, 32 implicit ones at most).
    let long = if st.model().integrator.is_implicit() {
        40
    } else {
        600
    };
    call(&mut st, &|s| s.advance(long).unwrap());
    for _ in 0..3 {
        call(&mut st, &|s| s.advance_sampled(per).unwrap());
    }
    st.finish().unwrap();
    let samples = st.poll_samples().unwrap();
    (samples, st.positions_m().unwrap(), counts)
}

/// Fused against per-phase on `scene`: the same samples at the same steps, forces within
/// 1e-5 of the peak and positions within a random walk of f32 roundings (both compute
/// every element with the same functions in the same order, so on lavapipe they agree
/// to the bit; another compiler may contract differently in the two modules).
fn assert_fused_matches(name: &str, scene: &Scene) -> (Vec<u64>, Vec<u64>) {
    let Some(ctx) = gpu() else {
        return (Vec::new(), Vec::new());
    };
    let (a, pa, ca) = run(&ctx, scene, FusedMode::Off);
    let (b, pb, cb) = run(&ctx, scene, FusedMode::On);
    assert_eq!(a.len(), b.len(), "{name}: sample counts");
    assert!(a.len() >= 9, "{name}: {} samples", a.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.step, y.step, "{name}: sample steps");
    }
    let peak = a.iter().map(|s| s.peak_force_n()).fold(0.0, f64::max);
    let df = max_force_deviation_n(&a, &b);
    let dp = max_position_deviation_m(&pa, &pb);
    let steps = a.last().unwrap().step as f64;
    let extent = 0.12;
    let tol = steps.sqrt() * 8.0 * U32 * extent;
    eprintln!(
        "{name}: max |dF| {df:.3e} N of peak {peak:.3e} N, max |dx| {dp:.3e} m (tol {tol:.3e}); \
         dispatches per call per-phase {ca:?}, fused {cb:?}"
    );
    assert!(peak > 0.1, "{name}: the plates press ({peak} N)");
    assert!(df <= 1e-5 * peak, "{name}: forces differ by {df:e} N");
    assert!(dp <= tol, "{name}: positions differ by {dp:e} m > {tol:e}");
    (ca, cb)
}

#[test]
fn fused_symplectic_equals_per_phase_and_takes_one_dispatch_per_batch() {
    let s = default_with("symplectic", 1e-4, "", false);
    let (per_phase, fused) = assert_fused_matches("default symplectic", &s);
    if fused.is_empty() {
        return;
    }
    // Sampled batches of 10 steps: links, the sample's three kernels, then the fused
    // kernel (5) against links and nodes per step plus the sample's three (23); an
    // unsampled batch: 1 against 2 per step; a sample without a step takes the
    // per-phase kernels on both (links, sample_nodes, health, reduce); 600 unsampled
    // steps are two submissions.
    assert_eq!(fused, [5, 5, 5, 5, 1, 4, 5, 2, 5, 5, 5]);
    assert_eq!(per_phase, [23, 23, 23, 23, 26, 4, 5, 1200, 23, 23, 23]);
}

#[test]
fn fused_implicit_equals_per_phase_and_takes_one_dispatch_per_batch() {
    let s = default_with("implicit", 1e-3, "", false);
    let (per_phase, fused) = assert_fused_matches("default implicit", &s);
    if fused.is_empty() {
        return;
    }
    // One output row per step at 1 ms: links, the sample's kernels, the fused kernel.
    assert_eq!(fused[..4], [5, 5, 5, 5]);
    // Per step: links, implicit_links, implicit_rhs, cg_matvec, cg_start, cg_begin (or
    // cg_open), 4 per iteration up to the cap (100: cg_search, cg_alpha, cg_update and
    // cg_beta or cg_gate; gated ones launch no workgroup after convergence) and
    // implicit_finish.
    let per_step = 1 + 5 + 4 * 100 + 1;
    assert_eq!(per_phase[0], per_step + 3);
}

#[test]
fn fused_kernels_take_the_volume_term_friction_gravity_floor_and_constraints() {
    assert_fused_matches("dough symplectic", &dough_scene());
    // A coarser lattice: on a software adapter the default one's implicit step with the
    // volume term would pass its loop limit at the solver's iteration cap.
    let mut bulk = default_with(
        "implicit",
        1e-3,
        "bulk = 1.08e6\nbulk_viscosity = 100.0",
        true,
    );
    bulk.object.divisions = [4, 2, 3];
    assert_fused_matches("implicit with the volume term and gravity", &bulk);
}

#[test]
fn fused_implicit_batches_of_several_steps_equal_per_phase() {
    // A small lattice, so that a software adapter takes several steps per fused
    // dispatch too (the default lattice's are one step each there, see gpu::fused).
    let mut s = default_with("implicit", 1e-3, "", false);
    s.object.divisions = [3, 2, 2];
    let model = Model::from_scene(&s).unwrap();
    let steps = rheotouch::gpu::fused::software_max_steps(&model);
    assert!(steps >= 4, "{steps} steps per dispatch");
    let (_, fused) = assert_fused_matches("3 x 2 x 2 implicit", &s);
    let Some(ctx) = gpu() else { return };
    if ctx.info.device_type == wgpu::DeviceType::Cpu {
        // 4 unsampled steps in one dispatch, 40 in ceil(40 / steps).
        assert_eq!(fused[4], 1);
        assert_eq!(fused[7] as usize, 40usize.div_ceil(steps));
    }
}

#[test]
fn the_fused_kernels_are_refused_with_the_reason_where_they_do_not_apply() {
    let probe = common::block_scene(
        "name = \"box\"\nshape = { kind = \"box\", size = [0.01, 0.01, 0.01] }\n\
         penalty = \"volume\"\nvoxel = 0.002\nlambda = 1e6\nmu = 1.0\n\
         keyframes = [[0.0, 0.02, 0.02, 0.045]]\n",
        false,
    );
    let model = Model::from_scene(&probe).unwrap();
    let limits = wgpu::Limits::default();
    let e = choose(
        FusedMode::On,
        &model,
        wgpu::DeviceType::DiscreteGpu,
        &limits,
    )
    .unwrap_err();
    assert!(e.to_string().contains("distance or volume tools"), "{e}");
    // Auto and off fall back to the per-phase kernels without an error.
    for mode in [FusedMode::Auto, FusedMode::Off] {
        assert!(!choose(mode, &model, wgpu::DeviceType::DiscreteGpu, &limits).unwrap());
    }
    let small = wgpu::Limits {
        max_compute_invocations_per_workgroup: 128,
        ..wgpu::Limits::default()
    };
    let plain = Model::from_scene(&default_with("symplectic", 1e-4, "", false)).unwrap();
    let e = choose(FusedMode::On, &plain, wgpu::DeviceType::DiscreteGpu, &small).unwrap_err();
    assert!(e.to_string().contains("workgroups of 256 threads"), "{e}");
    let e = FusedMode::parse("sometimes").unwrap_err().to_string();
    assert!(e.contains("RHEOTOUCH_GPU_FUSED=sometimes"), "{e}");
    assert_eq!(FusedMode::parse(" ON ").unwrap(), FusedMode::On);
}
