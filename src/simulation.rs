//! The front door: [`Simulation::open`] chooses a backend for a scene and opens it, the one
//! place that does. The command line, the Python bindings and the viewer all open their
//! simulations here.
//!
//! The rule: [`Backend::Cpu`] is the f64 reference; [`Backend::Gpu`] insists on a GPU
//! adapter (a software one such as Mesa's lavapipe included) and is an error without one;
//! [`Backend::Auto`] takes a hardware adapter when there is one and otherwise the CPU,
//! which is also faster than a software adapter on the same cores. The adapter search
//! honours `WGPU_BACKEND` and `WGPU_ADAPTER_NAME` ([`GpuContext::new`]). What was chosen
//! and why comes back as [`Notice`]s for the caller to show; nothing here prints.

use std::fmt;
use std::sync::Arc;

use crate::cpu::CpuStepper;
use crate::error::{Error, Result};
use crate::gpu::{GpuContext, GpuStepper, check_scene};
use crate::model::{Model, stability};
use crate::scene::Scene;
use crate::stepper::Stepper;

/// Which backend steps a scene.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub enum Backend {
    /// A hardware GPU adapter when there is one, else the CPU (with a notice).
    #[default]
    Auto,
    /// The GPU (f32, wgpu), software adapters included; an error without an adapter.
    Gpu,
    /// The CPU reference (f64, rayon).
    Cpu,
}

impl Backend {
    /// The name on the command line and in Python: `auto`, `gpu` or `cpu`.
    pub fn name(self) -> &'static str {
        match self {
            Backend::Auto => "auto",
            Backend::Gpu => "gpu",
            Backend::Cpu => "cpu",
        }
    }
}

impl std::str::FromStr for Backend {
    type Err = Error;

    /// `auto`, `gpu` or `cpu` (case-insensitive); anything else is [`Error::BadOption`].
    fn from_str(s: &str) -> Result<Backend> {
        match s.trim().to_ascii_lowercase().as_str() {
            "auto" => Ok(Backend::Auto),
            "gpu" => Ok(Backend::Gpu),
            "cpu" => Ok(Backend::Cpu),
            _ => Err(Error::BadOption {
                option: "backend".into(),
                message: format!("{s:?}: use \"auto\", \"cpu\" or \"gpu\""),
            }),
        }
    }
}

/// Something the caller should tell the user about how a simulation was opened.
#[derive(Debug, Clone, PartialEq)]
pub enum Notice {
    /// The GPU adapter chosen (its name, backend and driver).
    Adapter(String),
    /// `auto` found only a software adapter and runs on the CPU instead.
    SoftwareAdapter(String),
    /// No adapter could be opened; the run goes on without one (`fallback` says how).
    NoAdapter {
        /// Why no adapter was opened.
        why: String,
        /// What runs instead.
        fallback: String,
    },
    /// The explicit step is over its estimated critical step ([`stability::guard`]).
    Stability(String),
    /// A value accepted but far outside what it models ([`Scene::notices`]).
    Unusual(String),
    /// `substeps = "auto"` was resolved to this many substeps per `dt`.
    AutoSubsteps {
        /// Substeps per `dt`.
        count: u64,
        /// The integrator's step, s.
        step_s: f64,
        /// The explicit integrator's estimated critical step, s.
        critical_s: f64,
    },
}

impl fmt::Display for Notice {
    /// One line, as the command line prints it (`GPU adapter: ...`, `notice: ...`,
    /// `warning: ...`).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Notice::Adapter(d) => write!(f, "GPU adapter: {d}"),
            Notice::SoftwareAdapter(d) => write!(
                f,
                "notice: only a software GPU adapter was found ({d}); running on the CPU \
                 backend, which is faster there (--backend gpu uses it anyway)"
            ),
            Notice::NoAdapter { why, fallback } => write!(f, "notice: {why}; {fallback}"),
            Notice::Stability(w) => write!(f, "warning: {w}"),
            Notice::Unusual(w) => write!(f, "notice: {w}"),
            Notice::AutoSubsteps {
                count,
                step_s,
                critical_s,
            } => write!(
                f,
                "substeps = \"auto\": {count} per dt (step {step_s:.3e} s, estimated critical \
                 step {critical_s:.3e} s)"
            ),
        }
    }
}

/// Where [`Simulation::open_with`] finds its GPU, when it wants one.
#[derive(Debug, Clone, Default)]
pub enum GpuSource {
    /// Search for an adapter ([`GpuContext::new`]).
    #[default]
    Search,
    /// Use this device (the viewer's, which also presents to its window).
    Context(Arc<GpuContext>),
}

/// An open simulation: its stepper and what the caller should say about how it was opened.
pub struct Simulation {
    /// The backend's stepper, at rest at t = 0.
    pub stepper: Box<dyn Stepper>,
    /// What was chosen and why, in the order it happened.
    pub notices: Vec<Notice>,
}

impl fmt::Debug for Simulation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Simulation")
            .field("backend", &self.stepper.backend_name())
            .field("notices", &self.notices)
            .finish()
    }
}

impl Simulation {
    /// Opens `scene` on `backend` (see the module docs for the rule). The scene is
    /// validated first (a scene changed in code gets the checks a loaded one got: a
    /// negative mass is [`Error::Invalid`], not a stepper that makes NaNs); a lattice
    /// too large for the adapter is refused before its model is built.
    pub fn open(scene: &Scene, backend: Backend) -> Result<Simulation> {
        Simulation::open_with(scene, backend, GpuSource::Search)
    }

    /// As [`Simulation::open`], taking the GPU from `gpu`.
    pub fn open_with(scene: &Scene, backend: Backend, gpu: GpuSource) -> Result<Simulation> {
        scene.validate()?;
        let mut notices: Vec<Notice> = scene.notices().into_iter().map(Notice::Unusual).collect();
        let ctx = choose_gpu(backend, gpu, &mut notices)?;
        if let Some(ctx) = &ctx {
            check_scene(ctx, scene)?;
        }
        let model = Model::from_scene(scene)?;
        let critical_s = stability::critical_step_s(&model);
        if let Some(w) = stability::guard(&model, scene.simulation.dt) {
            notices.push(Notice::Stability(w));
        }
        if model.substeps_auto {
            notices.push(Notice::AutoSubsteps {
                count: model.substeps,
                step_s: model.h_s,
                critical_s,
            });
        }
        let stepper: Box<dyn Stepper> = match ctx {
            Some(ctx) => Box::new(GpuStepper::new(ctx, model)?),
            None => Box::new(CpuStepper::new(model)),
        };
        Ok(Simulation { stepper, notices })
    }

    /// The stepper alone.
    pub fn into_stepper(self) -> Box<dyn Stepper> {
        self.stepper
    }
}

/// The GPU a command that can also run without one should use: with `optional`, no
/// adapter gives `None` and a [`Notice::NoAdapter`] whose fallback is `fallback`;
/// otherwise no adapter is an error. A software adapter is used (benchmarks and checks
/// want it). The adapter chosen is a [`Notice::Adapter`].
pub fn open_gpu(optional: bool, fallback: &str) -> Result<(Option<Arc<GpuContext>>, Vec<Notice>)> {
    match GpuContext::new() {
        Ok(c) => {
            let notice = Notice::Adapter(c.describe());
            Ok((Some(Arc::new(c)), vec![notice]))
        }
        Err(e) if optional => Ok((
            None,
            vec![Notice::NoAdapter {
                why: e.to_string(),
                fallback: fallback.to_string(),
            }],
        )),
        Err(e) => Err(e),
    }
}

/// The adapter rule of [`Simulation::open`]: `None` for the CPU.
fn choose_gpu(
    backend: Backend,
    gpu: GpuSource,
    notices: &mut Vec<Notice>,
) -> Result<Option<Arc<GpuContext>>> {
    if backend == Backend::Cpu {
        return Ok(None);
    }
    let found = match gpu {
        GpuSource::Context(c) => Ok(c),
        GpuSource::Search => GpuContext::new().map(Arc::new),
    };
    match found {
        Ok(ctx) if backend == Backend::Auto && ctx.info.device_type == wgpu::DeviceType::Cpu => {
            notices.push(Notice::SoftwareAdapter(ctx.describe()));
            Ok(None)
        }
        Ok(ctx) => {
            notices.push(Notice::Adapter(ctx.describe()));
            Ok(Some(ctx))
        }
        Err(e) if backend == Backend::Auto => {
            notices.push(Notice::NoAdapter {
                why: e.to_string(),
                fallback: "running on the CPU backend instead".into(),
            });
            Ok(None)
        }
        Err(e) => Err(e),
    }
}
