//! Rigid tool shapes in their own frame (centred on the keyframed point) and their
//! voxelisation for the volume penalty.

use std::sync::Arc;

use glam::DVec3;
use rayon::prelude::*;

use super::mesh::TriMesh;

/// Most voxels one tool may have (the voxel edge is too small beyond that).
pub const MAX_TOOL_VOXELS: u64 = 1 << 22;
/// Most voxels along one axis of a tool's grid.
pub const MAX_VOXELS_PER_AXIS: u64 = 1024;

/// A rigid tool's shape, in its own frame: centred on the origin (the keyframed point),
/// before the tool's orientation rotates it.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// A point (the distance penalty's contact point).
    Point,
    /// A box with half edges `half_m`, m.
    Box {
        /// Half edge lengths, m.
        half_m: DVec3,
    },
    /// A ball of radius `radius_m`, m.
    Sphere {
        /// Radius, m.
        radius_m: f64,
    },
    /// The points within `radius_m` of the segment from `-half_length_m` to
    /// `+half_length_m` along the local z axis, m.
    Capsule {
        /// Radius, m.
        radius_m: f64,
        /// Half the distance between the two hemispheres' centres, m.
        half_length_m: f64,
    },
    /// A closed triangle mesh.
    Mesh(Arc<TriMesh>),
}

impl Shape {
    /// Whether the local point `p` (m) is inside the shape (boundary included).
    pub fn contains(&self, p: DVec3) -> bool {
        match self {
            Shape::Point => false,
            Shape::Box { half_m } => p.abs().cmple(*half_m).all(),
            Shape::Sphere { radius_m } => p.length_squared() <= radius_m * radius_m,
            Shape::Capsule {
                radius_m,
                half_length_m,
            } => {
                let z = p.z.clamp(-half_length_m, *half_length_m);
                (p - DVec3::new(0.0, 0.0, z)).length_squared() <= radius_m * radius_m
            }
            Shape::Mesh(m) => m.contains(p),
        }
    }

    /// Half edges of the shape's local bounding box, m.
    pub fn half_extents_m(&self) -> DVec3 {
        match self {
            Shape::Point => DVec3::ZERO,
            Shape::Box { half_m } => *half_m,
            Shape::Sphere { radius_m } => DVec3::splat(*radius_m),
            Shape::Capsule {
                radius_m,
                half_length_m,
            } => DVec3::new(*radius_m, *radius_m, radius_m + half_length_m),
            Shape::Mesh(m) => m.half_extents_m,
        }
    }

    /// The shape's exact volume, m^3.
    pub fn volume_m3(&self) -> f64 {
        use std::f64::consts::PI;
        match self {
            Shape::Point => 0.0,
            Shape::Box { half_m } => 8.0 * half_m.x * half_m.y * half_m.z,
            Shape::Sphere { radius_m } => 4.0 / 3.0 * PI * radius_m.powi(3),
            Shape::Capsule {
                radius_m,
                half_length_m,
            } => PI * radius_m * radius_m * (2.0 * half_length_m + 4.0 / 3.0 * radius_m),
            Shape::Mesh(m) => m.volume_m3,
        }
    }

    /// Voxels along each axis for edge `voxel_m`: the bounding box rounded up.
    pub fn voxel_dims(&self, voxel_m: f64) -> [u64; 3] {
        let h = self.half_extents_m();
        std::array::from_fn(|a| ((2.0 * h[a] / voxel_m).ceil() as u64).max(1))
    }

    /// Voxelises the shape with edge `voxel_m` (see [`ToolVoxels`]).
    pub fn voxelise(&self, voxel_m: f64) -> ToolVoxels {
        let dims = self.voxel_dims(voxel_m).map(|d| d as u32);
        let centre = |idx: [i64; 3]| local_centre(dims, voxel_m, idx);
        let (nx, ny) = (dims[0] as usize, dims[1] as usize);
        // Which centres are inside, once each: a mesh by one ray per column (its winding
        // number per voxel would cost all its triangles each), the others by their closed
        // forms.
        let occ: Vec<bool> = match self {
            Shape::Mesh(m) => m.occupancy(dims, voxel_m),
            _ => (0..dims[0] as usize * ny * dims[2] as usize)
                .into_par_iter()
                .map(|i| {
                    let idx = [
                        (i % nx) as i64,
                        ((i / nx) % ny) as i64,
                        (i / (nx * ny)) as i64,
                    ];
                    self.contains(centre(idx))
                })
                .collect(),
        };
        let inside = |idx: [i64; 3]| {
            (0..3).all(|a| idx[a] >= 0 && idx[a] < dims[a] as i64)
                && occ[idx[0] as usize + nx * (idx[1] as usize + ny * idx[2] as usize)]
        };
        let columns: Vec<(u32, u32)> = (0..dims[2])
            .flat_map(|z| (0..dims[1]).map(move |y| (y, z)))
            .collect();
        let voxels: Vec<ToolVoxel> = columns
            .par_iter()
            .flat_map_iter(|&(y, z)| {
                (0..dims[0]).filter_map(move |x| {
                    let i = [x as i64, y as i64, z as i64];
                    if !inside(i) {
                        return None;
                    }
                    // The outward face normals of the voxel's faces on the shape's
                    // boundary (a neighbour outside), summed: the staircase surface's
                    // vector area, in units of voxel faces.
                    let mut b = [0i8; 3];
                    for (a, ba) in b.iter_mut().enumerate() {
                        let mut lo = i;
                        lo[a] -= 1;
                        let mut hi = i;
                        hi[a] += 1;
                        *ba = inside(lo) as i8 - inside(hi) as i8;
                    }
                    Some(ToolVoxel {
                        idx: [x, y, z],
                        boundary: b,
                    })
                })
            })
            .collect();
        ToolVoxels {
            voxel_m,
            dims,
            voxels,
        }
    }
}

/// Centre of voxel `idx` in a grid of `dims` voxels of edge `voxel_m` centred on the
/// origin, m.
#[inline]
pub fn local_centre(dims: [u32; 3], voxel_m: f64, idx: [i64; 3]) -> DVec3 {
    DVec3::from_array(std::array::from_fn(|a| {
        (idx[a] as f64 + 0.5 - 0.5 * dims[a] as f64) * voxel_m
    }))
}

/// One voxel inside a tool.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ToolVoxel {
    /// Index in the tool's voxel grid.
    pub idx: [u32; 3],
    /// Sum of the outward normals (each `-1, 0, +1` per axis) of the voxel's faces that lie
    /// on the tool's boundary; the overlap volume's gradient with respect to the tool's
    /// position is the sum of these over the overlapping voxels times `voxel^2`.
    pub boundary: [i8; 3],
}

/// A tool's voxels: the cubes of edge `voxel_m` on a grid centred on the tool's origin
/// (in its own frame, so they move with it) whose centres are inside the shape.
#[derive(Debug, Clone, PartialEq)]
pub struct ToolVoxels {
    /// Voxel edge, m.
    pub voxel_m: f64,
    /// Grid size, voxels per axis.
    pub dims: [u32; 3],
    /// The voxels inside the shape, x fastest.
    pub voxels: Vec<ToolVoxel>,
}

impl ToolVoxels {
    /// Centre of a voxel in the tool's frame, m.
    #[inline]
    pub fn centre(&self, v: &ToolVoxel) -> DVec3 {
        local_centre(self.dims, self.voxel_m, v.idx.map(|c| c as i64))
    }

    /// Volume of one voxel, m^3.
    pub fn voxel_volume_m3(&self) -> f64 {
        self.voxel_m.powi(3)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_voxels_fill_it_and_mark_its_faces() {
        let s = Shape::Box {
            half_m: DVec3::new(0.005, 0.005, 0.01),
        };
        let v = s.voxelise(0.001);
        assert_eq!(v.dims, [10, 10, 20]);
        assert_eq!(v.voxels.len(), 2000);
        let total: [i32; 3] = std::array::from_fn(|a| {
            v.voxels
                .iter()
                .map(|x| x.boundary[a].unsigned_abs() as i32)
                .sum()
        });
        // Both faces normal to x: 2 * 10 * 20 voxel faces.
        assert_eq!(total, [400, 400, 200]);
    }

    #[test]
    fn sphere_voxel_volume_converges() {
        let s = Shape::Sphere { radius_m: 0.01 };
        let exact = s.volume_m3();
        let err = |n: f64| {
            let v = s.voxelise(0.02 / n);
            (v.voxels.len() as f64 * v.voxel_volume_m3() - exact).abs() / exact
        };
        assert!(err(40.0) < 0.01, "{}", err(40.0));
        assert!(err(40.0) < err(8.0));
    }
}
