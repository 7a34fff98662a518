//! rheotouch: a simulator of soft rheological objects (dough, clay) that a person can feel
//! through a haptic device.
//!
//! A box object is a lattice of mass points joined by three-element links (a spring `K`
//! in parallel with a damper `C1`, in series with a damper `C2`); rigid tools press into it
//! through a penalty force. SI units throughout (m, kg, s, N). README.md and docs/ describe
//! the model, the scene format and the outputs.
//!
//! # Embedding
//!
//! Load a [`Scene`], open it through the front door [`Simulation::open`] (it chooses the
//! backend and says why in its [`Notice`]s), then drive the [`Stepper`] it returns: advance
//! it, read [`Sample`]s of the forces, and set tool poses from outside with
//! [`ToolState`]. `examples/embed.rs` does all of that in under 50 lines:
//!
//! ```no_run
//! use rheotouch::{Backend, Scene, Simulation, ToolState};
//!
//! let scene = Scene::default_scene();
//! let mut stepper = Simulation::open(&scene, Backend::Cpu)?.into_stepper();
//! stepper.advance(5_000)?; // 0.5 s at the default 0.1 ms step
//! let force_n = stepper.sample()?.tool_force_n[0];
//! stepper.set_tool_state(0, Some(ToolState::at_position([0.012, 0.025, 0.035], [0.0; 3], stepper.time_s())));
//! # let _ = force_n;
//! # Ok::<(), rheotouch::Error>(())
//! ```
//!
//! Whole runs go through [`run::run_scene`] with [`run::RunObserver`]s (the CSV, VTK
//! snapshots and frames of [`output`] and [`view`] are observers); a haptic device runs a
//! servo loop against a stepper through [`haptics`]; [`identify`] fits the material to a
//! measured force; [`sweep`] measures speed against error.
//!
//! # How a step is made
//!
//! Data flows one way: [`scene`] (data, as read from TOML) builds the [`Model`]
//! ([`model`]: lattice, links, tools; it knows nothing of scenes or GPUs); a backend steps
//! it in the order of [`schedule`] (the CPU reference in f64, the GPU's WGSL kernels in
//! f32, each kernel with a CPU twin of the same name); [`Sample`]s come back without
//! blocking.
//!
//! The backends' own modules (`cpu`, `gpu`, their kernels, the contact geometry, the
//! benchmarks) are public for the command line, the Python bindings, the benchmarks and
//! white-box tests, but hidden from these docs: they are not an interface to build on.

#![warn(missing_docs)]

pub mod error;
pub mod files;
pub mod haptics;
pub mod identify;
pub mod model;
pub mod output;
pub mod run;
pub mod scene;
pub mod schedule;
pub mod simulation;
pub mod stepper;
pub mod sweep;
pub mod view;

#[doc(hidden)]
pub mod bench;
#[doc(hidden)]
pub mod check;
#[doc(hidden)]
pub mod contact;
#[doc(hidden)]
pub mod cpu;
#[doc(hidden)]
pub mod gpu;
#[doc(hidden)]
pub mod keyframes;
#[doc(hidden)]
pub mod kinematics;

pub use cpu::{CpuStepper, SolveStats};
pub use error::{Error, Result};
pub use gpu::{GpuContext, GpuResident, GpuStepper};
pub use haptics::{
    DeviceSpecs, HapticDevice, HapticSetup, OpenHapticsDevice, ScriptedDevice, SessionReport,
    run_session,
};
pub use model::Model;
pub use output::chatter::Chatter;
pub use run::{RunObserver, RunSummary, record_samples, run_scene};
pub use scene::Scene;
pub use simulation::{Backend, GpuSource, Notice, Simulation};
pub use stepper::{LiveParams, Sample, Stepper, ToolState};
