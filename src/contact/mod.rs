//! Contact between kinematic rigid tools and the lattice (PAPER.md section 3).
//!
//! Three penalties, all `F = lambda * p + mu * v` (equation 4) pushing only:
//! - `nodes` (`plane_penalty`): each surface node past a plate (or the floor) gets its own
//!   penalty; `p` is the node's depth.
//! - `distance`: the tool is a point; `p` is its depth below the face of the
//!   deformed surface it entered through, the reaction spread over that face's corners by
//!   bilinear weights.
//! - `volume`: `p` is the volume of the tool inside the deformed object,
//!   counted in voxels; the reaction acts along the overlap's gradient and is spread over
//!   the cells' corners by trilinear weights.
//!
//! This module holds the tools themselves (shapes, voxels, STL meshes, poses, results).
//! The penalties' f64 reference is in [`crate::cpu::kernels`] (`common`, `contact_common`,
//! `voxel_overlap`, `contact_force`), each file the twin of the WGSL file of its name.

pub mod mesh;
pub mod resolution;
pub mod shape;

use glam::{DQuat, DVec3};

/// A rigid tool's state at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolPose {
    /// Position of the shape's centre (for a point, the point), m.
    pub position_m: DVec3,
    /// Velocity of that point, m/s (the tool's angular velocity does not enter the
    /// penalty's damping term).
    pub velocity_m_s: DVec3,
    /// Orientation: tool frame to world.
    pub rotation: DQuat,
}

/// What one contact evaluation of a `distance` or `volume` tool found.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ContactResult {
    /// Force of the tool on the object, N (the tool feels the opposite).
    pub force_on_object_n: DVec3,
    /// Penetration: depth (m) for `distance`, overlap volume (m^3) for `volume`.
    pub penetration: f64,
    /// Contact point on the face (`distance`) or overlap centroid (`volume`), m; `None`
    /// without contact.
    pub point_m: Option<DVec3>,
    /// The friction part of `force_on_object_n` (tangential to the normal force), N; zero
    /// for a friction-free tool.
    pub friction_n: DVec3,
    /// Torque of the object on the tool about the tool's centre, N*m (volume tools; zero
    /// for a distance tool, a point).
    pub torque_on_tool_n_m: DVec3,
}
