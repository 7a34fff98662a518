//! `rheotouch bench --dispatch`: the default scene (the paper's experiment) on each
//! stepping path, symplectic at 0.1 ms and implicit at 1 ms: wall time per simulated
//! second and, on the GPU, compute dispatches per simulated second, for the CPU, the GPU's
//! per-phase kernels and its fused kernels ([`crate::gpu::fused`]), in one run. Each path
//! steps as `run` does (one sampled batch per output row), timed after a short warm-up
//! from the start of the loading phase.

use std::time::Instant;

use crate::error::Result;
use crate::gpu::fused::FusedMode;
use crate::gpu::{GpuContext, GpuStepper};
use crate::scene::{IntegratorKind, Scene};
use crate::stepper::Stepper;

/// One row of the dispatch table.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DispatchRow {
    /// Intervals per axis.
    pub divisions: [u64; 3],
    /// "symplectic" or "implicit".
    pub integrator: String,
    /// Step, s.
    pub dt_s: f64,
    /// "cpu", "gpu per-phase" or "gpu fused".
    pub path: String,
    /// Backend and adapter.
    pub backend: String,
    /// Steps timed.
    pub steps: u64,
    /// Wall time per simulated second, s (1 or less: real time).
    pub wall_s_per_sim_s: f64,
    /// Compute dispatches per simulated second (GPU paths).
    pub dispatches_per_sim_s: Option<f64>,
    /// This path's wall time over the CPU's in the same run.
    pub vs_cpu: Option<f64>,
}

/// The default scene with `integrator` at `dt_s` (output every 1 ms), its lattice
/// refined `refine` times per axis as the sweep refines it (the same material).
pub fn dispatch_scene(integrator: IntegratorKind, dt_s: f64, refine: f64) -> Result<Scene> {
    let mut scene = crate::sweep::refine(&Scene::default_scene(), refine)?;
    scene.simulation.integrator = integrator;
    scene.simulation.dt = dt_s;
    Ok(scene)
}

/// Simulated time every path steps untimed before it is timed, s.
const WARM_S: f64 = 0.02;

/// Steps `st` through the warm-up ([`WARM_S`]) and waits for it.
pub(crate) fn warm_up(st: &mut dyn Stepper) -> Result<()> {
    st.advance((WARM_S / st.step_s()).round() as u64)?;
    st.finish()
}

/// Times `st` on `scene`: sampled batches of one output interval until at least `min_s`
/// of wall time has passed (or `end_s` simulated is reached). Returns the steps and the
/// wall time, s.
pub fn time_sampled(
    st: &mut dyn Stepper,
    scene: &Scene,
    min_s: f64,
    end_s: f64,
) -> Result<(u64, f64)> {
    let per = (scene.sample_interval_s() / st.step_s()).round().max(1.0) as u64;
    let start = Instant::now();
    let mut steps = 0u64;
    loop {
        super::check_stop(st.time_s())?;
        st.advance_sampled(per)?;
        st.poll_samples()?;
        steps += per;
        if steps.is_multiple_of(8 * per) {
            st.finish()?;
            st.poll_samples()?;
            let t = start.elapsed().as_secs_f64();
            if t >= min_s || st.time_s() + 8.0 * per as f64 * st.step_s() > end_s {
                return Ok((steps, t));
            }
        }
    }
}

/// The table: per refinement of the default lattice (`refines`; empty: 1) and
/// integrator, the CPU, then (with `ctx`) the GPU per-phase and fused paths (a path the
/// adapter cannot run is left out with a note on stderr).
pub fn dispatch_rows(
    ctx: Option<&std::sync::Arc<GpuContext>>,
    min_s: f64,
    refines: &[f64],
) -> Result<Vec<DispatchRow>> {
    let mut rows = Vec::new();
    let refines = if refines.is_empty() {
        &[1.0][..]
    } else {
        refines
    };
    let cases = refines.iter().flat_map(|&r| {
        [
            ("symplectic", IntegratorKind::Symplectic, 1e-4, r),
            ("implicit", IntegratorKind::Implicit, 1e-3, r),
        ]
    });
    for (name, kind, dt, refine) in cases {
        let scene = dispatch_scene(kind, dt, refine)?;
        let model = crate::Model::from_scene(&scene)?;
        let end = scene.simulation.duration;
        let row = |path: &str,
                   st: &mut dyn Stepper,
                   dispatches: Option<u64>,
                   (steps, wall): (u64, f64)| {
            let sim = steps as f64 * dt;
            DispatchRow {
                divisions: scene.object.divisions,
                integrator: name.into(),
                dt_s: dt,
                path: path.into(),
                backend: st.backend_name(),
                steps,
                wall_s_per_sim_s: wall / sim,
                dispatches_per_sim_s: dispatches.map(|d| d as f64 / sim),
                vs_cpu: None,
            }
        };
        let mut cpu = crate::cpu::CpuStepper::new(model.clone());
        warm_up(&mut cpu)?;
        let t = time_sampled(&mut cpu, &scene, min_s, end)?;
        let cpu_row = row("cpu", &mut cpu, None, t);
        let cpu_wall = cpu_row.wall_s_per_sim_s;
        rows.push(cpu_row);
        let Some(ctx) = ctx else { continue };
        for (path, mode) in [
            ("gpu per-phase", FusedMode::Off),
            ("gpu fused", FusedMode::On),
        ] {
            let mut st = match GpuStepper::new(ctx.clone(), model.clone()) {
                Ok(st) => st,
                Err(e) => {
                    eprintln!("{name} {path}: {e}");
                    continue;
                }
            };
            if let Err(e) = st.set_fused(mode) {
                eprintln!("{name} {path}: {e}");
                continue;
            }
            // The warm-up's dispatches are not counted.
            warm_up(&mut st)?;
            let d0 = st.dispatches();
            let t = time_sampled(&mut st, &scene, min_s, end)?;
            let d = st.dispatches() - d0;
            let mut r = row(path, &mut st, Some(d), t);
            r.vs_cpu = Some(r.wall_s_per_sim_s / cpu_wall);
            rows.push(r);
        }
    }
    Ok(rows)
}
