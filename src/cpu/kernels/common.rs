//! CPU twin of `shaders/common.wgsl`'s physics: the plane penalty (equation 4 for a plate
//! or the floor on one node). The link law of `link_update` is in [`super::links`]; the
//! gather of `gather_links` in [`super::nodes`]; `linear_id`, `constraint_kin` and
//! `rest_position` index GPU buffers and have no CPU counterpart.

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

#[inline]
pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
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
