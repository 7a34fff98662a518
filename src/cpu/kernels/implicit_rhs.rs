//! CPU twin of `shaders/implicit_rhs.wgsl`: per node the right-hand side (links' predicted
//! forces, contact, tools, the volume term's predicted pressure, gravity) and the
//! system's diagonal.

use rayon::prelude::*;

use super::cg_planes::{gather_diagonal, gather_forces};
use super::common::for_cells_of;
use super::implicit_common::cell_rate;
use super::implicit_common::{Implicit, SysCoeffs, piece_len, scale, sub};
use super::implicit_common::{friction_linear, outer_block, plane_penalty_predicted};
use crate::cpu::{CpuStepper, PAR_MIN, Vec3, add};
use crate::model::weights::share;
use crate::stepper::Stepper;

impl CpuStepper {
    /// `implicit_rhs.wgsl`: per node the right-hand side `h F*`, the diagonal's inverse
    /// (plate and floor blocks included), and the start: the prescribed velocity change on
    /// constrained nodes, the last two solutions extrapolated elsewhere (the velocity
    /// change varies smoothly from step to step; the previous one alone leaves a residual
    /// about 100 times larger once the motion is steady). Like the shader, every node's
    /// values are computed in one place, in pieces of nodes that run in parallel.
    pub(crate) fn implicit_rhs(&self, im: &mut Implicit, tools: &[(u32, Vec3, [f64; 6])]) {
        let m = &self.model;
        let lat = &m.lattice;
        let (n, f) = (lat.node_count(), lat.slots_per_node());
        let h = m.h_s;
        let sc = SysCoeffs::of(m);
        let par = n * f.max(1) >= PAR_MIN;
        let contact_f = self.plane_contacts(im, par);
        let t_next = self.time_s() + h;
        let extra = (!m.contact_tools.is_empty()).then_some(&self.contact.extra);
        let ps = &im.planes;
        let (disp, vel, mass) = (&self.disp, &self.vel, &self.mass_kg);
        let cell_data = m
            .grid
            .filter(|_| !self.cells.is_empty())
            .map(|g| (g, &self.cells[..]));
        // `link` and `link_diag`: the node's links' predicted forces and their share of
        // its diagonal, gathered from the slot planes (`implicit_links`).
        let node = |i: usize, link: Vec3, link_diag: Vec3| -> (Vec3, Option<Vec3>, Vec3) {
            let mut acc = link;
            let mut diag = add([mass[i]; 3], link_diag);
            if let Some(e) = extra {
                acc = add(acc, e.get(i));
            }
            if let Some((grid, cells)) = cell_data {
                for_cells_of(&grid, lat.grid_index(i as u32), |ci, k, c| {
                    let e = cells[ci * 8 + k];
                    let rate = cell_rate(cells, &grid, ci, c, |j| vel.get(j));
                    let p = e[3] - sc.cell_rate * rate;
                    acc = add(acc, [p * e[0], p * e[1], p * e[2]]);
                    for (a, d) in diag.iter_mut().enumerate() {
                        *d += sc.cell * e[a] * e[a];
                    }
                });
            }
            if let Some(g) = m.gravity {
                acc = add(acc, scale(g, mass[i]));
            }
            let c = m.node_constraint[i];
            if c != 0 {
                let target = crate::kinematics::constraint_position(m, c as usize - 1, t_next);
                let dv = sub(scale(sub(target, disp.get(i)), 1.0 / h), vel.get(i));
                return ([0.0; 3], Some(dv), [0.0; 3]);
            }
            (scale(acc, h), None, diag)
        };
        // The plate and floor contacts (in node order: the surface's) and their blocks.
        let (contact_f, blocks, tools_ref) = (&contact_f[..], &im.blocks[..], tools);
        let constraint = &m.node_constraint;
        let fill = |i0: usize, out: RhsPiece| {
            let RhsPiece {
                b: bs,
                x: xs,
                x_prev: xp,
                inv: ds,
            } = out;
            let len = bs.len();
            crate::cpu::with_scratch(6 * len, |t| {
                t.fill(0.0);
                let (lf, ld) = t.split_at_mut(3 * len);
                let (fx, rest) = lf.split_at_mut(len);
                let (fy, fz) = rest.split_at_mut(len);
                gather_forces(lat, ps, i0, [&mut *fx, &mut *fy, &mut *fz]);
                let (dx, rest) = ld.split_at_mut(len);
                let (dy, dz) = rest.split_at_mut(len);
                gather_diagonal(lat, ps, i0, dx, dy, dz);
                for k in 0..len {
                    let (bb, xx, dd) = node(i0 + k, [fx[k], fy[k], fz[k]], [dx[k], dy[k], dz[k]]);
                    bs[k] = bb;
                    if let Some(x) = xx {
                        xs[k] = x;
                    }
                    ds[k] = dd;
                }
            });
            let lo = contact_f.partition_point(|&(s, _)| (s as usize) < i0);
            let hi = contact_f.partition_point(|&(s, _)| (s as usize) < i0 + len);
            for (&(s, fc), &(_, blk)) in contact_f[lo..hi].iter().zip(&blocks[lo..hi]) {
                let (i, k) = (s as usize, s as usize - i0);
                if constraint[i] == 0 {
                    bs[k] = add(bs[k], scale(fc, h));
                    for (d, b) in ds[k].iter_mut().zip(blk) {
                        *d += b;
                    }
                }
            }
            let lo = tools_ref.partition_point(|t| (t.0 as usize) < i0);
            let hi = tools_ref.partition_point(|t| (t.0 as usize) < i0 + len);
            for &(s, fc, blk) in &tools_ref[lo..hi] {
                let (i, k) = (s as usize, s as usize - i0);
                if constraint[i] == 0 {
                    bs[k] = add(bs[k], scale(fc, h));
                    for (d, b) in ds[k].iter_mut().zip(blk) {
                        *d += b;
                    }
                }
            }
            for k in 0..len {
                let (xi, pi) = (xs[k], xp[k]);
                xp[k] = xi;
                if constraint[i0 + k] == 0 {
                    xs[k] = [
                        2.0 * xi[0] - pi[0],
                        2.0 * xi[1] - pi[1],
                        2.0 * xi[2] - pi[2],
                    ];
                }
                for a in ds[k].iter_mut() {
                    *a = if *a > 0.0 { 1.0 / *a } else { 0.0 };
                }
            }
        };
        // Pieces of equal length, as many as a multiple of the threads (`piece_len`:
        // the threads finish together); each node's values do not depend on them.
        let piece = piece_len(n, par);
        let pieces =
            im.b.chunks_mut(piece)
                .zip(im.x.chunks_mut(piece))
                .zip(im.x_prev.chunks_mut(piece))
                .zip(im.inv_diag.chunks_mut(piece))
                .map(|(((b, x), x_prev), inv)| RhsPiece { b, x, x_prev, inv })
                .enumerate();
        if par {
            pieces
                .collect::<Vec<_>>()
                .into_par_iter()
                .for_each(|(k, out)| fill(k * piece, out));
        } else {
            pieces.for_each(|(k, out)| fill(k * piece, out));
        }
        im.blocks.extend(tools.iter().map(|&(s, _, blk)| (s, blk)));
    }

    /// The distance and volume tools' linearised penalties ([`ToolTerm`](super::contact_force::ToolTerm)s) per node, in
    /// node order, a node pushed by several tools summed: the force's predicted change
    /// over the step (N; the force at the step's start is in `contact.extra`) and the
    /// block of the system (kg).
    pub(crate) fn tool_terms(&self) -> Vec<(u32, Vec3, [f64; 6])> {
        let h = self.model.h_s;
        let mut out: Vec<(u32, Vec3, [f64; 6])> = self
            .contact
            .terms
            .iter()
            .map(|t| {
                let v = self.vel.get(t.node as usize);
                (t.node, t.predicted_change_n(v, h), t.block_kg(h))
            })
            .collect();
        out.sort_by_key(|t| t.0);
        out.dedup_by(|b, a| {
            if a.0 != b.0 {
                return false;
            }
            a.1 = add(a.1, b.1);
            for (x, y) in a.2.iter_mut().zip(b.2) {
                *x += y;
            }
            true
        });
        out
    }
}

/// One piece of nodes' slices of the vectors `implicit_rhs` writes: the right-hand side,
/// the start (and the last solution, kept for the next step's), the diagonal's inverse.
struct RhsPiece<'a> {
    b: &'a mut [Vec3],
    x: &'a mut [Vec3],
    x_prev: &'a mut [Vec3],
    inv: &'a mut [Vec3],
}

/// A plate's or the floor's terms for one step (`plane_contacts`).
struct PlaneTerm {
    /// The plane's index among the plates, then the floor (the anchors' index).
    t: usize,
    normal: Vec3,
    /// A point of the plane now and at the step's end, m.
    point: Vec3,
    next: Vec3,
    bits: u32,
    /// Per node, N/m and N*s/m (before the node's share).
    lambda: f64,
    mu: f64,
    friction: bool,
}

impl CpuStepper {
    /// Plate and floor contacts on the surface nodes: per node in contact now or by the
    /// prediction its force (returned) and its block of the system (`im.blocks`), in
    /// surface order; the friction anchors' updates into `im.anchor_updates`. The planes'
    /// terms are gathered once per step, so a node out of reach costs a few dot products;
    /// in pieces of the surface in parallel when `par`.
    fn plane_contacts(&self, im: &mut Implicit, par: bool) -> Vec<(u32, Vec3)> {
        let m = &self.model;
        let lat = &m.lattice;
        let h = m.h_s;
        im.blocks.clear();
        im.anchor_updates.clear();
        let mut contact_f = Vec::new();
        if !m.has_contact() {
            return contact_f;
        }
        let next_plate = self.plate_positions_at(self.time_s() + h);
        let mut planes: Vec<PlaneTerm> = m
            .plates
            .iter()
            .enumerate()
            .map(|(t, p)| PlaneTerm {
                t,
                normal: p.normal,
                point: self.tool_pos_m[t],
                next: next_plate[t],
                bits: p.share_bits,
                lambda: p.lambda,
                mu: p.mu,
                friction: p.friction.is_some(),
            })
            .collect();
        if let Some(fl) = &m.floor {
            planes.push(PlaneTerm {
                t: m.plates.len(),
                normal: fl.normal,
                point: fl.point,
                next: fl.point,
                bits: fl.share_bits,
                lambda: fl.lambda,
                mu: fl.mu,
                friction: fl.friction.is_some(),
            });
        }
        let ctx = self.node_ctx();
        let planes = &planes[..];
        let piece = |surface: &[u32]| {
            let mut out = PlaneOut::default();
            for &s in surface {
                let i = s as usize;
                let pos = add(lat.rest_m[i], self.disp.get(i));
                let v = self.vel.get(i);
                let mask = lat.node_mask[i];
                let mut fsum = [0.0; 3];
                let mut blk = [0.0; 6];
                let mut any = false;
                for p in planes {
                    let w = share(mask, p.bits);
                    let (lambda, mu) = (p.lambda * w, p.mu * w);
                    if p.friction {
                        // Friction at the step's start (`NodeCtx::plane_contact`, as the
                        // GPU's implicit_rhs calls it), the anchor moved on for the next
                        // step; a sticking node's anchor spring and damper in the system
                        // (`friction_linear`), a sliding node's cone force explicit.
                        let k = i * m.plane_count() + p.t;
                        let (_, ft, _, next_anchor) =
                            ctx.plane_contact(p.t, mask, pos, v, self.anchors[k]);
                        fsum = add(fsum, ft);
                        any |= ft != [0.0; 3];
                        if let Some((df, fb)) = friction_linear(
                            p.normal,
                            p.point,
                            p.next,
                            v,
                            lambda,
                            mu,
                            h,
                            next_anchor,
                        ) {
                            fsum = add(fsum, df);
                            for (b, x) in blk.iter_mut().zip(fb) {
                                *b += x;
                            }
                            any = true;
                        }
                        out.anchors.push((k, next_anchor));
                    }
                    let Some(fp) =
                        plane_penalty_predicted(p.normal, p.point, p.next, pos, v, lambda, mu, h)
                    else {
                        continue;
                    };
                    fsum = add(fsum, fp);
                    let nn = outer_block(p.normal, h * (lambda * h + mu));
                    for (b, x) in blk.iter_mut().zip(nn) {
                        *b += x;
                    }
                    any = true;
                }
                if any {
                    out.blocks.push((s, blk));
                    out.forces.push((s, fsum));
                }
            }
            out
        };
        // In pieces of the surface, in parallel where the lattice is large enough, the
        // pieces' lists joined in surface order (the same lists as one serial pass).
        let pieces: Vec<PlaneOut> = if par {
            let len = lat
                .surface
                .len()
                .div_ceil(4 * rayon::current_num_threads())
                .max(64);
            lat.surface.par_chunks(len).map(piece).collect()
        } else {
            vec![piece(&lat.surface)]
        };
        for p in pieces {
            im.blocks.extend(p.blocks);
            im.anchor_updates.extend(p.anchors);
            contact_f.extend(p.forces);
        }
        contact_f
    }
}

/// One piece of the surface's plate and floor contacts (`plane_contacts`), in node order:
/// per node in contact its block of the system and its force, and the friction anchors'
/// updates.
#[derive(Default)]
struct PlaneOut {
    blocks: Vec<(u32, [f64; 6])>,
    forces: Vec<(u32, Vec3)>,
    anchors: Vec<(usize, crate::cpu::kernels::common::Anchor)>,
}

#[cfg(test)]
mod tests {
    use glam::DVec3;

    use crate::cpu::CpuStepper;
    use crate::model::Model;
    use crate::scene::Scene;

    /// A 4 x 4 x 4 cm block on 4 x 4 x 4 cells, at rest, with one tool held `depth` m
    /// into the middle of its top face (implicit at 1 ms); `half` m from the tool's
    /// reference point to its lowest point.
    fn pressed(tool: &str, half: f64, depth: f64) -> CpuStepper {
        let z = 0.04 + half - depth;
        let text = format!(
            r#"
            [object]
            size = [0.04, 0.04, 0.04]
            divisions = [4, 4, 4]
            mass = 0.05
            [material]
            young = 20000.0
            eta1 = 50.0
            eta2 = 5000.0
            [[tool]]
            name = "t"
            {tool}
            keyframes = [[0.0, 0.0205, 0.0195, {z}], [1.0, 0.0205, 0.0195, {z}]]
            [simulation]
            dt = 1e-3
            duration = 0.01
            integrator = "implicit"
            "#
        );
        let s = Scene::from_toml_str(&text, "test").unwrap();
        let mut st = CpuStepper::new(Model::from_scene(&s).unwrap());
        st.tool_kinematics();
        st
    }

    const VOLUME: &str = r#"shape = { kind = "box", size = [0.01, 0.01, 0.01] }
        penalty = "volume"
        voxel = 0.001
        lambda = 1.0e8
        mu = 0.5"#;
    const DISTANCE: &str = r#"shape = { kind = "point" }
        penalty = "distance"
        lambda = 1000.0
        mu = 0.5"#;

    /// The tool's normal force on the object along `dir`, N, with the tool moved by `dz`
    /// m along `dir` (deeper for `dz > 0`).
    fn force_along(st: &mut CpuStepper, dir: DVec3, dz: f64) -> f64 {
        let saved = st.contact.poses[0];
        st.contact.poses[0].position_m += dz * dir;
        st.contact_force();
        let f = st.contact.results[0].force_on_object_n.dot(dir);
        st.contact.poses[0] = saved;
        f
    }

    #[test]
    fn a_tools_linearised_penalty_is_its_force_derivative_on_a_rigid_press_and_psd() {
        // A box 1.3 and 0.3 voxels into the undeformed top face (its face voxels on the
        // occupancy ramp, none at exactly 0 or 1; at 0.3 the boundary's occupancy-weighted
        // area is 0.3 of the footprint), and a point 2 mm in. On a flat face the
        // penalty's derivative with respect to the tool's depth is exactly lambda times
        // the footprint (100 voxel faces) or lambda, and the lumped terms must sum to it.
        for (tool, half, depth, k_total) in [
            (VOLUME, 0.005, 1.3e-3, 1.0e8 * 1e-4),
            (VOLUME, 0.005, 0.3e-3, 1.0e8 * 1e-4),
            (DISTANCE, 0.0, 2e-3, 1000.0),
        ] {
            let mut st = pressed(tool, half, depth);
            st.contact_force();
            let terms = st.contact.terms.clone();
            assert!(!terms.is_empty(), "{tool}: no contact");
            let dir = DVec3::from_array(terms[0].dir);
            assert!((dir - DVec3::new(0.0, 0.0, -1.0)).length() < 1e-12, "{dir}");
            let k: f64 = terms.iter().map(|t| t.k_n_per_m).sum();
            let c: f64 = terms.iter().map(|t| t.c_n_s_per_m).sum();
            let dz = 1e-7;
            let fd = (force_along(&mut st, dir, dz) - force_along(&mut st, dir, -dz)) / (2.0 * dz);
            assert!(
                (k / fd - 1.0).abs() < 1e-6 && (k / k_total - 1.0).abs() < 1e-9,
                "{tool}: terms {k} N/m, finite difference {fd} N/m, expected {k_total}"
            );
            assert!((c / 0.5 - 1.0).abs() < 1e-12, "the shares sum to one: {c}");
            // Every node's block of the system is symmetric (stored so) and positive
            // semi-definite: its leading minors are not negative.
            let h = 1e-3;
            for (_, _, b) in st.tool_terms() {
                let m1 = b[0];
                let m2 = b[0] * b[1] - b[3] * b[3];
                let m3 = b[0] * (b[1] * b[2] - b[5] * b[5]) - b[3] * (b[3] * b[2] - b[5] * b[4])
                    + b[4] * (b[3] * b[5] - b[1] * b[4]);
                let scale = (b[0] + b[1] + b[2]).max(1e-300);
                assert!(
                    m1 >= 0.0 && m2 >= -1e-12 * scale * scale && m3 >= -1e-12 * scale.powi(3),
                    "{b:?}"
                );
                assert!(b[0] + b[1] + b[2] <= h * (h * k_total + 0.5) * (1.0 + 1e-12));
            }
        }
    }
}
