//! Parameter identification from measured force waveforms (PAPER.md section 5): CSV
//! import with units, phase split, a staged Nelder-Mead fit in log space, uncertainty from
//! the Jacobian, a report, and synthetic measurements to try it without a lab.

pub mod fit;
pub mod measured;
pub mod phases;
pub mod report;
pub mod synth;

pub use fit::{Fit, FitOptions, identify};
pub use measured::{Columns, Measured};
pub use phases::Phases;
