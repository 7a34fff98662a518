//! rheotouch: a simulator of soft rheological objects (dough, clay) for haptic rendering.
//!
//! A box object is a lattice of mass points joined by three-element links (a spring `K`
//! in parallel with a damper `C1`, in series with a damper `C2`); rigid tools press into it
//! through a penalty force. SI units throughout (m, kg, s, N). See README.md and docs/ for
//! the model, the scene format and the outputs.
//!
//! Data flows one way: [`scene`] (TOML, loaded with its paths resolved, builds the
//! [`Model`]) -> [`model`] (lattice, grid, links; knows nothing of scenes or GPUs) ->
//! [`kinematics`] (tool and constraint motion per step) -> a [`Stepper`]
//! ([`cpu::CpuStepper`] or [`gpu::GpuStepper`]; the trait has no wgpu types) ->
//! [`Sample`]s -> [`output`], the viewer or the haptic thread. The CPU twins of the
//! shaders are in [`cpu::kernels`], one file per WGSL kernel.

pub mod bench;
pub mod check;
pub mod contact;
pub mod cpu;
pub mod error;
pub mod gpu;
pub mod haptics;
pub mod identify;
pub mod keyframes;
pub mod kinematics;
pub mod model;
pub mod output;
pub mod run;
pub mod scene;
pub mod schedule;
pub mod simulation;
pub mod stepper;
pub mod sweep;
pub mod view;

pub use cpu::CpuStepper;
pub use error::{Error, Result};
pub use model::Model;
pub use scene::Scene;
pub use simulation::{Backend, GpuSource, Notice, Simulation};
pub use stepper::{LiveParams, Sample, Stepper, ToolState};
