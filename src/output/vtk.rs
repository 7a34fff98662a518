//! Lattice snapshots as legacy-format VTK structured grids (ParaView, VisIt), with the
//! displacement (m) and velocity (m/s) as point data.

use std::fmt::Write as _;
use std::path::Path;

use crate::error::{Error, Result};

/// Writes one snapshot. `points_per_axis` is `divisions + 1`; positions in node order.
pub fn write_snapshot(
    path: &Path,
    time_s: f64,
    points_per_axis: [u64; 3],
    positions_m: &[[f64; 3]],
    rest_m: &[[f64; 3]],
    velocities_m_s: &[[f64; 3]],
) -> Result<()> {
    let n = positions_m.len();
    let mut s = String::with_capacity(n * 120 + 256);
    let _ = writeln!(s, "# vtk DataFile Version 3.0");
    let _ = writeln!(s, "rheotouch lattice at t = {time_s:.6} s (SI units)");
    let _ = writeln!(s, "ASCII\nDATASET STRUCTURED_GRID");
    let p = points_per_axis;
    let _ = writeln!(s, "DIMENSIONS {} {} {}", p[0], p[1], p[2]);
    let _ = writeln!(s, "POINTS {n} double");
    for x in positions_m {
        let _ = writeln!(s, "{:e} {:e} {:e}", x[0], x[1], x[2]);
    }
    let _ = writeln!(s, "POINT_DATA {n}\nVECTORS displacement_m double");
    for (x, r) in positions_m.iter().zip(rest_m) {
        let _ = writeln!(s, "{:e} {:e} {:e}", x[0] - r[0], x[1] - r[1], x[2] - r[2]);
    }
    let _ = writeln!(s, "VECTORS velocity_m_s double");
    for v in velocities_m_s {
        let _ = writeln!(s, "{:e} {:e} {:e}", v[0], v[1], v[2]);
    }
    std::fs::write(path, s).map_err(|e| Error::io(path, e))
}
