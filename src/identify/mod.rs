//! Parameter identification from measured force waveforms (PAPER.md section 5): CSV
//! import with units, phase split, a Levenberg-Marquardt fit in log space from several
//! starts (or a staged Nelder-Mead), the covariance, correlations and flags of
//! what the data cannot determine, profiles, a report, and synthetic measurements to try
//! it without a lab.

pub mod compliance;
pub mod fit;
pub mod lm;
pub mod measured;
pub mod nelder_mead;
pub mod options;
pub mod phases;
pub mod problem;
pub mod report;
pub mod synth;
pub mod uncertainty;

pub use fit::{Fit, FitOptions, Method, ProfileRequest, identify};
pub use measured::{Columns, Measured};
pub use phases::Phases;
