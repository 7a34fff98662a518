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
    /// The solve's relative tolerance.
    pub tolerance: f64,
    /// Where measured (`--tolerance` given, CPU): the largest difference of the first
    /// plate's force from that of a solve to [`REFERENCE_TOLERANCE`], over the run up to
    /// the timed window's end (sampled every 10 steps), as a fraction of the reference's
    /// peak force: what the tolerance costs in the force a hand feels.
    pub force_deviation: Option<f64>,
}

/// The tolerance of the reference solve [`force_deviation`] compares with (the solve's
/// own rounding is far below it).
pub const REFERENCE_TOLERANCE: f64 = 1e-10;

/// The largest difference of the first plate's force between the CPU solve of `scene` as
/// it is and one to [`REFERENCE_TOLERANCE`], from the start to `end_s` (sampled every 10
/// steps), as a fraction of the reference's peak force.
pub fn force_deviation(scene: &crate::Scene, end_s: f64) -> Result<f64> {
    let forces = |tol: Option<f64>| -> Result<Vec<f64>> {
        let mut sc = scene.clone();
        if let Some(t) = tol {
            // The reference: an f64 solve to `t`.
            sc.simulation.tolerance = Some(t);
            sc.simulation.solve_precision = crate::scene::SolvePrecision::F64;
        }
        let mut st = CpuStepper::new(crate::Model::from_scene(&sc)?);
        let mut out = Vec::new();
        while st.time_s() < end_s {
            super::check_stop(st.time_s())?;
            st.advance_sampled(10)?;
            for s in st.poll_samples()? {
                out.push(
                    s.tool_force_n
                        .first()
                        .map_or(0.0, |f| (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt()),
                );
            }
        }
        Ok(out)
    };
    let (run, reference) = (forces(None)?, forces(Some(REFERENCE_TOLERANCE))?);
    let peak = reference.iter().fold(0.0f64, |a, &b| a.max(b));
    let worst = run
        .iter()
        .zip(&reference)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f64, f64::max);
    Ok(if peak > 0.0 { worst / peak } else { worst })
}

/// The refined default scene with the implicit integrator at 1 ms (and the solve's
/// tolerance, where given).
pub fn implicit_scene(refine: f64) -> Result<crate::Scene> {
    implicit_scene_at(refine, None)
}

/// [`implicit_scene`] with the solve's relative tolerance `tolerance` (the default where
/// `None`).
pub fn implicit_scene_at(refine: f64, tolerance: Option<f64>) -> Result<crate::Scene> {
    let mut scene = crate::sweep::refine(&crate::Scene::default_scene(), refine)?;
    scene.simulation.dt = 1e-3;
    scene.simulation.integrator = crate::scene::IntegratorKind::Implicit;
    scene.simulation.tolerance = tolerance;
    scene.validate()?;
    Ok(scene)
}

/// Times `st` (already built on [`implicit_scene`]) from 0.3 s simulated: with `window`,
/// exactly that many simulated seconds (the same steps however fast the machine is, so
/// rows and runs compare: the loading phase and the hold cost differently); else for at
/// least `min_s` seconds of wall time (and 20 steps). Either way not past `end_s`
/// simulated. Returns the steps, the wall time (s) and the CG iterations per step (CPU).
pub fn time_implicit(
    st: &mut dyn Stepper,
    min_s: f64,
    end_s: f64,
    window: Option<f64>,
) -> Result<(u64, f64, Option<f64>)> {
    let warm = (0.3 / st.step_s()).round() as u64;
    st.advance(warm)?;
    st.finish()?;
    let iters = |st: &dyn Stepper| st.solve_stats().map(|s| s.total_iterations);
    let last = ((end_s / st.step_s()).floor() as u64).max(warm + 1);
    let target = window.map(|w| (warm + ((w / st.step_s()).round() as u64).max(1)).min(last));
    let it0 = iters(st);
    let start = Instant::now();
    let mut steps = 0u64;
    let mut block = 10u64;
    loop {
        super::check_stop(st.time_s())?;
        if let Some(t) = target {
            block = block.min(t - warm - steps);
        }
        st.advance(block)?;
        st.finish()?;
        steps += block;
        let t = start.elapsed().as_secs_f64();
        let done = match target {
            Some(t) => warm + steps >= t,
            None => (t >= min_s && steps >= 20) || st.time_s() + block as f64 * st.step_s() > end_s,
        };
        if done {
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
    step_s: f64,
    (steps, wall_s, iterations): (u64, f64, Option<f64>),
) -> ImplicitRow {
    let o = &scene.object;
    let (nodes, _, _) = crate::model::lattice::counts(o.divisions, o.neighbours);
    ImplicitRow {
        divisions: o.divisions,
        nodes: nodes as usize,
        backend,
        steps,
        wall_s_per_sim_s: wall_s / (steps as f64 * step_s),
        cg_iterations_per_step: iterations,
        tolerance: scene
            .simulation
            .tolerance
            .unwrap_or(crate::scene::DEFAULT_TOLERANCE),
        force_deviation: None,
    }
}
