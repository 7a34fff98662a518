//! CPU twin of `shaders/contact_force.wgsl`: the distance and volume tools' forces.
//!
//! **Distance** (PAPER.md section 3): the tool is a point; it is in contact while
//! it is below the surface face it entered through, and that face is kept (a haptic
//! proxy) while the contact lasts, handed over to a neighbour face on the same side of the
//! box as the point slides past an edge of the face.
//!
//! Each evaluation (`contact_force.wgsl` does the same in f32):
//! 1. Without a face: if the point is inside the deformed object ([`geom::locate`]), the
//!    face is the first one the segment from the previous point to this one crosses
//!    inwards (triangles `(0,1,2)` and `(0,2,3)` of each face near the segment in lattice
//!    coordinates, Moller-Trumbore); if none is crossed (the tool started inside, or
//!    came in across several faces' corners), the face of the side nearest in lattice
//!    coordinates.
//! 2. With a face: project the point on its bilinear patch; while the projection falls
//!    outside the face and a neighbour exists on the same side, move to it (at most
//!    [`MAX_HANDOVER`] times); clamp the parameters to the face. A point that is no longer
//!    inside the object (it left through the entry face, or went right through and out of
//!    another) has no contact.
//! 3. Depth `p = (X(u,v) - P) . n` along the face's outward normal at the projection;
//!    `p <= 0` ends the contact. Otherwise the force on the tool is `(lambda p + mu
//!    closing) n` (clamped at zero: it only pushes), where `closing` is the rate at which
//!    the point goes deeper relative to the surface; the object gets the opposite, spread
//!    over the face's four corners by the bilinear weights of `(u, v)`.
//!
//! **Friction** of either tool ([`tool_friction`]): one anchor per tool, as a plate has
//! one per node. Where contact begins, the tool's contact point (the point itself; a volume
//! tool's overlap centroid, kept in the tool's frame so it turns and moves with the tool)
//! is held to the object's material point under it, kept in rest coordinates so that it
//! moves with the deformed object. A tangential spring between the two (the normal
//! penalty's stiffness: `lambda` for a distance tool, `lambda` times the contact's
//! projected area for a volume tool) and the damper `mu` give the friction, inside the
//! Coulomb cone `coefficient` times the normal force; beyond it the tool slides at the
//! cone's force and the material point moves so that the spring alone gives that force.
//! A distance tool's point is the proxy's point on the face (the point projected on the
//! surface), so that the spring sees only the tangential travel and not the depth, which
//! a tilting face would otherwise leak into it.
//! The object receives the friction with the normal force, spread the same way.

use glam::{DMat3, DVec3};

use super::contact_common::{self as geom, NodeField};
use super::voxel_overlap;
use super::voxel_overlap::VolumeSums;
use crate::contact::ContactResult;
use crate::contact::ToolPose;
use crate::contact::shape::ToolVoxels;
use crate::cpu::{CpuField, CpuStepper};
use crate::model::{ContactKind, Friction, Grid};

/// A tool's normal penalty on one node, linearised for the implicit system: the node's
/// share `s` of the tool's force (bilinear for a distance tool, the voxels' trilinear
/// weights for a volume tool; the shares sum to 1) times the tool's stiffness and damping
/// along the force's direction. The stiffness is the penalty's own derivative with
/// respect to the tool's depth along `dir` (`lambda` for a distance tool, `lambda A` for
/// a volume tool, `A` the overlap's projected area, `dV/d depth`), lumped onto the nodes
/// by their shares: the rigid-translation mode is exact, the block per node is symmetric
/// and positive semi-definite (so the solve stays conjugate gradients), and a node moving
/// alone meets at least its true stiffness (its own `dV/dx` is at most its share of `A`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolTerm {
    /// The node.
    pub node: u32,
    /// Unit direction of the tool's normal force on the object.
    pub dir: [f64; 3],
    /// The node's share of the penalty's stiffness, N/m.
    pub k_n_per_m: f64,
    /// The node's share of the penalty's damping, N*s/m.
    pub c_n_s_per_m: f64,
    /// The tool's velocity along `dir` over the coming step (the chord to its pose at the
    /// step's end), m/s.
    pub tool_speed_m_s: f64,
}

impl ToolTerm {
    /// The term's force change over a step of `h_s` s in which the node keeps velocity
    /// `vel` (m/s): the depth grows by `h (tool_speed - vel . dir)`, N.
    pub fn predicted_change_n(&self, vel: [f64; 3], h_s: f64) -> [f64; 3] {
        let d = self.dir;
        let closing = self.tool_speed_m_s - (vel[0] * d[0] + vel[1] * d[1] + vel[2] * d[2]);
        let f = h_s * self.k_n_per_m * closing;
        [f * d[0], f * d[1], f * d[2]]
    }

    /// Its block of the system `h (h k + c) dir dir^T`, kg (xx, yy, zz, xy, xz, yz).
    pub fn block_kg(&self, h_s: f64) -> [f64; 6] {
        let w = h_s * (h_s * self.k_n_per_m + self.c_n_s_per_m);
        super::implicit_common::outer_block(self.dir, w)
    }
}

/// The overlap's growth per depth `dV/d depth` (m^2), its footprint: the larger of the
/// tool boundary's vector area inside the object (right once the overlap is a voxel
/// deep or more, where the ramp's voxels may all sit at an occupancy of exactly 0 or 1)
/// and the voxels on the occupancy ramp (right while the overlap is thinner than a voxel,
/// where the boundary's occupancy-weighted area is a fraction of it), times a voxel's
/// face.
pub fn footprint_m2(sums: &VolumeSums, voxel_m: f64) -> f64 {
    DVec3::from_array(sums.boundary).length().max(sums.partial) * voxel_m * voxel_m
}

/// Face hand-overs per evaluation at most.
pub const MAX_HANDOVER: u32 = 8;
/// Faces per side and direction searched for the entry crossing at most.
pub const ENTRY_WINDOW: i64 = 16;

/// The proxy's memory between evaluations.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DistanceProxy {
    /// The face in contact, by [`Grid::face_id`].
    pub face: Option<u32>,
    /// The point at the previous evaluation, m.
    pub prev_m: Option<DVec3>,
    /// Friction's anchor.
    pub anchor: ToolAnchor,
}

/// A distance or volume tool's friction memory ([`tool_friction`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ToolAnchor {
    /// While in contact: the object's material point the tool holds to, in rest
    /// coordinates (m), and the tool's point held there, in the tool's frame (m).
    pub held: Option<(DVec3, DVec3)>,
    /// The tangential stiffness last used, N/m (a volume tool keeps it while its boundary
    /// normal vanishes, wholly inside the object).
    pub k_t: f64,
}

/// The material point at rest coordinates `r` (m, clamped to the rest box): its position
/// (m) and velocity (m/s), trilinear in its cell, and the derivative of its position with
/// respect to `r` (dimensionless).
pub fn material_point(grid: &Grid, field: &impl NodeField, r: DVec3) -> (DVec3, DVec3, DMat3) {
    let cells = DVec3::new(
        grid.cells[0] as f64,
        grid.cells[1] as f64,
        grid.cells[2] as f64,
    );
    let g = (r * grid.inv_spacing).clamp(DVec3::ZERO, cells);
    let c: [u32; 3] = std::array::from_fn(|a| (g[a].floor() as u32).min(grid.cells[a] - 1));
    let xi = g - DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64);
    let corners = grid.cell_corners(c);
    let map = geom::CellMap::new(corners.map(|n| field.pos(n)));
    let w = geom::trilinear_weights(xi);
    let v = (0..8).map(|k| w[k] * field.vel(corners[k])).sum();
    let jac = map.jacobian(xi) * DMat3::from_diagonal(grid.inv_spacing);
    (map.eval(xi), v, jac)
}

/// Friction of a tool at `pose` (module docs): where contact begins, the tool's point
/// `at_tool` (m, world) is held to the material point `at_rest` (rest coordinates, m);
/// with `follow` (a distance tool's proxy point) `at_tool` is the tool's point at every
/// evaluation, else it is kept in the tool's frame from the first.
/// `normal` is the unit direction of the normal force on the object, `f_normal` its
/// magnitude (N), `k_t` the tangential spring (N/m), `c_t` its damper (N*s/m). Returns
/// the friction on the object (N, tangential to `normal`) and updates the anchor.
#[allow(clippy::too_many_arguments)]
pub fn tool_friction(
    anchor: &mut ToolAnchor,
    friction: Friction,
    grid: &Grid,
    field: &impl NodeField,
    pose: &ToolPose,
    at_tool: DVec3,
    follow: bool,
    at_rest: DVec3,
    normal: DVec3,
    f_normal: f64,
    k_t: f64,
    c_t: f64,
) -> DVec3 {
    let rot = pose.rotation;
    let (rest, local) = *anchor
        .held
        .get_or_insert((at_rest, rot.inverse() * (at_tool - pose.position_m)));
    anchor.k_t = k_t;
    let (xa, va, jac) = material_point(grid, field, rest);
    let tangential = |v: DVec3| v - v.dot(normal) * normal;
    let point = if follow {
        at_tool
    } else {
        pose.position_m + rot * local
    };
    let rel = tangential(point - xa);
    let vt = tangential(pose.velocity_m_s - va);
    // On the tool.
    let mut f = -k_t * rel - c_t * vt;
    // No normal force, no friction (and no 0 x infinity for "stick").
    let limit = if f_normal > 0.0 {
        friction.coefficient * f_normal
    } else {
        0.0
    };
    let mag = f.length();
    if mag > limit {
        // Sliding: the force on the cone, the material point where the spring alone
        // gives it (moved through the inverse of the local map; by the rest spacing where
        // the cell has collapsed).
        f *= limit / mag;
        let shift = if k_t > 0.0 { rel + f / k_t } else { rel };
        let det = jac.determinant();
        let dr = if det.is_finite() && det.abs() > SINGULAR_MAP {
            jac.inverse() * shift
        } else {
            shift
        };
        anchor.held = Some(((rest + dr).clamp(DVec3::ZERO, grid.size_m), local));
    }
    -f
}

/// A local map `dX/dr` with a determinant at or below this is singular (a collapsed cell).
pub const SINGULAR_MAP: f64 = 1e-9;

/// A contact found by [`DistanceProxy::distance_update`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DistanceHit {
    /// The face in contact.
    pub face: u32,
    /// Its corner nodes, order `(0,0), (1,0), (1,1), (0,1)`.
    pub corners: [usize; 4],
    /// The bilinear weights of the contact point on them (sum 1).
    pub weights: [f64; 4],
    /// Depth below the face, m (> 0).
    pub depth_m: f64,
    /// Outward unit normal of the face at the contact point.
    pub normal: DVec3,
    /// The contact point on the face, m.
    pub surface_point_m: DVec3,
    /// That point's material point in rest coordinates, m.
    pub surface_rest_m: DVec3,
}

/// Rest position of node `n` (m): its grid point times the spacing (the box's minimum
/// corner at the origin).
fn rest_of(grid: &Grid, n: usize) -> DVec3 {
    let g = crate::model::lattice::grid_index_of(n as u32, grid.points);
    DVec3::new(g[0] as f64, g[1] as f64, g[2] as f64) * grid.spacing_m
}

impl DistanceProxy {
    /// One evaluation for the tool point `p` (m); see the module docs.
    pub fn distance_update(
        &mut self,
        grid: &Grid,
        field: &impl NodeField,
        p: DVec3,
    ) -> Option<DistanceHit> {
        let prev = self.prev_m.replace(p);
        let here = geom::locate(grid, field, p);
        if !here.inside {
            // Out of the object (through the entry face or any other): no contact.
            self.face = None;
            self.anchor.held = None;
            return None;
        }
        if self.face.is_none() {
            self.face = Some(entry_face(grid, field, prev, p, &here));
        }
        let mut face = self.face?;
        let (mut u, mut v) = (0.5, 0.5);
        let mut corners = [0usize; 4];
        let mut x = [DVec3::ZERO; 4];
        for k in 0..=MAX_HANDOVER {
            let (s, i, j) = grid.face_of_id(face);
            corners = grid.face_corners(s, i, j);
            x = geom::face_points(grid, field, s, i, j);
            (u, v) = geom::project_bilinear(&x, p);
            if k == MAX_HANDOVER {
                break;
            }
            let (ni, nj) = grid.side_faces(s);
            let step = |t: f64| if t < 0.0 { -1i64 } else { 1 };
            let try_u = (over(u) > 0.0)
                .then(|| i as i64 + step(u))
                .filter(|&n| (0..ni as i64).contains(&n));
            let try_v = (over(v) > 0.0)
                .then(|| j as i64 + step(v))
                .filter(|&n| (0..nj as i64).contains(&n));
            face = match (try_u, try_v) {
                (Some(n), m) if m.is_none() || over(u) >= over(v) => grid.face_id(s, n as u32, j),
                (_, Some(m)) => grid.face_id(s, i, m as u32),
                _ => break,
            };
        }
        let (s, fi, fj) = grid.face_of_id(face);
        let sign = geom::side_axes(s).3;
        let (u, v) = (u.clamp(0.0, 1.0), v.clamp(0.0, 1.0));
        let (surface, normal) = geom::patch_normal(&x, u, v, sign);
        let depth = (surface - p).dot(normal);
        if depth <= 0.0 || normal == DVec3::ZERO {
            self.face = None;
            self.anchor.held = None;
            return None;
        }
        self.face = Some(face);
        let weights = geom::bilinear_weights(u, v);
        let rest = grid.face_corners(s, fi, fj);
        Some(DistanceHit {
            face,
            corners,
            weights,
            depth_m: depth,
            normal,
            surface_point_m: surface,
            surface_rest_m: (0..4).map(|k| weights[k] * rest_of(grid, rest[k])).sum(),
        })
    }
}

impl DistanceHit {
    /// Force of the tool on the object, N: `-(lambda p + mu closing)^+ n` with `lambda`
    /// (N/m) and `mu` (N*s/m); `closing` is the point's speed into the surface relative to
    /// the surface's own velocity there.
    pub fn force_on_object_n(
        &self,
        field: &impl NodeField,
        tool_vel_m_s: DVec3,
        lambda: f64,
        mu: f64,
    ) -> DVec3 {
        let surf_vel: DVec3 = (0..4)
            .map(|k| self.weights[k] * field.vel(self.corners[k]))
            .sum();
        let closing = -(tool_vel_m_s - surf_vel).dot(self.normal);
        let mag = (lambda * self.depth_m + mu * closing).max(0.0);
        -mag * self.normal
    }
}

/// The face the point `p`, now inside (`here`), came in through (module docs, step 1).
/// How far a face parameter `t` lies outside `[0, 1]` (0 inside).
#[inline]
fn over(t: f64) -> f64 {
    (-t).max(t - 1.0).max(0.0)
}

/// A located point's lattice coordinates (cell index plus local coordinates), clamped
/// to one cell beyond the grid.
fn lattice_coords(grid: &Grid, l: &geom::Located) -> DVec3 {
    (DVec3::new(l.cell[0] as f64, l.cell[1] as f64, l.cell[2] as f64) + l.xi)
        .clamp(DVec3::splat(-1.0), DVec3::splat(1.0) + grid_cells(grid))
}

fn entry_face(
    grid: &Grid,
    field: &impl NodeField,
    prev: Option<DVec3>,
    p: DVec3,
    here: &geom::Located,
) -> u32 {
    let gp = lattice_coords(grid, here);
    if let Some(p0) = prev.filter(|&p0| p0 != p) {
        let g0 = lattice_coords(grid, &geom::locate(grid, field, p0));
        let lo = gp.min(g0) - DVec3::ONE;
        let hi = gp.max(g0) + DVec3::ONE;
        let mut best: Option<(f64, u32)> = None;
        for s in 0..geom::SIDES {
            let (a, b, c, sign) = geom::side_axes(s);
            let plane = if sign > 0.0 {
                grid.cells[a] as f64
            } else {
                0.0
            };
            if plane < lo[a] || plane > hi[a] {
                continue;
            }
            let range = |ax: usize| {
                let n = grid.cells[ax] as i64;
                let centre = gp[ax].floor() as i64;
                let first = (lo[ax].floor() as i64).max(centre - ENTRY_WINDOW).max(0);
                let last = (hi[ax].floor() as i64)
                    .min(centre + ENTRY_WINDOW)
                    .min(n - 1);
                first..=last
            };
            for j in range(c) {
                for i in range(b) {
                    let id = grid.face_id(s, i as u32, j as u32);
                    let x = grid
                        .face_corners(s, i as u32, j as u32)
                        .map(|n| field.pos(n));
                    let (_, n) = geom::patch_normal(&x, 0.5, 0.5, sign);
                    if (p - p0).dot(n) >= 0.0 {
                        continue;
                    }
                    for (q, r) in [(1, 2), (2, 3)] {
                        if let Some(t) = geom::segment_triangle(p0, p, x[0], x[q], x[r])
                            && best.is_none_or(|(bt, bid)| t < bt || (t == bt && id < bid))
                        {
                            best = Some((t, id));
                        }
                    }
                }
            }
        }
        if let Some((_, id)) = best {
            return id;
        }
    }
    nearest_side_face(grid, gp)
}

fn grid_cells(grid: &Grid) -> DVec3 {
    DVec3::new(
        grid.cells[0] as f64,
        grid.cells[1] as f64,
        grid.cells[2] as f64,
    )
}

/// The face under lattice coordinates `g` on the side nearest to them (ties: lowest side).
pub fn nearest_side_face(grid: &Grid, g: DVec3) -> u32 {
    let n = grid_cells(grid);
    let mut best = (f64::INFINITY, 0u32);
    for s in 0..geom::SIDES {
        let (a, _, _, sign) = geom::side_axes(s);
        let d = if sign > 0.0 { n[a] - g[a] } else { g[a] };
        if d < best.0 {
            best = (d, s);
        }
    }
    let s = best.1;
    let (_, b, c, _) = geom::side_axes(s);
    let pick = |ax: usize| (g[ax].floor().max(0.0) as u32).min(grid.cells[ax] - 1);
    grid.face_id(s, pick(b), pick(c))
}

/// A volume tool's memory between evaluations.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VolumeState {
    /// The last well-defined force direction (into the object).
    pub last_dir: Option<DVec3>,
    /// Friction's anchor.
    pub anchor: ToolAnchor,
}

/// The outcome of [`VolumeState::finalize_volume`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VolumeHit {
    /// Overlap volume, m^3.
    pub volume_m3: f64,
    /// Overlap centroid, m.
    pub centroid_m: DVec3,
    /// Unit direction of the force on the object.
    pub direction: DVec3,
    /// Force on the object, N.
    pub force_on_object_n: DVec3,
    /// Force per overlapping voxel, N (`force / N`).
    pub per_voxel_n: DVec3,
    /// The friction part of the force, N.
    pub friction_n: DVec3,
    /// Torque on the tool about its centre, N*m: every voxel's share of the force
    /// (`-per_voxel_n`) at its offset from the centre, summed, which is the centroid's
    /// offset crossed with the force on the tool.
    pub torque_on_tool_n_m: DVec3,
}

impl VolumeState {
    /// Step 3 from a pass's sums; `None` without overlap. `lambda` N/m^3, `mu` N*s/m;
    /// with `friction`, the tangential spring is `lambda` times the contact's projected
    /// area (the boundary normals' vector area: the normal penalty's stiffness, N/m).
    #[allow(clippy::too_many_arguments)]
    pub fn finalize_volume(
        &mut self,
        grid: &Grid,
        field: &impl NodeField,
        voxels: &ToolVoxels,
        pose: &ToolPose,
        sums: &VolumeSums,
        lambda: f64,
        mu: f64,
        friction: Option<Friction>,
    ) -> Option<VolumeHit> {
        if sums.count <= 0.0 {
            self.anchor.held = None;
            return None;
        }
        let n = sums.count;
        let volume = n * voxels.voxel_volume_m3();
        let mean_idx = DVec3::from_array(sums.index) / n;
        let dims = DVec3::new(
            voxels.dims[0] as f64,
            voxels.dims[1] as f64,
            voxels.dims[2] as f64,
        );
        let local = (mean_idx + DVec3::splat(0.5) - 0.5 * dims) * voxels.voxel_m;
        let centroid = pose.position_m + pose.rotation * local;
        let b = DVec3::from_array(sums.boundary);
        let dir = if b.length_squared() > 1e-12 {
            (pose.rotation * b).normalize()
        } else if let Some(d) = self.last_dir {
            d
        } else {
            nearest_side_inward(grid, centroid)
        };
        self.last_dir = Some(dir);
        let at = geom::locate(grid, field, centroid);
        let v_obj = geom::velocity_at(grid, field, &at);
        let closing = (pose.velocity_m_s - v_obj).dot(dir);
        let mag = (lambda * volume + mu * closing).max(0.0);
        let fric = match friction {
            Some(fr) => {
                let area = b.length() * voxels.voxel_m * voxels.voxel_m;
                let k_t = if b.length_squared() > 1e-12 {
                    lambda * area
                } else {
                    self.anchor.k_t
                };
                let cell = DVec3::new(at.cell[0] as f64, at.cell[1] as f64, at.cell[2] as f64);
                let rest = (cell + at.xi.clamp(DVec3::ZERO, DVec3::ONE)) * grid.spacing_m;
                tool_friction(
                    &mut self.anchor,
                    fr,
                    grid,
                    field,
                    pose,
                    centroid,
                    false,
                    rest,
                    dir,
                    mag,
                    k_t,
                    mu,
                )
            }
            None => DVec3::ZERO,
        };
        let force = mag * dir + fric;
        Some(VolumeHit {
            volume_m3: volume,
            centroid_m: centroid,
            direction: dir,
            force_on_object_n: force,
            per_voxel_n: force / n,
            friction_n: fric,
            torque_on_tool_n_m: (pose.rotation * local).cross(-force),
        })
    }
}

/// Inward normal of the side of the rest box nearest to `p` (ties: the lowest side in
/// the order -x, +x, -y, +y, -z, +z).
pub fn nearest_side_inward(grid: &Grid, p: DVec3) -> DVec3 {
    let mut best = (f64::INFINITY, DVec3::X);
    for s in 0..geom::SIDES {
        let (a, _, _, sign) = geom::side_axes(s);
        let d = if sign > 0.0 {
            grid.size_m[a] - p[a]
        } else {
            p[a]
        };
        if d < best.0 {
            let mut n = DVec3::ZERO;
            n[a] = -sign;
            best = (d, n);
        }
    }
    best.1
}

impl CpuStepper {
    /// The distance and volume tools' contact at the current time (the CPU twin of
    /// `voxel_overlap.wgsl` and `contact_force.wgsl`): results per tool, and the reactions
    /// spread over the nodes in `contact.extra`, tool by tool.
    pub(crate) fn contact_force(&mut self) {
        if self.model.contact_tools.is_empty() {
            return;
        }
        // The implicit system predicts the depth's growth from the tools' velocities over
        // the coming step (`next_vel`, set with the poses): the pose's own velocity is the
        // last step's, which at a keyframe's corner (or the first step) is another.
        let linearise = self.implicit.is_some();
        let c = &mut self.contact;
        for &n in &c.extra_touched {
            c.extra.set(n as usize, [0.0; 3]);
        }
        c.extra_touched.clear();
        c.terms.clear();
        let Some(grid) = self.model.grid else {
            return;
        };
        let field = CpuField {
            rest: &self.model.lattice.rest_m,
            disp: &self.disp,
            vel: &self.vel,
        };
        for (j, tool) in self.model.contact_tools.iter().enumerate() {
            let pose = c.poses[j];
            c.results[j] = ContactResult::default();
            match &tool.kind {
                ContactKind::Distance => {
                    let Some(hit) = c.proxies[j].distance_update(&grid, &field, pose.position_m)
                    else {
                        continue;
                    };
                    let f_n =
                        hit.force_on_object_n(&field, pose.velocity_m_s, tool.lambda, tool.mu);
                    let fric = match tool.friction {
                        Some(fr) => tool_friction(
                            &mut c.proxies[j].anchor,
                            fr,
                            &grid,
                            &field,
                            &pose,
                            hit.surface_point_m,
                            true,
                            hit.surface_rest_m,
                            -hit.normal,
                            f_n.length(),
                            tool.lambda,
                            tool.mu,
                        ),
                        None => DVec3::ZERO,
                    };
                    let f = f_n + fric;
                    for k in 0..4 {
                        c.add_extra(hit.corners[k], hit.weights[k] * f);
                    }
                    if linearise {
                        let dir = -hit.normal;
                        for k in 0..4 {
                            let s = hit.weights[k];
                            c.terms.push(ToolTerm {
                                node: hit.corners[k] as u32,
                                dir: dir.to_array(),
                                k_n_per_m: s * tool.lambda,
                                c_n_s_per_m: s * tool.mu,
                                tool_speed_m_s: c.next_vel[j].dot(dir),
                            });
                        }
                    }
                    c.results[j] = ContactResult {
                        force_on_object_n: f,
                        penetration: hit.depth_m,
                        point_m: Some(hit.surface_point_m),
                        friction_n: fric,
                        torque_on_tool_n_m: DVec3::ZERO,
                    };
                }
                ContactKind::Volume(vox) => {
                    let bounds = voxel_overlap::world_bounds(tool.shape.half_extents_m(), &pose);
                    let ob = c.object_bounds;
                    let object = (DVec3::from_array(ob.lo), DVec3::from_array(ob.hi));
                    let sums = if voxel_overlap::may_touch(bounds, object) {
                        voxel_overlap::voxel_overlap(
                            &grid,
                            &field,
                            vox,
                            &pose,
                            object,
                            &mut c.node_w,
                            &mut c.touched,
                        )
                    } else {
                        Default::default()
                    };
                    let hit = c.vstates[j].finalize_volume(
                        &grid,
                        &field,
                        vox,
                        &pose,
                        &sums,
                        tool.lambda,
                        tool.mu,
                        tool.friction,
                    );
                    let touched = std::mem::take(&mut c.touched);
                    let area = footprint_m2(&sums, vox.voxel_m);
                    for &n in &touched {
                        let w = std::mem::take(&mut c.node_w[n as usize]);
                        if let Some(h) = &hit {
                            c.add_extra(n as usize, w * h.per_voxel_n);
                            if linearise {
                                let s = w / sums.count;
                                c.terms.push(ToolTerm {
                                    node: n,
                                    dir: h.direction.to_array(),
                                    k_n_per_m: s * tool.lambda * area,
                                    c_n_s_per_m: s * tool.mu,
                                    tool_speed_m_s: c.next_vel[j].dot(h.direction),
                                });
                            }
                        }
                    }
                    c.touched = touched;
                    c.touched.clear();
                    if let Some(h) = hit {
                        c.results[j] = ContactResult {
                            force_on_object_n: h.force_on_object_n,
                            penetration: h.volume_m3,
                            point_m: Some(h.centroid_m),
                            friction_n: h.friction_n,
                            torque_on_tool_n_m: h.torque_on_tool_n_m,
                        };
                    }
                }
            }
        }
    }
}
