//! Opening the backend a command asked for: the adapter (or the CPU, with a one-line notice), the stability warnings, the stepper.

use std::sync::Arc;

use anyhow::Result;
use clap::ValueEnum;

use rheotouch::gpu::{GpuContext, GpuStepper, check_scene};
use rheotouch::{CpuStepper, Model, Scene, Stepper};

/// Stepper backends.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ValueEnum)]
pub enum Backend {
    /// GPU when an adapter exists, else CPU with a notice.
    #[default]
    Auto,
    /// GPU (f32, wgpu); fails when there is no adapter.
    Gpu,
    /// CPU reference (f64, rayon).
    Cpu,
}

/// Builds the stepper for `backend`, printing the adapter chosen or the fallback notice,
/// and a warning when the step exceeds the explicit integrator's estimated critical step.
/// A lattice too large for the adapter is refused before its model is built.
pub fn make_stepper(backend: Backend, scene: &Scene) -> Result<Box<dyn Stepper>> {
    let gpu = match backend {
        Backend::Cpu => None,
        _ => match GpuContext::new() {
            Ok(ctx)
                if backend == Backend::Auto && ctx.info.device_type == wgpu::DeviceType::Cpu =>
            {
                eprintln!(
                    "notice: only a software GPU adapter was found ({}); running on the CPU \
                     backend, which is faster there (--backend gpu uses it anyway)",
                    ctx.describe()
                );
                None
            }
            Ok(ctx) => {
                eprintln!("GPU adapter: {}", ctx.describe());
                check_scene(&ctx, scene)?;
                Some(ctx)
            }
            Err(e) if backend == Backend::Auto => {
                eprintln!("notice: {e}; running on the CPU backend instead");
                None
            }
            Err(e) => return Err(e.into()),
        },
    };
    let model = Model::from_scene(scene)?;
    let critical = rheotouch::model::stability::critical_step_s(&model);
    if let Some(w) = rheotouch::model::stability::guard(&model, scene.simulation.dt) {
        eprintln!("warning: {w}");
    }
    if scene.simulation.substeps_auto {
        eprintln!(
            "substeps = \"auto\": {} per dt (step {:.3e} s, estimated critical step {critical:.3e} s)",
            scene.simulation.substeps.count(),
            scene.step_s()
        );
    }
    Ok(match gpu {
        Some(ctx) => Box::new(GpuStepper::new(Arc::new(ctx), model)?),
        None => Box::new(CpuStepper::new(model)),
    })
}

/// The GPU adapter for a command that can also run without one: printed when found; when
/// none is found, `optional` gives `None` with the notice `notice: <why>; <fallback>`,
/// otherwise the error.
pub fn open_gpu(optional: bool, fallback: &str) -> Result<Option<Arc<GpuContext>>> {
    match GpuContext::new() {
        Ok(c) => {
            eprintln!("GPU adapter: {}", c.describe());
            Ok(Some(Arc::new(c)))
        }
        Err(e) if optional => {
            eprintln!("notice: {e}; {fallback}");
            Ok(None)
        }
        Err(e) => Err(e.into()),
    }
}
