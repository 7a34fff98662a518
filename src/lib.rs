//! rheotouch: a simulator of soft rheological objects (dough, clay) for haptic rendering.
//!
//! A box object is a lattice of mass points joined by three-element links (a spring `K`
//! in parallel with a damper `C1`, in series with a damper `C2`); rigid tools press into it
//! through a penalty force. SI units throughout (m, kg, s, N). See README.md for the model,
//! the scene format and the outputs.
//!
//! Data flows one way: [`scene`] (TOML) -> [`model`] (lattice, links) -> a [`Stepper`]
//! ([`cpu::CpuStepper`]) -> [`Sample`]s -> [`output`].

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
pub mod stepper;
pub mod sweep;
pub mod view;

pub use cpu::CpuStepper;
pub use error::{Error, Result};
pub use model::Model;
pub use scene::Scene;
pub use stepper::{LiveParams, Sample, Stepper, ToolState};
