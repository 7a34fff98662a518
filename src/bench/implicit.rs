//! `rheotouch bench --implicit`: the implicit integrator where haptics needs it, on the
//! paper's experiment (the default scene) at dt = 1 ms, its lattice refined 1, 2 and 4
//! times (10 x 5 x 7, 20 x 10 x 14, 40 x 20 x 28): wall time per simulated second and
//! conjugate-gradient iterations per step, timed in the loading phase (from 0.3 s on,
//! where contact and the solve are representative). Real time at 1 kHz is 1 s per
//! simulated second or less.

use std::time::Instant;

use crate::cpu::CpuStepper;
use crate::error::Result;
use crate::stepper::Stepper;

/// One row of the implicit table.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ImplicitRow {
    /// Intervals per axis.
    pub divisions: [u64; 3],
    /// Mass points.
    pub nodes: usize,
    /// Backend and adapter.
    pub backend: String,
    /// Steps timed.
    pub steps: u64,
    /// Wall time per simulated second, s (1 or less: real time at 1 kHz).
    pub wall_s_per_sim_s: f64,
    /// Conjugate-gradient iterations per step (CPU; `None` where the backend does not
    /// report them).
    pub cg_iterations_per_step: Option<f64>,
}

/// The refined default scene with the implicit integrator at 1 ms.
pub fn implicit_scene(refine: f64) -> Result<crate::Scene> {
    let mut scene = crate::sweep::refine(&crate::Scene::default_scene(), refine)?;
    scene.simulation.dt = 1e-3;
    scene.simulation.integrator = crate::scene::IntegratorKind::Implicit;
    Ok(scene)
}

/// Times `st` (already built on [`implicit_scene`]) from 0.3 s simulated for at least
/// `min_s` seconds of wall time (and 20 steps), or until `end_s` simulated. Returns the
/// steps, the wall time (s) and the CG iterations per step (CPU).
pub fn time_implicit(
    st: &mut dyn Stepper,
    min_s: f64,
    end_s: f64,
) -> Result<(u64, f64, Option<f64>)> {
    let warm = (0.3 / st.step_s()).round() as u64;
    st.advance(warm)?;
    st.finish()?;
    let iters = |st: &dyn Stepper| {
        st.as_any()
            .downcast_ref::<CpuStepper>()
            .and_then(|c| c.solve_stats())
            .map(|s| s.total_iterations)
    };
    let it0 = iters(st);
    let start = Instant::now();
    let mut steps = 0u64;
    let mut block = 10u64;
    loop {
        st.advance(block)?;
        st.finish()?;
        steps += block;
        let t = start.elapsed().as_secs_f64();
        if (t >= min_s && steps >= 20) || st.time_s() + block as f64 * st.step_s() > end_s {
            let per = it0
                .zip(iters(st))
                .map(|(a, b)| (b - a) as f64 / steps as f64);
            return Ok((steps, t, per));
        }
        block = (block * 2).min(1000);
    }
}

/// The row of a timing.
pub fn implicit_row(
    scene: &crate::Scene,
    backend: String,
    (steps, wall_s, iterations): (u64, f64, Option<f64>),
) -> ImplicitRow {
    let o = &scene.object;
    let (nodes, _, _) = crate::model::lattice::counts(o.divisions, o.neighbours);
    ImplicitRow {
        divisions: o.divisions,
        nodes: nodes as usize,
        backend,
        steps,
        wall_s_per_sim_s: wall_s / (steps as f64 * scene.step_s()),
        cg_iterations_per_step: iterations,
    }
}
