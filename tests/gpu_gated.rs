//! The gated implicit solve on the GPU's per-phase path (`shaders/cg/cg_open.wgsl`,
//! `cg_gate.wgsl`: each conjugate-gradient iteration dispatched indirectly, with the
//! workgroups the iteration before it wrote, none once the solve has finished) against
//! the same path with every iteration up to `max_iterations` dispatched (its kernels
//! exit at once after convergence): the default scene, implicit at 1 ms, refined 2 and 4
//! times, at tolerances 1e-3 and 1e-6. The two run the same kernels over the same
//! workgroups in the same order until the solve ends, so samples and positions are
//! asserted equal bit for bit; the iterations launched are asserted to be those the
//! solve used (plus the one that ends a solve on a non-positive curvature, at most one
//! per step). In CI these tests fail when no adapter is found.

mod common;

use common::gpu;
use rheotouch::gpu::fused::FusedMode;
use rheotouch::gpu::{GpuStepper, SolverIterations};
use rheotouch::scene::IntegratorKind;
use rheotouch::{Model, Sample, Stepper};

/// Simulated time each run steps, s.
const RUN_S: f64 = 0.01;

/// What a run gives: its samples, final positions (m), iterations and dispatches recorded.
struct Run {
    samples: Vec<Sample>,
    positions: Vec<[f64; 3]>,
    iterations: SolverIterations,
    dispatches: u64,
    steps: u64,
}

fn run(ctx: &std::sync::Arc<rheotouch::GpuContext>, refine: f64, tol: f64, gated: bool) -> Run {
    let mut scene =
        rheotouch::bench::dispatch::dispatch_scene(IntegratorKind::Implicit, 1e-3, refine).unwrap();
    scene.simulation.tolerance = Some(tol);
    let model = Model::from_scene(&scene).unwrap();
    let mut st = GpuStepper::new(ctx.clone(), model).unwrap();
    st.set_fused(FusedMode::Off).unwrap();
    st.set_gated(gated).unwrap();
    assert_eq!(st.gated(), gated);
    // A state far from equilibrium (the warm start cannot guess the next solution), so
    // that the solve iterates in every step.
    let n = st.model().lattice.node_count();
    let disp: Vec<[f64; 3]> = (0..n)
        .map(|i| [1e-5 * (i % 7) as f64, -2e-5 * (i % 3) as f64, 0.0])
        .collect();
    let vel: Vec<[f64; 3]> = (0..n).map(|i| [0.0, 0.0, 1e-2 * (i % 5) as f64]).collect();
    let ext = vec![1e-6; st.model().lattice.slot_count()];
    st.set_state(&disp, &vel, &ext).unwrap();
    let t = std::time::Instant::now();
    let steps = (RUN_S / st.step_s()).round() as u64;
    let d0 = st.dispatches();
    let it0 = st.solver_iterations().unwrap().unwrap();
    let mut samples = Vec::new();
    for _ in 0..steps {
        st.advance_sampled(1).unwrap();
        samples.extend(st.poll_samples().unwrap());
    }
    st.finish().unwrap();
    samples.extend(st.poll_samples().unwrap());
    let dispatches = st.dispatches() - d0;
    let it = st.solver_iterations().unwrap().unwrap();
    eprintln!("gated {gated}: {:.1} s", t.elapsed().as_secs_f64());
    Run {
        samples,
        positions: st.positions_m().unwrap(),
        iterations: SolverIterations {
            used: it.used - it0.used,
            launched: it.launched - it0.launched,
        },
        dispatches,
        steps,
    }
}

fn check(refine: f64, tol: f64) {
    let Some(ctx) = gpu() else { return };
    let all = run(&ctx, refine, tol, false);
    let gated = run(&ctx, refine, tol, true);
    let what = format!("refined {refine}x, tolerance {tol:e}");
    assert_eq!(all.samples.len(), gated.samples.len(), "{what}");
    assert!(all.samples.len() as u64 >= all.steps, "{what}");
    for (a, g) in all.samples.iter().zip(&gated.samples) {
        assert_eq!(a, g, "{what}: the sample at {} s", a.time_s);
    }
    assert_eq!(all.positions, gated.positions, "{what}: final positions");
    // The press loads the block: every step solves.
    let (used, launched) = (gated.iterations.used, gated.iterations.launched);
    assert_eq!(used, all.iterations.used, "{what}");
    assert!(
        used >= gated.steps,
        "{what}: {used} iterations in {} steps",
        gated.steps
    );
    assert!(
        launched >= used && launched <= used + gated.steps,
        "{what}: launched {launched}, used {used}, {} steps",
        gated.steps
    );
    // Both record every iteration up to the cap (the gated ones empty once it is done).
    assert_eq!(all.dispatches, gated.dispatches, "{what}");
    assert_eq!(all.iterations.launched, 0, "{what}");
    eprintln!(
        "{what}: {:.2} iterations per step used, {:.2} launched; {} dispatches recorded",
        used as f64 / gated.steps as f64,
        launched as f64 / gated.steps as f64,
        gated.dispatches
    );
}

#[test]
fn gated_solve_equals_the_ungated_one_refined_2x_tolerance_1e_3() {
    check(2.0, 1e-3);
}

#[test]
fn gated_solve_equals_the_ungated_one_refined_2x_tolerance_1e_6() {
    check(2.0, 1e-6);
}

#[test]
fn gated_solve_equals_the_ungated_one_refined_4x_tolerance_1e_3() {
    check(4.0, 1e-3);
}

#[test]
fn gated_solve_equals_the_ungated_one_refined_4x_tolerance_1e_6() {
    check(4.0, 1e-6);
}
