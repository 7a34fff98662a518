//! Geometry of the *deformed* lattice that contact needs: the trilinear map of a cell and
//! its inverse (the inside test), a walk that finds the cell holding a point, the
//! boundary faces as bilinear patches, and the bilinear projection of a point onto one.
//!
//! The CPU twin of `shaders/contact_common.wgsl`: every function here has a twin of the
//! same name there (f32 there, f64 here) with the same iteration counts and tolerances, so that the CPU
//! reference and the GPU path take the same decisions.
//!
//! Cell `c = [cx, cy, cz]` (each `< divisions`) has corner `k = dx + 2 dy + 4 dz` at grid
//! index `c + [dx, dy, dz]`; its local coordinates `xi` lie in `[0, 1]^3`. The inside test
//! inverts the trilinear map `X(xi) = sum_k N_k(xi) x_k` by Newton's method: a point is in
//! the cell when the inverse exists and every coordinate lies in `[-INSIDE_EPS, 1 +
//! INSIDE_EPS]`. Neighbouring cells share their (bilinear) faces, so a point belongs to one
//! cell; a cell that has folded over (Jacobian near zero) holds nothing.

use glam::{DMat3, DVec3};

use crate::model::Grid;

/// Newton iterations of the inverse trilinear map.
pub const NEWTON_ITERS: u32 = 8;
/// Newton stops when the residual is within this times the cell's diagonal (so the local
/// coordinates are right to about this).
pub const NEWTON_TOL: f64 = 1e-10;
/// Cells a [`locate`] walk visits at most.
pub const WALK_MAX: u32 = 16;
/// Slack on the local coordinates of the inside test.
pub const INSIDE_EPS: f64 = 1e-6;
/// Gauss-Newton iterations of the bilinear face projection.
pub const PROJECT_ITERS: u32 = 8;

/// Node positions and velocities of the deformed lattice.
pub trait NodeField {
    /// Position of node `i`, m.
    fn pos(&self, i: usize) -> DVec3;
    /// Velocity of node `i`, m/s.
    fn vel(&self, i: usize) -> DVec3;
}

/// Trilinear shape functions at `xi`, corner `k = dx + 2 dy + 4 dz`; they sum to 1.
#[inline]
pub fn trilinear_weights(xi: DVec3) -> [f64; 8] {
    std::array::from_fn(|k| {
        let f = |bit: usize, t: f64| if (k >> bit) & 1 == 1 { t } else { 1.0 - t };
        f(0, xi.x) * f(1, xi.y) * f(2, xi.z)
    })
}

/// The trilinear map of one cell as a polynomial, `X(xi) = a0 + a1 u + a2 v + a3 w + a4 u v
/// + a5 u w + a6 v w + a7 u v w` (`xi = (u, v, w)`), for its corners `x`: one evaluation of
/// the map or of its Jacobian is a few multiply-adds (the inner loop of [`inverse_trilinear`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellMap {
    a: [DVec3; 8],
    /// Newton's residual tolerance, m: [`NEWTON_TOL`] times the cell's diagonal.
    tol_m: f64,
    /// `1e-9 |x7 - x0|^3`, m^3: a Jacobian determinant at or below it is singular.
    singular_m3: f64,
}

impl CellMap {
    /// The map of the cell with corners `x` (order `k = dx + 2 dy + 4 dz`).
    pub fn new(x: [DVec3; 8]) -> CellMap {
        let a = [
            x[0],
            x[1] - x[0],
            x[2] - x[0],
            x[4] - x[0],
            x[3] - x[2] - x[1] + x[0],
            x[5] - x[4] - x[1] + x[0],
            x[6] - x[4] - x[2] + x[0],
            x[7] - x[6] - x[5] + x[4] - x[3] + x[2] + x[1] - x[0],
        ];
        let d2 = (x[7] - x[0]).length_squared().max(1e-300);
        CellMap {
            a,
            tol_m: NEWTON_TOL * d2.sqrt(),
            singular_m3: 1e-9 * d2 * d2.sqrt(),
        }
    }

    /// `X(xi)`, m.
    #[inline]
    pub fn eval(&self, xi: DVec3) -> DVec3 {
        let a = &self.a;
        let (u, v, w) = (xi.x, xi.y, xi.z);
        a[0] + u * (a[1] + v * (a[4] + w * a[7]) + w * a[5]) + v * (a[2] + w * a[6]) + w * a[3]
    }

    /// The tangent `dX/dxi_axis` (column `axis` of the Jacobian), m: its length is how far
    /// a unit of local coordinate `axis` reaches at `xi`, the measure of the distance to a
    /// boundary face that [`occupancy`] uses. Along a face shared with a neighbour the
    /// tangents within the face are the neighbour's too, so that distance is continuous
    /// from cell to cell.
    #[inline]
    pub fn tangent(&self, xi: DVec3, axis: usize) -> DVec3 {
        let a = &self.a;
        let (u, v, w) = (xi.x, xi.y, xi.z);
        match axis {
            0 => a[1] + v * (a[4] + w * a[7]) + w * a[5],
            1 => a[2] + u * (a[4] + w * a[7]) + w * a[6],
            _ => a[3] + u * (a[5] + v * a[7]) + v * a[6],
        }
    }

    /// The Jacobian `dX/dxi` (columns along `u`, `v`, `w`: the three tangents), m.
    #[inline]
    pub fn jacobian(&self, xi: DVec3) -> DMat3 {
        DMat3::from_cols(
            self.tangent(xi, 0),
            self.tangent(xi, 1),
            self.tangent(xi, 2),
        )
    }
}

/// Local coordinates of `p` in the cell with corners `x` (Newton from `start`, each
/// coordinate kept in `[-1, 2]` so that a far point points the walk the right way), or
/// `None` when the map is singular there (a collapsed or folded cell).
pub fn inverse_trilinear(x: &[DVec3; 8], p: DVec3, start: DVec3) -> Option<DVec3> {
    newton_inverse(&CellMap::new(*x), p, start)
}

/// [`inverse_trilinear`] on a prepared map: Newton's method, stopping as soon as the
/// residual `|p - X(xi)|` is within the map's tolerance (a start that is already right,
/// as in an undeformed cell or from a neighbouring point's answer, costs one evaluation).
#[inline]
fn newton_inverse(m: &CellMap, p: DVec3, start: DVec3) -> Option<DVec3> {
    let mut xi = start.clamp(DVec3::splat(-1.0), DVec3::splat(2.0));
    for _ in 0..NEWTON_ITERS {
        let r = p - m.eval(xi);
        if r.abs().max_element() <= m.tol_m {
            break;
        }
        let j = m.jacobian(xi);
        let det = j.determinant();
        if det.abs() <= m.singular_m3 || !det.is_finite() {
            return None;
        }
        xi = (xi + j.inverse() * r).clamp(DVec3::splat(-1.0), DVec3::splat(2.0));
    }
    Some(xi)
}

/// Where a point is in the deformed lattice.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Located {
    /// The cell the walk ended in.
    pub cell: [u32; 3],
    /// Local coordinates there (clamped to `[0, 1]` when inside).
    pub xi: DVec3,
    /// Whether the point is inside that cell (and so inside the object).
    pub inside: bool,
    /// Inside, or outside just past the lattice's boundary (the walk stopped there, not at
    /// a folded cell or the walk limit): `xi` then says how far out.
    pub surface: bool,
}

/// The share of a voxel of edge `voxel_m` (m) centred at a located point that lies inside
/// the object: 1 deep inside; within half a voxel of the object's surface (a boundary face
/// of the lattice, on either side), `0.5 + d / voxel` with `d` the signed distance to the
/// nearest such face (positive inside); 0 further out. `d` is measured in the *deformed*
/// cell `map`: the local coordinate across the face times the length of the cell's tangent
/// along it ([`CellMap::tangent`]), exact for a cell compressed or stretched
/// along the face normal. Summed over voxels this makes the overlap volume a continuous,
/// strictly increasing function of the tool's depth (exact, piecewise linear, across a
/// flat face), where counting centres alone jumps by a whole layer of voxels at once (and
/// the rest spacing as the measure stalls for `1 - 1/s` of a voxel in a cell compressed by
/// `s`).
#[inline]
pub fn occupancy(grid: &Grid, at: &Located, map: &CellMap, voxel_m: f64) -> f64 {
    if !at.surface {
        return 0.0;
    }
    let half = 0.5 * voxel_m;
    let mut d = f64::INFINITY;
    for a in 0..3 {
        // The local coordinate across each boundary face of the cell, to its face.
        let low = at.cell[a] == 0;
        let high = at.cell[a] + 1 == grid.cells[a];
        if !(low || high) {
            continue;
        }
        let s = if low { at.xi[a] } else { 1.0 - at.xi[a] };
        let s = if low && high {
            s.min(1.0 - at.xi[a])
        } else {
            s
        };
        // Only a face within half a voxel matters: the tangent's length (a square root)
        // only then.
        let t2 = map.tangent(at.xi, a).length_squared();
        if s > 0.0 && s * s * t2 >= half * half {
            continue;
        }
        d = d.min(s * t2.sqrt());
    }
    (0.5 + d / voxel_m).clamp(0.0, 1.0)
}

/// Finds the deformed cell holding `p`: starts at the cell the point would be in at rest,
/// then steps one cell at a time the way the local coordinates point, at most
/// [`WALK_MAX`] cells. Outside when the walk would leave the lattice, meets a folded cell
/// or runs out of steps (a point more than `WALK_MAX` cells from its rest cell).
pub fn locate(grid: &Grid, field: &impl NodeField, p: DVec3) -> Located {
    Locator::default().locate(grid, field, p)
}

/// [`locate`] for a sequence of nearby points (a tool's voxels, in order): the last
/// cell's map is kept, and a walk starts in the cell the previous point ended in, with
/// Newton started from that point's local coordinates moved by the step between the
/// points (through the inverse Jacobian at the cell's centre). On a deformed lattice
/// that start is right to second order, where the rest start is off by the displacement;
/// the answer is the same to Newton's tolerance.
#[derive(Debug, Clone, Default)]
pub struct Locator {
    /// The cell, its map and the inverse Jacobian at its centre (`None` when singular).
    cached: Option<([u32; 3], CellMap, Option<DMat3>)>,
    /// The previous point (m), its cell and local coordinates, when it ended at a cell
    /// next to the boundary or inside (`surface`).
    prev: Option<(DVec3, [u32; 3], DVec3)>,
}

impl Locator {
    /// The map of the last cell visited (the cell of the last answer).
    pub fn cell_map(&self) -> Option<&CellMap> {
        self.cached.as_ref().map(|(_, m, _)| m)
    }

    fn map_of(
        &mut self,
        grid: &Grid,
        field: &impl NodeField,
        c: [u32; 3],
    ) -> &([u32; 3], CellMap, Option<DMat3>) {
        if !matches!(&self.cached, Some((cell, _, _)) if *cell == c) {
            let m = CellMap::new(grid.cell_corners(c).map(|n| field.pos(n)));
            let j = m.jacobian(DVec3::splat(0.5));
            let det = j.determinant();
            let jinv = (det.is_finite() && det.abs() > m.singular_m3).then(|| j.inverse());
            self.cached = Some((c, m, jinv));
        }
        self.cached.as_ref().expect("cached just above")
    }

    /// See [`locate`].
    pub fn locate(&mut self, grid: &Grid, field: &impl NodeField, p: DVec3) -> Located {
        let at = self.walk(grid, field, p);
        self.prev = at.surface.then_some((p, at.cell, at.xi));
        at
    }

    fn walk(&mut self, grid: &Grid, field: &impl NodeField, p: DVec3) -> Located {
        let rest = p * grid.inv_spacing;
        let h_cell = grid.spacing_m.max_element();
        let (mut c, mut guess) = match self.prev {
            Some((q, cell, xi)) if (p - q).abs().max_element() < h_cell => (cell, Some((q, xi))),
            // Truncation is the floor for the coordinates that survive the clamp.
            _ => (
                std::array::from_fn(|a| (rest[a] as i64).clamp(0, grid.cells[a] as i64 - 1) as u32),
                None,
            ),
        };
        let mut xi = DVec3::splat(0.5);
        for _ in 0..WALK_MAX {
            let (_, m, jinv) = self.map_of(grid, field, c);
            let start = match (guess.take(), jinv) {
                (Some((q, xi_q)), Some(ji)) => xi_q + *ji * (p - q),
                // Newton starts where the point would be in the cell at rest.
                _ => rest - DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64),
            };
            let Some(local) = newton_inverse(m, p, start) else {
                return Located {
                    cell: c,
                    xi,
                    inside: false,
                    surface: false,
                };
            };
            xi = local;
            let mut next = c;
            let mut moved = false;
            for a in 0..3 {
                if xi[a] < -INSIDE_EPS && next[a] > 0 {
                    next[a] -= 1;
                    moved = true;
                } else if xi[a] > 1.0 + INSIDE_EPS && next[a] + 1 < grid.cells[a] {
                    next[a] += 1;
                    moved = true;
                }
            }
            let inside = (0..3).all(|a| xi[a] >= -INSIDE_EPS && xi[a] <= 1.0 + INSIDE_EPS);
            if inside {
                return Located {
                    cell: c,
                    xi: xi.clamp(DVec3::ZERO, DVec3::ONE),
                    inside: true,
                    surface: true,
                };
            }
            if !moved {
                // Outside, past the lattice's boundary on every axis it is out on.
                return Located {
                    cell: c,
                    xi,
                    inside: false,
                    surface: true,
                };
            }
            c = next;
        }
        Located {
            cell: c,
            xi,
            inside: false,
            surface: false,
        }
    }
}

/// An f32 as a u32 in the same order (a larger float, a larger u32): how the GPU keeps
/// the box of node positions with `atomicMax` (the CPU keeps it in f64,
/// `CpuContact::object_bounds`).
pub fn ordered_bits(x: f32) -> u32 {
    let b = x.to_bits();
    if b & 0x8000_0000 != 0 {
        !b
    } else {
        b | 0x8000_0000
    }
}

/// The inverse of [`ordered_bits`].
pub fn from_ordered(o: u32) -> f32 {
    f32::from_bits(if o & 0x8000_0000 != 0 {
        o & 0x7fff_ffff
    } else {
        !o
    })
}

/// Velocity of the deformed lattice at a located point (trilinear in its cell, local
/// coordinates clamped to the cell), m/s.
pub fn velocity_at(grid: &Grid, field: &impl NodeField, at: &Located) -> DVec3 {
    let w = trilinear_weights(at.xi.clamp(DVec3::ZERO, DVec3::ONE));
    let corners = grid.cell_corners(at.cell);
    (0..8).map(|k| w[k] * field.vel(corners[k])).sum()
}

/// The six sides of the box: side `s` is normal to axis `s / 2`, at its minimum for even
/// `s` and its maximum for odd `s`. A side's faces are indexed `(i, j)` along axes
/// `(a + 1) % 3` and `(a + 2) % 3`.
pub const SIDES: u32 = 6;

/// `(normal axis, first in-face axis, second in-face axis, outward sign)` of side `s`.
#[inline]
pub fn side_axes(s: u32) -> (usize, usize, usize, f64) {
    let a = (s / 2) as usize;
    (
        a,
        (a + 1) % 3,
        (a + 2) % 3,
        if s % 2 == 1 { 1.0 } else { -1.0 },
    )
}

/// The outward sign of side `s` (-1 on the low side of its axis, +1 on the high side).
#[inline]
pub fn side_sign(s: u32) -> f64 {
    side_axes(s).3
}

impl Grid {
    /// Faces on side `s`: `(along first axis, along second axis)`.
    pub fn side_faces(&self, s: u32) -> (u32, u32) {
        let (_, b, c, _) = side_axes(s);
        (self.cells[b], self.cells[c])
    }

    /// Id of face `(i, j)` on side `s` (sides in order, faces `i + ni * j` within).
    pub fn face_id(&self, s: u32, i: u32, j: u32) -> u32 {
        let base: u32 = (0..s)
            .map(|k| {
                let (ni, nj) = self.side_faces(k);
                ni * nj
            })
            .sum();
        base + i + self.side_faces(s).0 * j
    }

    /// `(side, i, j)` of a face id.
    pub fn face_of_id(&self, mut id: u32) -> (u32, u32, u32) {
        for s in 0..SIDES {
            let (ni, nj) = self.side_faces(s);
            if id < ni * nj {
                return (s, id % ni, id / ni);
            }
            id -= ni * nj;
        }
        (SIDES - 1, 0, 0)
    }

    /// Corner node `k` of face `(s, i, j)`, corners in the order `(0,0), (1,0), (1,1),
    /// (0,1)` of its parameters `(u, v)` along its two in-face axes.
    pub fn face_corner(&self, s: u32, i: u32, j: u32, k: u32) -> usize {
        let (a, b, c, sign) = side_axes(s);
        let mut g = [0u32; 3];
        if sign > 0.0 {
            g[a] = self.cells[a];
        }
        let (di, dj) = [(0, 0), (1, 0), (1, 1), (0, 1)][k as usize];
        g[b] = i + di;
        g[c] = j + dj;
        self.node(g)
    }

    /// The four corner nodes of face `(s, i, j)` ([`Grid::face_corner`] for k = 0..4).
    pub fn face_corners(&self, s: u32, i: u32, j: u32) -> [usize; 4] {
        [0, 1, 2, 3].map(|k| self.face_corner(s, i, j, k))
    }
}

/// Positions of the four corners of face `(s, i, j)` in `field`, m.
pub fn face_points(grid: &Grid, field: &impl NodeField, s: u32, i: u32, j: u32) -> [DVec3; 4] {
    grid.face_corners(s, i, j).map(|n| field.pos(n))
}

/// Bilinear weights of the corners `(0,0), (1,0), (1,1), (0,1)` at `(u, v)`: each corner's
/// weight is the area of the sub-rectangle opposite it over the face's area.
#[inline]
pub fn bilinear_weights(u: f64, v: f64) -> [f64; 4] {
    [(1.0 - u) * (1.0 - v), u * (1.0 - v), u * v, (1.0 - u) * v]
}

/// Point and (unnormalised) tangents of a bilinear patch at `(u, v)`.
fn bilinear_patch(x: &[DVec3; 4], u: f64, v: f64) -> (DVec3, DVec3, DVec3) {
    let w = bilinear_weights(u, v);
    let p = w[0] * x[0] + w[1] * x[1] + w[2] * x[2] + w[3] * x[3];
    let du = (1.0 - v) * (x[1] - x[0]) + v * (x[2] - x[3]);
    let dv = (1.0 - u) * (x[3] - x[0]) + u * (x[2] - x[1]);
    (p, du, dv)
}

/// Parameters `(u, v)` of the point of the patch `x` nearest to `p` (Gauss-Newton from the
/// centre, kept in `[-1, 2]`); outside `[0, 1]^2` when the nearest point is on a neighbour.
pub fn project_bilinear(x: &[DVec3; 4], p: DVec3) -> (f64, f64) {
    let (mut u, mut v) = (0.5, 0.5);
    for _ in 0..PROJECT_ITERS {
        let (q, du, dv) = bilinear_patch(x, u, v);
        let r = p - q;
        let (a, b, c) = (du.dot(du), du.dot(dv), dv.dot(dv));
        let det = a * c - b * b;
        if det <= 1e-30 * (a * c).max(1e-300) || !det.is_finite() {
            break;
        }
        let (g0, g1) = (du.dot(r), dv.dot(r));
        let su = (c * g0 - b * g1) / det;
        let sv = (a * g1 - b * g0) / det;
        u = (u + su).clamp(-1.0, 2.0);
        v = (v + sv).clamp(-1.0, 2.0);
        if su.abs().max(sv.abs()) < 1e-12 {
            break;
        }
    }
    (u, v)
}

/// Point and outward unit normal of face patch `x` on a side with outward sign `sign`, at
/// `(u, v)`.
pub fn patch_normal(x: &[DVec3; 4], u: f64, v: f64, sign: f64) -> (DVec3, DVec3) {
    let (p, du, dv) = bilinear_patch(x, u, v);
    let n = du.cross(dv);
    let len = n.length();
    let n = if len > 0.0 {
        n * (sign / len)
    } else {
        DVec3::ZERO
    };
    (p, n)
}

/// Parameter `t` in `[0, 1]` where the segment `p0 -> p1` crosses triangle `(a, b, c)`
/// (Moller-Trumbore, both sides), if it does.
pub fn segment_triangle(p0: DVec3, p1: DVec3, a: DVec3, b: DVec3, c: DVec3) -> Option<f64> {
    let d = p1 - p0;
    let e1 = b - a;
    let e2 = c - a;
    let pv = d.cross(e2);
    let det = e1.dot(pv);
    if det.abs() <= 1e-300 {
        return None;
    }
    let inv = 1.0 / det;
    let tv = p0 - a;
    let u = tv.dot(pv) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let qv = tv.cross(e1);
    let v = d.dot(qv) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = e2.dot(qv) * inv;
    (0.0..=1.0).contains(&t).then_some(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trilinear_inverse_round_trips_on_a_skewed_cell() {
        let x: [DVec3; 8] = std::array::from_fn(|k| {
            let g = DVec3::new((k & 1) as f64, ((k >> 1) & 1) as f64, ((k >> 2) & 1) as f64);
            g + DVec3::new(0.1 * g.y * g.z, -0.05 * g.x, 0.2 * g.x * g.y)
        });
        let xi = DVec3::new(0.3, 0.8, 0.55);
        let p = CellMap::new(x).eval(xi);
        let back = inverse_trilinear(&x, p, DVec3::splat(0.5)).unwrap();
        assert!((back - xi).length() < 1e-12, "{back}");
        let w = trilinear_weights(xi);
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn ordered_bits_keep_the_order_of_floats() {
        let xs = [
            -1e30f32, -2.5, -1e-30, -0.0, 0.0, 1e-30, 0.1, 0.10000001, 3.0, 1e30,
        ];
        for w in xs.windows(2) {
            assert!(ordered_bits(w[0]) <= ordered_bits(w[1]), "{w:?}");
        }
        for x in xs {
            assert_eq!(from_ordered(ordered_bits(x)).to_bits(), x.to_bits());
        }
    }

    #[test]
    fn collapsed_cell_holds_nothing() {
        let x = [DVec3::ZERO; 8];
        assert!(inverse_trilinear(&x, DVec3::splat(0.1), DVec3::splat(0.5)).is_none());
    }

    #[test]
    fn bilinear_projection_of_a_flat_square() {
        let x = [
            DVec3::new(0.0, 0.0, 0.0),
            DVec3::new(2.0, 0.0, 0.0),
            DVec3::new(2.0, 2.0, 0.0),
            DVec3::new(0.0, 2.0, 0.0),
        ];
        let (u, v) = project_bilinear(&x, DVec3::new(0.5, 1.5, -3.0));
        assert!((u - 0.25).abs() < 1e-12 && (v - 0.75).abs() < 1e-12);
        let (p, n) = patch_normal(&x, u, v, 1.0);
        assert!((p - DVec3::new(0.5, 1.5, 0.0)).length() < 1e-12);
        assert!((n - DVec3::Z).length() < 1e-12);
    }

    #[test]
    fn segment_crosses_triangle() {
        let t = segment_triangle(
            DVec3::new(0.2, 0.2, 1.0),
            DVec3::new(0.2, 0.2, -1.0),
            DVec3::ZERO,
            DVec3::X,
            DVec3::Y,
        );
        assert!((t.unwrap() - 0.5).abs() < 1e-15);
        assert!(
            segment_triangle(
                DVec3::new(0.8, 0.8, 1.0),
                DVec3::new(0.8, 0.8, -1.0),
                DVec3::ZERO,
                DVec3::X,
                DVec3::Y
            )
            .is_none()
        );
    }
}
