//! Outputs, each written whole or not at all ([`atomic`]): the force record's typed columns, the record as CSV, lattice snapshots as VTK,
//! the waveform as SVG, the force's chatter.

pub mod atomic;
pub mod chatter;
pub mod columns;
pub mod csv_out;
pub mod plot;
pub mod thinned;
pub mod vtk;

pub use csv_out::ForceCsv;
pub use thinned::Thinned;
