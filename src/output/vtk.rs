//! Lattice snapshots as legacy-format VTK structured grids (ParaView, VisIt), with the
//! displacement (m) and velocity (m/s) as point data.

use std::fmt::Write as _;
use std::path::Path;

use crate::error::{Error, Result};
use crate::run::RunObserver;
use crate::stepper::Stepper;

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
    super::atomic::write(path, s.as_bytes())
}

/// Snapshots of a run into a folder, `lattice_00000.vtk` on, every `every_s` of simulated
/// time (a [`RunObserver`]).
pub struct Snapshots {
    dir: std::path::PathBuf,
    every_s: f64,
    next_s: f64,
    points_per_axis: [u64; 3],
    rest_m: Vec<[f64; 3]>,
    /// Snapshots written so far.
    pub written: u32,
}

impl Snapshots {
    /// Snapshots of `stepper`'s lattice into `dir` (created if missing) every `every_s` s.
    pub fn new(dir: &Path, every_s: f64, stepper: &dyn Stepper) -> Result<Snapshots> {
        std::fs::create_dir_all(dir).map_err(|e| Error::Output {
            path: dir.display().to_string(),
            message: format!("cannot create the VTK folder: {e}"),
        })?;
        let lat = &stepper.model().lattice;
        let p = lat.points;
        Ok(Snapshots {
            dir: dir.to_path_buf(),
            every_s,
            next_s: 0.0,
            points_per_axis: [p[0] as u64, p[1] as u64, p[2] as u64],
            rest_m: lat.rest_m.clone(),
            written: 0,
        })
    }
}

impl RunObserver for Snapshots {
    fn state_every_s(&self) -> Option<f64> {
        Some(self.every_s)
    }

    fn state(&mut self, t_s: f64, stepper: &mut dyn Stepper) -> Result<()> {
        if t_s + 1e-9 < self.next_s {
            return Ok(());
        }
        while self.next_s <= t_s + 1e-9 {
            self.next_s += self.every_s;
        }
        let path = self.dir.join(format!("lattice_{:05}.vtk", self.written));
        write_snapshot(
            &path,
            t_s,
            self.points_per_axis,
            &stepper.positions_m()?,
            &self.rest_m,
            &stepper.velocities_m_s()?,
        )?;
        self.written += 1;
        Ok(())
    }
}
