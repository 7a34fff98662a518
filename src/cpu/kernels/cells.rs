//! CPU twin of `shaders/cells.wgsl`: the volume term ([`crate::model::volume`]). Per cell,
//! the exact volume of its trilinear hexahedron and the gradient `dV/dx_k` at its corners
//! (`cell_geometry`), the rate `dV/dt = sum_k dV/dx_k . v_k`, and the pressure
//! `p = bulk (1 - J) - bulk_viscosity dJ/dt`; stored per corner as `(dV/dx_k, p)`. A node
//! gathers `p dV/dx_k` from its up to eight cells in a fixed order (`cell_gather`: corner
//! `k = 0..8`, the cell whose corner `k` it is), so sums are deterministic and need no
//! atomics. Only a scene with `bulk` or `bulk_viscosity` runs this pass.

use rayon::prelude::*;

use crate::cpu::{CpuStepper, PAR_MIN, Vec3};
use crate::model::volume::{cell_corners_rel, hex_volume_gradient};
use crate::model::{Grid, VolumeTerm};

pub(crate) use super::common::CellCorner;

impl CpuStepper {
    /// The cell kernel over every cell, at the current displacements and velocities.
    pub(crate) fn cells(&mut self) {
        let (Some(vt), Some(grid)) = (self.model.volume, self.model.grid) else {
            return;
        };
        let mut out = std::mem::take(&mut self.cells);
        let (disp, vel) = (&self.disp, &self.vel);
        let [nx, ny, _] = grid.cells;
        let row = |cy_cz: usize, out: &mut [CellCorner]| {
            let (cy, cz) = ((cy_cz % ny as usize) as u32, (cy_cz / ny as usize) as u32);
            for cx in 0..nx {
                let c = [cx, cy, cz];
                let corners = cell_geometry(&grid, vt, c, |i| disp.get(i), |i| vel.get(i));
                out[cx as usize * 8..cx as usize * 8 + 8].copy_from_slice(&corners);
            }
        };
        let per_row = nx as usize * 8;
        if out.len() < PAR_MIN {
            out.chunks_mut(per_row)
                .enumerate()
                .for_each(|(r, o)| row(r, o));
        } else {
            out.par_chunks_mut(per_row)
                .enumerate()
                .for_each(|(r, o)| row(r, o));
        }
        self.cells = out;
    }
}

/// One cell of the cell kernel: its corners' `(dV/dx_k, p)`.
#[inline]
pub(crate) fn cell_geometry(
    grid: &Grid,
    vt: VolumeTerm,
    c: [u32; 3],
    disp: impl Fn(usize) -> Vec3,
    vel: impl Fn(usize) -> Vec3,
) -> [CellCorner; 8] {
    let x = cell_corners_rel(grid, c, disp);
    let (v, g) = hex_volume_gradient(&x);
    let nodes = grid.cell_corners(c);
    let mut rate = 0.0;
    for k in 0..8 {
        let vk = vel(nodes[k]);
        rate += g[k][0] * vk[0] + g[k][1] * vk[1] + g[k][2] * vk[2];
    }
    let p = pressure(vt, v, rate);
    std::array::from_fn(|k| [g[k][0], g[k][1], g[k][2], p])
}

/// The pressure (Pa) of a cell of volume `v_m3` changing at `rate_m3_s`.
#[inline]
pub(crate) fn pressure(vt: VolumeTerm, v_m3: f64, rate_m3_s: f64) -> f64 {
    let inv = 1.0 / vt.rest_volume_m3;
    vt.bulk_pa * (1.0 - v_m3 * inv) - vt.bulk_viscosity_pa_s * (rate_m3_s * inv)
}

impl CpuStepper {
    /// Each cell's pressure at the current state, Pa (cells in index order `cx + nx (cy +
    /// ny cz)`; empty without a volume term). Evaluates the cell kernel first.
    pub fn cell_pressures_pa(&mut self) -> Vec<f64> {
        self.cells();
        self.cells.chunks(8).map(|c| c[0][3]).collect()
    }

    /// The volume term's force on every node at the current state, N (zeros without one).
    pub fn volume_forces_n(&mut self) -> Vec<Vec3> {
        self.cells();
        let lat = &self.model.lattice;
        match self.model.grid.filter(|_| !self.cells.is_empty()) {
            Some(grid) => (0..lat.node_count())
                .map(|i| super::common::cell_gather(&self.cells, &grid, lat.grid_index(i as u32)))
                .collect(),
            None => vec![[0.0; 3]; lat.node_count()],
        }
    }
}
