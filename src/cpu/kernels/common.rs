//! CPU twin of `shaders/common.wgsl`'s physics: the plane penalty (equation 4 for a plate
//! or the floor on one node) and the nodes' gather of the volume term (`cell_gather`). The link law of `link_update` is in [`super::links`]; the
//! gather of `gather_links` in [`super::nodes`]; `linear_id`, `constraint_kin` and
//! `rest_position` index GPU buffers and have no CPU counterpart.

use crate::model::Grid;
use crate::model::volume::corner_bits;

/// Per cell corner: `dV/dx_k` (m^2) in 0..3, the cell's pressure (Pa) in 3.
pub(crate) type CellCorner = [f64; 4];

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

/// A friction anchor: xyz the node's tangential offset from the plane's point where it
/// sticks (m), w 2 while the node sticks, 1 while it slides (0: no contact, no anchor).
pub(crate) type Anchor = [f64; 4];

/// Friction of a plane on a node (the [`crate::model::Friction`] model): the plane's unit
/// `normal`, its `point` (m, moving at `plane_vel` m/s), the node at `pos` (m) moving at
/// `vel` (m/s) with its `depth` (m, > 0 in contact) and normal force `f_normal` (N),
/// the tangential spring `k_t` (N/m) and damper `c_t` (N*s/m), Coulomb's `coefficient`
/// (infinite: stick), and the node's `anchor`. Returns the tangential force on the node
/// (N) and the anchor for the next step: set where the node touches down, kept while the
/// force is inside the cone (w 2: sticking), moved with the node so that the spring gives
/// the limit when it slides (w 1), cleared when contact ends.
#[allow(clippy::too_many_arguments)]
#[inline]
pub(crate) fn plane_friction(
    normal: [f64; 3],
    point: [f64; 3],
    plane_vel: [f64; 3],
    pos: [f64; 3],
    vel: [f64; 3],
    depth: f64,
    f_normal: f64,
    k_t: f64,
    c_t: f64,
    coefficient: f64,
    anchor: Anchor,
) -> ([f64; 3], Anchor) {
    if depth <= 0.0 {
        return ([0.0; 3], [0.0; 4]);
    }
    let tangential = |v: [f64; 3]| {
        let d = dot(v, normal);
        [
            v[0] - d * normal[0],
            v[1] - d * normal[1],
            v[2] - d * normal[2],
        ]
    };
    let rel = tangential(sub(pos, point));
    let a = if anchor[3] != 0.0 {
        [anchor[0], anchor[1], anchor[2]]
    } else {
        rel
    };
    let vt = tangential(sub(vel, plane_vel));
    let mut f = [0.0; 3];
    for e in 0..3 {
        f[e] = -k_t * (rel[e] - a[e]) - c_t * vt[e];
    }
    let mag = dot(f, f).sqrt();
    // No normal force, no friction (and no 0 x infinity for "stick").
    let limit = if f_normal > 0.0 {
        coefficient * f_normal
    } else {
        0.0
    };
    if mag > limit {
        // Sliding: the force on the cone, the anchor where the spring alone gives it.
        let s = limit / mag;
        f = f.map(|x| x * s);
        let a = if k_t > 0.0 {
            std::array::from_fn(|e| rel[e] + f[e] / k_t)
        } else {
            rel
        };
        return (f, [a[0], a[1], a[2], 1.0]);
    }
    (f, [a[0], a[1], a[2], STICKING])
}

/// An anchor's `w` while its node sticks.
pub(crate) const STICKING: f64 = 2.0;

/// Calls `f(cell index, k, cell)` for each cell that has node `i` (grid point `g`) as its
/// corner `k`, in ascending `k`: the fixed gather order.
#[inline]
pub(crate) fn for_cells_of(grid: &Grid, g: [u32; 3], mut f: impl FnMut(usize, usize, [u32; 3])) {
    let [nx, ny, nz] = grid.cells;
    for k in 0..8 {
        let b = corner_bits(k);
        let (Some(cx), Some(cy), Some(cz)) = (
            g[0].checked_sub(b[0] as u32),
            g[1].checked_sub(b[1] as u32),
            g[2].checked_sub(b[2] as u32),
        ) else {
            continue;
        };
        if cx < nx && cy < ny && cz < nz {
            f((cx + nx * (cy + ny * cz)) as usize, k, [cx, cy, cz]);
        }
    }
}

/// The volume term's force on node `i` at grid point `g`, N: `p dV/dx_k` over its cells.
#[inline]
pub(crate) fn cell_gather(cells: &[CellCorner], grid: &Grid, g: [u32; 3]) -> [f64; 3] {
    let mut f = [0.0; 3];
    for_cells_of(grid, g, |c, k, _| {
        let e = cells[c * 8 + k];
        f = [f[0] + e[3] * e[0], f[1] + e[3] * e[1], f[2] + e[3] * e[2]];
    });
    f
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
