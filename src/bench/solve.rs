//! `rheotouch bench --dispatch`'s second table: the GPU's implicit solve on the per-phase
//! path, per lattice and tolerance, with its iterations gated (`shaders/cg/cg_gate.wgsl`:
//! none launched after convergence) and with every iteration up to `max_iterations`
//! dispatched (the path of adapters without indirect execution, whose kernels exit at
//! once after convergence), in one run: conjugate-gradient iterations per step (measured
//! on the GPU), dispatches per step (recorded, and those that launch workgroups), the
//! bytes the solve moves per step (the model below, from the measured iterations) and the
//! wall time per step. A third row per case is the model of the per-phase solve as it
//! was before the search direction was folded into the product and the iterations gated
//! (five kernels per iteration, every one up to the cap launched), for comparison.
//!
//! Each run starts from the default scene's loading phase after a short warm-up, as
//! [`super::dispatch`] does. On lavapipe the wall times say nothing about a GPU; the
//! counts and the bytes do.

use crate::error::Result;
use crate::gpu::fused::FusedMode;
use crate::gpu::{GpuContext, GpuStepper};
use crate::scene::{IntegratorKind, Scene};
use crate::stepper::Stepper;

/// One row of the solve table.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SolveRow {
    /// Intervals per axis.
    pub divisions: [u64; 3],
    /// The solve's relative tolerance.
    pub tolerance: f64,
    /// "gated", "every iteration" or "before (model)".
    pub path: String,
    /// Steps timed (0 for the model row).
    pub steps: u64,
    /// Conjugate-gradient iterations per step that updated the solution.
    pub iterations_per_step: f64,
    /// Compute dispatches recorded per step.
    pub dispatches_recorded_per_step: f64,
    /// Dispatches per step that launched workgroups (those of a gated iteration after
    /// convergence launch none).
    pub dispatches_launched_per_step: f64,
    /// Solver vector passes per iteration (each a read or a write of one vec4 per node).
    pub vector_passes_per_iteration: u32,
    /// Bytes the solve moves per step, by [`solve_bytes_per_step`].
    pub solve_bytes_per_step: f64,
    /// Wall time per step, s (None for the model row).
    pub wall_s_per_step: Option<f64>,
}

/// Vector passes per iteration of the per-phase solve: the search kernel reads Z and the
/// last direction and writes the direction and AP (4); the update reads X, P, R, AP and
/// DI and writes X, R and Z (8).
pub const PASSES_PER_ITERATION: u32 = 12;
/// The same before the direction was folded into the product: the product read P and
/// wrote AP (2), the update read X, P, R, AP and DI and wrote X and R (7), the direction
/// kernel read DI, R and P and wrote P (4).
pub const PASSES_PER_ITERATION_BEFORE: u32 = 13;
/// Kernels per iteration: search, alpha, update, beta (gate); before: matvec, alpha,
/// update, beta, direction.
pub const KERNELS_PER_ITERATION: u32 = 4;
/// Kernels per iteration before the fold.
pub const KERNELS_PER_ITERATION_BEFORE: u32 = 5;

/// The model of the bytes one step's solve moves on `n` nodes with `slots` link slots
/// per node: per iteration `passes` vec4 passes over the nodes, the system's link data
/// read from both ends of every link (2 vec4 per slot), the constraint mask per node and
/// the two scalar kernels' partial sums (one vec4 per node workgroup of 64, each written
/// once and read once); and once per step the start's product and residual (the same
/// link data, 6 passes). The plates' and cells' blocks and the scalars are left out.
pub fn solve_bytes_per_step(n: u64, slots: u64, iterations: f64, passes: u32) -> f64 {
    let links = 2.0 * 16.0 * (n * slots) as f64;
    let partials = 2.0 * 2.0 * 16.0 * n.div_ceil(64) as f64;
    let per_iteration = links + (passes as f64 * 16.0 + 8.0) * n as f64 + partials;
    let start = links + 6.0 * 16.0 * n as f64;
    start + iterations * per_iteration
}

/// The lattices of the table when none are given: the default scene refined 2 and 4
/// times, and 64 x 64 x 64 in the default box.
pub const DEFAULT_LATTICES: [[u64; 3]; 3] = [[20, 10, 14], [40, 20, 28], [64, 64, 64]];

/// The tolerances of the table when none are given.
pub const DEFAULT_TOLERANCES: [f64; 2] = [1e-3, 1e-6];

/// The default scene, implicit at 1 ms, on `divisions` (the material of the paper's
/// block), solved to `tolerance`.
pub fn solve_scene(divisions: [u64; 3], tolerance: f64) -> Result<Scene> {
    let mut scene = Scene::default_scene();
    scene.object.divisions = divisions;
    scene.simulation.integrator = IntegratorKind::Implicit;
    scene.simulation.dt = 1e-3;
    scene.simulation.tolerance = Some(tolerance);
    scene.validate()?;
    Ok(scene)
}

/// The table's rows on `ctx`, each handed to `row` as soon as it is measured: per lattice
/// and tolerance the gated path, the path that dispatches every iteration, and the model
/// of the path before. The gated path runs sampled batches until `min_s` of wall time has
/// passed, the other the same steps.
pub fn solve_rows<E: From<crate::Error>>(
    ctx: &std::sync::Arc<GpuContext>,
    min_s: f64,
    lattices: &[[u64; 3]],
    tolerances: &[f64],
    mut row: impl FnMut(SolveRow) -> std::result::Result<(), E>,
) -> std::result::Result<(), E> {
    for &divisions in lattices {
        for &tolerance in tolerances {
            let scene = solve_scene(divisions, tolerance)?;
            let model = crate::Model::from_scene(&scene)?;
            let n = model.lattice.node_count() as u64;
            let slots = model.lattice.slots_per_node() as u64;
            let cap = model.integrator.max_iterations as f64;
            let mut measured = Vec::new();
            // The second path steps exactly as many steps as the first took.
            let mut window: Option<u64> = None;
            for gated in [true, false] {
                let mut st = GpuStepper::new(ctx.clone(), model.clone())?;
                st.set_fused(FusedMode::Off)?;
                if let Err(e) = st.set_gated(gated) {
                    eprintln!("{divisions:?}: {e}");
                    continue;
                }
                super::dispatch::warm_up(&mut st)?;
                let d0 = st.dispatches();
                let i0 = st.solver_iterations()?.unwrap_or_default();
                let (steps, wall) = match window {
                    None => super::dispatch::time_sampled(
                        &mut st,
                        &scene,
                        min_s,
                        scene.simulation.duration,
                    )?,
                    Some(steps) => time_steps(&mut st, &scene, steps)?,
                };
                window = Some(steps);
                let d = (st.dispatches() - d0) as f64 / steps as f64;
                let i1 = st.solver_iterations()?.unwrap_or_default();
                let used = (i1.used - i0.used) as f64 / steps as f64;
                let launched_iterations = (i1.launched - i0.launched) as f64 / steps as f64;
                // Recorded: the fixed phases and every iteration up to the cap.
                let fixed = d - KERNELS_PER_ITERATION as f64 * cap;
                let launched = if gated {
                    fixed + KERNELS_PER_ITERATION as f64 * launched_iterations
                } else {
                    d
                };
                measured.push((used, fixed));
                row(SolveRow {
                    divisions,
                    tolerance,
                    path: if gated { "gated" } else { "every iteration" }.into(),
                    steps,
                    iterations_per_step: used,
                    dispatches_recorded_per_step: d,
                    dispatches_launched_per_step: launched,
                    vector_passes_per_iteration: PASSES_PER_ITERATION,
                    solve_bytes_per_step: solve_bytes_per_step(
                        n,
                        slots,
                        used,
                        PASSES_PER_ITERATION,
                    ),
                    wall_s_per_step: Some(wall / steps as f64),
                })?;
            }
            if let Some(&(used, fixed)) = measured.first() {
                let before = fixed + KERNELS_PER_ITERATION_BEFORE as f64 * cap;
                row(SolveRow {
                    divisions,
                    tolerance,
                    path: "before (model)".into(),
                    steps: 0,
                    iterations_per_step: used,
                    dispatches_recorded_per_step: before,
                    dispatches_launched_per_step: before,
                    vector_passes_per_iteration: PASSES_PER_ITERATION_BEFORE,
                    solve_bytes_per_step: solve_bytes_per_step(
                        n,
                        slots,
                        used,
                        PASSES_PER_ITERATION_BEFORE,
                    ),
                    wall_s_per_step: None,
                })?;
            }
        }
    }
    Ok(())
}

/// Steps `st` exactly `steps` steps (a whole number of output intervals, as
/// [`super::dispatch::time_sampled`] takes them) in sampled batches; returns them and
/// the wall time, s.
fn time_steps(st: &mut GpuStepper, scene: &Scene, steps: u64) -> Result<(u64, f64)> {
    let per = (scene.sample_interval_s() / st.step_s()).round().max(1.0) as u64;
    let start = std::time::Instant::now();
    let mut done = 0;
    while done < steps {
        super::check_stop(st.time_s())?;
        st.advance_sampled(per)?;
        st.poll_samples()?;
        done += per;
    }
    st.finish()?;
    st.poll_samples()?;
    Ok((done, start.elapsed().as_secs_f64()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bytes_model_counts_the_passes_and_the_link_data() {
        // 1000 nodes, 13 slots, 2 iterations at 12 passes.
        let b = solve_bytes_per_step(1000, 13, 2.0, 12);
        let links = 2.0 * 16.0 * 13_000.0;
        let partials = 4.0 * 16.0 * 16.0;
        let iteration = links + (12.0 * 16.0 + 8.0) * 1000.0 + partials;
        assert_eq!(b, links + 96_000.0 + 2.0 * iteration);
        // One pass fewer per iteration saves 16 bytes per node per iteration.
        let before = solve_bytes_per_step(1000, 13, 2.0, 13);
        assert_eq!(before - b, 2.0 * 16.0 * 1000.0);
    }
}
