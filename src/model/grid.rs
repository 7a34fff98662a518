//! The structured grid of a 3D lattice: cells, points and spacing, and the node index of
//! a grid point. The contact geometry on it (faces, sides) is in
//! [`crate::cpu::kernels::contact_common`].

use glam::DVec3;

use super::Lattice;

/// The structured grid of a 3D lattice (every axis with divisions).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    /// Intervals (cells) per axis.
    pub cells: [u32; 3],
    /// Points per axis.
    pub points: [u32; 3],
    /// Spacing per axis, m.
    pub spacing_m: DVec3,
    /// The box's edge lengths, m.
    pub size_m: DVec3,
    /// `1 / spacing_m`, 1/m.
    pub inv_spacing: DVec3,
}

impl Grid {
    /// The grid of `lat`; `None` for a flat or line lattice (contact tools need a solid).
    pub fn of(lat: &Lattice) -> Option<Grid> {
        if lat.divisions.contains(&0) {
            return None;
        }
        let s = DVec3::from_array(lat.spacing_m);
        let cells = lat.divisions.map(|d| d as u32);
        Some(Grid {
            cells,
            points: lat.points,
            spacing_m: s,
            inv_spacing: DVec3::ONE / s,
            size_m: s * DVec3::new(cells[0] as f64, cells[1] as f64, cells[2] as f64),
        })
    }

    /// Node index of grid point `g`.
    #[inline]
    pub fn node(&self, g: [u32; 3]) -> usize {
        (g[0] + self.points[0] * (g[1] + self.points[1] * g[2])) as usize
    }

    /// The eight corner nodes of cell `c`, corner `k = dx + 2 dy + 4 dz`.
    #[inline]
    pub fn cell_corners(&self, c: [u32; 3]) -> [usize; 8] {
        std::array::from_fn(|k| {
            let k = k as u32;
            self.node([c[0] + (k & 1), c[1] + ((k >> 1) & 1), c[2] + ((k >> 2) & 1)])
        })
    }
}
