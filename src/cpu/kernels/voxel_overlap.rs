//! CPU twin of `shaders/voxel_overlap.wgsl`: the volume penalty (PAPER.md section 3), by
//! voxel overlap; steps 1 and 2 here, step 3 in [`super::contact_force`].
//!
//! A tool is voxelised once, in its own frame ([`ToolVoxels`]). Each evaluation
//! (`voxel_overlap.wgsl` and `contact_force.wgsl` do the same in f32):
//! 1. Skip the tool when its world bounding box misses the box of the node positions
//!    after the last step (the node kernels keep it; each cell is trilinear in its nodes,
//!    so the object lies inside): a tool far from the object costs one box test, and a
//!    voxel outside that box grown by half a voxel costs one box test, not a walk.
//! 2. [`voxel_overlap`]: each voxel's centre is moved to the world by the tool's pose and
//!    located in the deformed lattice ([`geom::locate`]). A voxel counts with its
//!    occupancy ([`geom::occupancy`]: 1 inside, ramping from 1 to 0 across the half voxel
//!    on either side of the object's surface): the overlap count `N`, the sum of the
//!    voxels' boundary normals (the overlap volume's gradient, below) and of their grid
//!    indices (the centroid) grow by it, and the cell's eight corners receive the voxel's
//!    trilinear weights times it. The work is one walk per tool voxel:
//!    it grows with the tool and the voxel size, not with the lattice.
//! 3. [`VolumeState::finalize_volume`](super::contact_force::VolumeState::finalize_volume): `V = N voxel^3`. The force on the object acts along
//!    `g = dV/dx_tool`, the derivative of the overlap with respect to the tool's
//!    position: `dV/dx = integral over the tool's boundary inside the object of its outward
//!    normal`, which the voxels give as the vector area of their boundary faces inside the
//!    object (exact for a flat face: its normal). When that vanishes (the tool wholly
//!    inside) the last direction is kept, or at the start the inward normal of the side of
//!    the object's box nearest to the overlap centroid. Magnitude `(lambda V + mu
//!    closing)^+`, `closing = (v_tool - v_object) . g_hat`, the object's velocity taken at the
//!    overlap centroid. Each overlapping voxel passes its occupancy times `F / N` to its
//!    cell's corners by its trilinear weights, so the nodes receive exactly `F` in total.

use glam::{DMat3, DVec3};
use rayon::prelude::*;

use super::contact_common::{self as geom, NodeField};
use crate::contact::ToolPose;
use crate::contact::shape::{ToolVoxel, ToolVoxels};
use crate::model::Grid;

/// Sums of one voxel pass, each voxel weighted by its [`geom::occupancy`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VolumeSums {
    /// Overlapping voxels (occupancy-weighted).
    pub count: f64,
    /// Sum of their boundary normals (tool frame, voxel faces).
    pub boundary: [f64; 3],
    /// Sum of their grid indices.
    pub index: [f64; 3],
    /// Voxels partly inside (occupancy under 1): each one's occupancy grows by `1 /
    /// voxel` per metre the tool goes deeper across the face, so this times the voxel's
    /// face area is the overlap's growth per depth `dV/d depth`, m^2 (its footprint).
    pub partial: f64,
}

/// World bounding box of a tool with local half extents `half` at `pose`.
pub fn world_bounds(half: DVec3, pose: &ToolPose) -> (DVec3, DVec3) {
    let m = DMat3::from_quat(pose.rotation);
    let abs = DMat3::from_cols(m.x_axis.abs(), m.y_axis.abs(), m.z_axis.abs());
    let hw = abs * half;
    (pose.position_m - hw, pose.position_m + hw)
}

/// Whether a tool whose world box is `bounds` can touch the object, whose nodes (and so,
/// trilinear in them, its cells) all lie in the box `object` (m) (step 1).
pub fn may_touch(bounds: (DVec3, DVec3), object: (DVec3, DVec3)) -> bool {
    bounds.0.cmple(object.1).all() && bounds.1.cmpge(object.0).all()
}

/// Step 2: one pass over the tool's voxels (those outside the box `object` that holds
/// every node, m, grown by half a voxel, are skipped without a walk). Adds each
/// overlapping voxel's trilinear weights to `node_w` (indexed by node; the nodes first
/// given weight are appended to `touched`).
pub fn voxel_overlap(
    grid: &Grid,
    field: &(impl NodeField + Sync),
    voxels: &ToolVoxels,
    pose: &ToolPose,
    object: (DVec3, DVec3),
    node_w: &mut [f64],
    touched: &mut Vec<u32>,
) -> VolumeSums {
    let lo = object.0 - DVec3::splat(0.5 * voxels.voxel_m);
    let hi = object.1 + DVec3::splat(0.5 * voxels.voxel_m);
    // Voxel centres in the world: the centre of voxel (0, 0, 0) plus its grid index along
    // the tool's rotated axes, one voxel long each.
    let origin = pose.position_m + pose.rotation * voxels.centre(&ToolVoxel::default());
    let step = [DVec3::X, DVec3::Y, DVec3::Z].map(|e| pose.rotation * (voxels.voxel_m * e));
    // Fixed chunks, merged in order: the weights add up in voxel order whatever the
    // thread count.
    let chunk = |vs: &[ToolVoxel]| -> (VolumeSums, Vec<(u32, f64)>) {
        let mut sums = VolumeSums::default();
        let mut spread = Vec::new();
        let mut loc = geom::Locator::default();
        // The trilinear weights of consecutive voxels in one cell, summed (flushed to
        // `spread` when the cell changes).
        let mut run: Option<([u32; 3], [f64; 8])> = None;
        let flush = |run: &mut Option<([u32; 3], [f64; 8])>, spread: &mut Vec<(u32, f64)>| {
            if let Some((cell, w)) = run.take() {
                for (k, n) in grid.cell_corners(cell).into_iter().enumerate() {
                    if w[k] != 0.0 {
                        spread.push((n as u32, w[k]));
                    }
                }
            }
        };
        for vox in vs {
            let i = vox.idx.map(|c| c as f64);
            let p = origin + i[0] * step[0] + i[1] * step[1] + i[2] * step[2];
            // No deformed cell reaches outside the nodes' box (a centre half a voxel
            // outside it has no occupancy).
            if !(p.cmpgt(lo).all() && p.cmplt(hi).all()) {
                continue;
            }
            let at = loc.locate(grid, field, p);
            let Some(map) = loc.cell_map().filter(|_| at.surface) else {
                continue;
            };
            let occ = geom::occupancy(grid, &at, map, voxels.voxel_m);
            if occ <= 0.0 {
                continue;
            }
            sums.count += occ;
            if occ < 1.0 {
                sums.partial += 1.0;
            }
            for a in 0..3 {
                sums.boundary[a] += occ * vox.boundary[a] as f64;
                sums.index[a] += occ * vox.idx[a] as f64;
            }
            let w = geom::trilinear_weights(at.xi.clamp(DVec3::ZERO, DVec3::ONE));
            if run.is_some_and(|(c, _)| c != at.cell) {
                flush(&mut run, &mut spread);
            }
            let acc = &mut run.get_or_insert((at.cell, [0.0; 8])).1;
            for k in 0..8 {
                acc[k] += occ * w[k];
            }
        }
        flush(&mut run, &mut spread);
        (sums, spread)
    };
    let parts: Vec<(VolumeSums, Vec<(u32, f64)>)> = if voxels.voxels.len() >= 2 * VOXEL_CHUNK {
        voxels.voxels.par_chunks(VOXEL_CHUNK).map(chunk).collect()
    } else {
        voxels.voxels.chunks(VOXEL_CHUNK).map(chunk).collect()
    };
    let mut sums = VolumeSums::default();
    for (s, spread) in parts {
        sums.count += s.count;
        sums.partial += s.partial;
        for a in 0..3 {
            sums.boundary[a] += s.boundary[a];
            sums.index[a] += s.index[a];
        }
        for (n, w) in spread {
            let slot = &mut node_w[n as usize];
            if *slot == 0.0 {
                touched.push(n);
            }
            *slot += w;
        }
    }
    sums
}

/// Voxels per work item of [`voxel_overlap`]: a tool with fewer than two chunks is one
/// serial pass (waking the thread pool costs more than the pass itself below that).
pub const VOXEL_CHUNK: usize = 4096;
