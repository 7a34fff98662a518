//! The `--backend` option and the front door's notices on stderr.

use std::sync::Arc;

use anyhow::Result;
use clap::ValueEnum;

use rheotouch::gpu::GpuContext;
use rheotouch::{Notice, Scene, Simulation, Stepper};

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

impl From<Backend> for rheotouch::Backend {
    fn from(b: Backend) -> Self {
        match b {
            Backend::Auto => rheotouch::Backend::Auto,
            Backend::Gpu => rheotouch::Backend::Gpu,
            Backend::Cpu => rheotouch::Backend::Cpu,
        }
    }
}

/// Prints the front door's notices, one line each, on stderr.
pub fn print_notices(notices: &[Notice]) {
    for n in notices {
        eprintln!("{n}");
    }
}

/// Opens `scene` on `backend` through [`Simulation::open`], printing its notices (the
/// adapter chosen or the fallback, the stability warning, the resolved substeps).
pub fn make_stepper(backend: Backend, scene: &Scene) -> Result<Box<dyn Stepper>> {
    let sim = Simulation::open(scene, backend.into())?;
    print_notices(&sim.notices);
    Ok(sim.into_stepper())
}

/// The GPU adapter for a command that can also run without one
/// ([`rheotouch::simulation::open_gpu`]), its notice printed.
pub fn open_gpu(optional: bool, fallback: &str) -> Result<Option<Arc<GpuContext>>> {
    let (ctx, notices) = rheotouch::simulation::open_gpu(optional, fallback)?;
    print_notices(&notices);
    Ok(ctx)
}
