//! `rheotouch check`: one scene through both backends, deviations against tolerances.

use std::sync::Arc;

use crate::cpu::CpuStepper;
use crate::error::Result;
use crate::gpu::{GpuContext, GpuStepper};
use crate::model::Model;
use crate::output::chatter;
use crate::run::{OnSample, run_scene};
use crate::scene::Scene;
use crate::stepper::{Sample, Stepper};

/// f32 unit roundoff, 2^-24.
pub const F32_ROUNDOFF: f64 = 5.960_464_477_539_063e-8;

/// The outcome of a CPU/GPU comparison.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CheckReport {
    /// The GPU adapter.
    pub adapter: String,
    /// Steps run on each backend.
    pub steps: u64,
    /// Largest node position deviation at the end, m.
    pub max_position_dev_m: f64,
    /// Its tolerance: `sqrt(steps) * 8 * u * D`, the random-walk accumulation of a few f32
    /// roundings (u = 2^-24) per step of positions up to D: the object's diagonal, or the
    /// distance of the farthest node from the origin where that is larger.
    pub position_tol_m: f64,
    /// Largest force deviation over all samples, tools and constraints, N.
    pub max_force_dev_n: f64,
    /// Peak force magnitude of the CPU run, N.
    pub peak_force_n: f64,
    /// Force tolerance: 1e-3 of the peak, plus what two nodes changing contact state
    /// can contribute: the paper's penalty `lambda p + mu v` jumps by `mu v` when a node
    /// crosses a tool surface with closing speed `v`, and f32 and f64 may put a node that
    /// sits on the surface on different sides. `v` is bounded by the fastest tool plus the
    /// fastest node.
    pub force_tol_n: f64,
    /// The CPU run's chatter: the largest over its tools of the largest second difference
    /// of force between samples, as a fraction of that tool's peak.
    pub cpu_chatter: f64,
    /// The GPU run's chatter, as `cpu_chatter`.
    pub gpu_chatter: f64,
}

impl CheckReport {
    /// Whether both deviations are within tolerance.
    pub fn pass(&self) -> bool {
        self.max_position_dev_m <= self.position_tol_m && self.max_force_dev_n <= self.force_tol_n
    }
}

/// The largest difference of any force component between two sample series (tools and
/// constraints, sample by sample), N.
pub fn max_force_deviation_n(a: &[Sample], b: &[Sample]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| component_deviation_n(forces_n(x), forces_n(y)))
        .fold(0.0, f64::max)
}

/// A sample's forces in the compared order: tools, then constraints, N.
fn forces_n(s: &Sample) -> impl Iterator<Item = &[f64; 3]> {
    s.tool_force_n.iter().chain(&s.constraint_force_n)
}

/// The largest difference of any component between two force lists, N.
fn component_deviation_n<'a>(
    a: impl Iterator<Item = &'a [f64; 3]>,
    b: impl Iterator<Item = &'a [f64; 3]>,
) -> f64 {
    a.zip(b)
        .flat_map(|(p, q)| (0..3).map(move |k| (p[k] - q[k]).abs()))
        .fold(0.0, f64::max)
}

/// The largest difference of any coordinate between two position lists, m.
pub fn max_position_deviation_m(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| (0..3).map(|k| (p[k] - q[k]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max)
}

/// Rows the CPU run may run ahead of the GPU run's comparison (the memory a check takes,
/// whatever its duration).
const LOOKAHEAD_SAMPLES: usize = 4096;

/// What the comparison needs of one CPU sample: its forces (tools, then constraints, N)
/// and its fastest node, m/s.
struct Forces {
    forces: Vec<[f64; 3]>,
    max_speed_m_s: f64,
}

/// Runs `scene` on the CPU reference and on the GPU at once, comparing every sample as it
/// comes (the CPU run a bounded number of samples ahead, so memory does not grow with the
/// duration) and the final node positions.
pub fn compare_backends(scene: &Scene, ctx: Arc<GpuContext>) -> Result<CheckReport> {
    crate::gpu::check_scene(&ctx, scene)?;
    let model = Model::from_scene(scene)?;
    let diag = model.lattice.extent_m().max(1e-3);
    let adapter = ctx.describe();
    let mut cpu = CpuStepper::new(model.clone());
    let mut gpu = GpuStepper::new(ctx, model)?;
    let (tx, rx) = std::sync::mpsc::sync_channel::<Forces>(LOOKAHEAD_SAMPLES);
    let (mut df, mut node_speed) = (0.0f64, 0.0f64);
    let (cpu_run, gpu_run) = std::thread::scope(|scope| {
        let cpu_thread = scope.spawn(|| {
            let tx = tx;
            run_scene(
                scene,
                &mut cpu,
                &mut [&mut OnSample(|s: &Sample| {
                    // The GPU side stopped (its own error): nothing more to compare.
                    let _ = tx.send(Forces {
                        forces: forces_n(s).copied().collect(),
                        max_speed_m_s: s.max_speed_m_s,
                    });
                    Ok(())
                })],
            )
        });
        let gpu_run = run_scene(
            scene,
            &mut gpu,
            &mut [&mut OnSample(|s: &Sample| {
                let Ok(c) = rx.recv() else {
                    // The CPU run ended first (its error is reported).
                    return Ok(());
                };
                node_speed = node_speed.max(c.max_speed_m_s);
                df = df.max(component_deviation_n(c.forces.iter(), forces_n(s)));
                Ok(())
            })],
        );
        drop(rx);
        let cpu_run = cpu_thread.join().unwrap_or_else(|_| {
            Err(crate::error::Error::Output {
                path: "check".into(),
                message: "the CPU reference run panicked".into(),
            })
        });
        (cpu_run, gpu_run)
    });
    let sa = cpu_run?;
    let sb = gpu_run?;
    let max_mu = scene.tools.iter().map(|t| t.mu).fold(0.0, f64::max);
    let tool_speed = scene
        .tools
        .iter()
        .flat_map(|t| t.keyframes.windows(2))
        .map(|w| {
            let d: f64 = (1..4)
                .map(|k| (w[1][k] - w[0][k]).powi(2))
                .sum::<f64>()
                .sqrt();
            d / (w[1][0] - w[0][0])
        })
        .fold(0.0, f64::max);
    let contact_jump = 2.0 * max_mu * (node_speed + tool_speed);
    let (pc, pg) = (cpu.positions_m()?, gpu.positions_m()?);
    let dp = max_position_deviation_m(&pc, &pg);
    // f32 rounds a position to u times its magnitude: the object's diagonal, or the
    // farthest node where the lattice moved (or was placed) farther from the origin.
    let reach = pc
        .iter()
        .map(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt())
        .fold(diag, f64::max);
    Ok(CheckReport {
        adapter,
        steps: sa.steps,
        max_position_dev_m: dp,
        position_tol_m: (sa.steps as f64).sqrt() * 8.0 * F32_ROUNDOFF * reach,
        max_force_dev_n: df,
        peak_force_n: sa.peak_force_n,
        force_tol_n: 1e-3 * sa.peak_force_n + contact_jump,
        cpu_chatter: chatter::worst(&sa.chatter, false),
        gpu_chatter: chatter::worst(&sb.chatter, false),
    })
}
