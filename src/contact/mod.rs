//! Contact between kinematic rigid tools and the lattice (PAPER.md section 3).
//!
//! Three penalties, all `F = lambda * p + mu * v` (equation 4) pushing only:
//! - `nodes` ([`plane_penalty`]): each surface node past a plate (or the floor) gets its own
//!   penalty; `p` is the node's depth.
//! - `distance` ([`distance`]): the tool is a point; `p` is its depth below the face of the
//!   deformed surface it entered through, the reaction spread over that face's corners by
//!   bilinear weights.
//! - `volume` ([`volume`]): `p` is the volume of the tool inside the deformed object,
//!   counted in voxels; the reaction acts along the overlap's gradient and is spread over
//!   the cells' corners by trilinear weights.
//!
//! Everything here is the f64 reference; `shaders/contact_common.wgsl` and the contact
//! kernels implement the same steps in f32.

pub mod distance;
pub mod geom;
pub mod mesh;
pub mod shape;
pub mod volume;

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
}

/// Penalty force on one node from a plane.
///
/// `normal` is the plane's unit normal pointing to the side the node belongs on, `point` a
/// point on the plane (m), `plane_vel` its velocity (m/s), `node_pos`/`node_vel` the node's
/// position (m) and velocity (m/s), `lambda` N/m, `mu` N*s/m. Returns the force on the
/// node (N) and the depth (m) when the node is past the plane, `None` otherwise. The force
/// only pushes: when the damping term would pull the node back (the plane receding faster
/// than the node), the magnitude is clamped at zero. Friction-free: no tangential part.
#[inline]
pub fn plane_penalty(
    normal: [f64; 3],
    point: [f64; 3],
    plane_vel: [f64; 3],
    node_pos: [f64; 3],
    node_vel: [f64; 3],
    lambda: f64,
    mu: f64,
) -> Option<([f64; 3], f64)> {
    let depth = dot(sub(point, node_pos), normal);
    if depth <= 0.0 {
        return None;
    }
    let closing = dot(sub(plane_vel, node_vel), normal);
    let mag = (lambda * depth + mu * closing).max(0.0);
    Some(([normal[0] * mag, normal[1] * mag, normal[2] * mag], depth))
}

/// The plane penalty predicted for the end of a step of `h_s` seconds (the implicit
/// integrator's right-hand side): the plane moves from `point` to `point_next` over the
/// step and the node keeps its velocity. Returns the force on the node (N) for a node in
/// contact now or by the prediction. Its derivative with respect to the node's velocity
/// change is `-(lambda h + mu) n n^T`. The force is linear over the step (it may pull a
/// little on a node that is leaving, for that one step): an active set that switched on
/// the predicted force's sign would make a node that was pushed out fast lose contact
/// every other step and chatter.
#[allow(clippy::too_many_arguments)]
pub fn plane_penalty_predicted(
    normal: [f64; 3],
    point: [f64; 3],
    point_next: [f64; 3],
    node_pos: [f64; 3],
    node_vel: [f64; 3],
    lambda: f64,
    mu: f64,
    h_s: f64,
) -> Option<[f64; 3]> {
    let now = dot(sub(point, node_pos), normal);
    let plane_vel = dot(sub(point_next, point), normal) / h_s;
    let closing = plane_vel - dot(node_vel, normal);
    let depth = now + h_s * closing;
    let mag = lambda * depth + mu * closing;
    (now > 0.0 || depth > 0.0).then(|| [normal[0] * mag, normal[1] * mag, normal[2] * mag])
}

#[inline]
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plane_pushes_only_when_penetrated() {
        let n = [1.0, 0.0, 0.0];
        assert!(
            plane_penalty(n, [0.0; 3], [0.0; 3], [0.1, 0.0, 0.0], [0.0; 3], 10.0, 1.0).is_none()
        );
        let (f, d) = plane_penalty(
            n,
            [0.01, 0.0, 0.0],
            [0.02, 0.0, 0.0],
            [0.0; 3],
            [0.0; 3],
            100.0,
            5.0,
        )
        .unwrap();
        assert!((d - 0.01).abs() < 1e-15);
        assert!((f[0] - (1.0 + 0.1)).abs() < 1e-12 && f[1] == 0.0);
        // Receding fast: clamped, never pulls.
        let (f, _) = plane_penalty(
            n,
            [0.01, 0.0, 0.0],
            [-10.0, 0.0, 0.0],
            [0.0; 3],
            [0.0; 3],
            100.0,
            5.0,
        )
        .unwrap();
        assert_eq!(f[0], 0.0);
    }
}
