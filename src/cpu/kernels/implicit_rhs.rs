//! CPU twin of `shaders/implicit_rhs.wgsl`: per node the right-hand side (links' predicted
//! forces, contact, tools, the volume term's predicted pressure, gravity) and the
//! system's diagonal.

use rayon::prelude::*;

use super::cg_planes::{gather_diagonal, gather_forces};
use super::common::for_cells_of;
use super::implicit_common::cell_rate;
use super::implicit_common::plane_penalty_predicted;
use super::implicit_common::{Implicit, SysCoeffs, scale, sub};
use crate::cpu::{CHUNK, CpuStepper, PAR_MIN, Vec3, add};
use crate::model::Friction;
use crate::model::weights::share;
use crate::stepper::Stepper;

impl CpuStepper {
    /// `implicit_rhs.wgsl`: per node the right-hand side `h F*`, the diagonal's inverse,
    /// plate and floor blocks, and the starting guess: the prescribed velocity change on
    /// constrained nodes, the previous step's solution elsewhere (a warm start: the
    /// velocity change varies slowly from step to step).
    pub(crate) fn implicit_rhs(&self, im: &mut Implicit) {
        let m = &self.model;
        let lat = &m.lattice;
        let (n, f) = (lat.node_count(), lat.slots_per_node());
        let h = m.h_s;
        let sc = SysCoeffs::of(m);
        let par = n * f.max(1) >= PAR_MIN;
        // Plate and floor contacts (surface nodes only: few).
        im.blocks.clear();
        let im_anchors = &mut im.anchor_updates;
        im_anchors.clear();
        let mut contact_f: Vec<(u32, Vec3)> = Vec::new();
        let next_plate = self.plate_positions_at(self.time_s() + h);
        let ctx = self.node_ctx();
        if m.has_contact() {
            for &s in &lat.surface {
                let i = s as usize;
                let pos = add(lat.rest_m[i], self.disp.get(i));
                let v = self.vel.get(i);
                let mut fsum = [0.0; 3];
                let mut blk = [0.0; 6];
                let mut any = false;
                let mask = lat.node_mask[i];
                let mut plane = |t: usize,
                                 normal: Vec3,
                                 point: Vec3,
                                 next: Vec3,
                                 bits: u32,
                                 lambda: f64,
                                 mu: f64,
                                 friction: Option<Friction>| {
                    let w = share(mask, bits);
                    let (lambda, mu) = (lambda * w, mu * w);
                    if friction.is_some() {
                        // Friction is explicit: the node kernel's, at the step's start
                        // (`NodeCtx::plane_contact`, as the GPU's implicit_rhs calls it),
                        // with the anchor moved on for the next step.
                        let k = i * m.plane_count() + t;
                        let (_, ft, _, next_anchor) =
                            ctx.plane_contact(t, mask, pos, v, self.anchors[k]);
                        fsum = add(fsum, ft);
                        any |= ft != [0.0; 3];
                        im_anchors.push((k, next_anchor));
                    }
                    if let Some(fp) =
                        plane_penalty_predicted(normal, point, next, pos, v, lambda, mu, h)
                    {
                        fsum = add(fsum, fp);
                        let w = h * (lambda * h + mu);
                        let nn = [
                            normal[0] * normal[0],
                            normal[1] * normal[1],
                            normal[2] * normal[2],
                            normal[0] * normal[1],
                            normal[0] * normal[2],
                            normal[1] * normal[2],
                        ];
                        for (b, x) in blk.iter_mut().zip(nn) {
                            *b += w * x;
                        }
                        any = true;
                    }
                };
                for (t, p) in m.plates.iter().enumerate() {
                    plane(
                        t,
                        p.normal,
                        self.tool_pos_m[t],
                        next_plate[t],
                        p.share_bits,
                        p.lambda,
                        p.mu,
                        p.friction,
                    );
                }
                if let Some(fl) = &m.floor {
                    plane(
                        m.plates.len(),
                        fl.normal,
                        fl.point,
                        fl.point,
                        fl.share_bits,
                        fl.lambda,
                        fl.mu,
                        fl.friction,
                    );
                }
                if any {
                    im.blocks.push((s, blk));
                    contact_f.push((s, fsum));
                }
            }
        }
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
        let b = &mut im.b;
        let x = &mut im.x;
        let inv = &mut im.inv_diag;
        let fill = |i0: usize, bs: &mut [Vec3], xs: &mut [Vec3], ds: &mut [Vec3]| {
            let len = bs.len();
            let mut lf = [[0.0; CHUNK]; 3];
            let mut ld = [[0.0; CHUNK]; 3];
            {
                let [fx, fy, fz] = &mut lf;
                gather_forces(
                    lat,
                    ps,
                    i0,
                    [&mut fx[..len], &mut fy[..len], &mut fz[..len]],
                );
                let [dx, dy, dz] = &mut ld;
                gather_diagonal(lat, ps, i0, &mut dx[..len], &mut dy[..len], &mut dz[..len]);
            }
            for k in 0..len {
                let (bb, xx, dd) = node(
                    i0 + k,
                    [lf[0][k], lf[1][k], lf[2][k]],
                    [ld[0][k], ld[1][k], ld[2][k]],
                );
                bs[k] = bb;
                if let Some(x) = xx {
                    xs[k] = x;
                }
                ds[k] = dd;
            }
        };
        if par {
            b.par_chunks_mut(CHUNK)
                .zip(x.par_chunks_mut(CHUNK))
                .zip(inv.par_chunks_mut(CHUNK))
                .enumerate()
                .for_each(|(k, ((bs, xs), ds))| fill(k * CHUNK, bs, xs, ds));
        } else {
            b.chunks_mut(CHUNK)
                .zip(x.chunks_mut(CHUNK))
                .zip(inv.chunks_mut(CHUNK))
                .enumerate()
                .for_each(|(k, ((bs, xs), ds))| fill(k * CHUNK, bs, xs, ds));
        }
        for (&(s, fc), &(_, blk)) in contact_f.iter().zip(&im.blocks) {
            let i = s as usize;
            if m.node_constraint[i] == 0 {
                im.b[i] = add(im.b[i], scale(fc, h));
                for (d, b) in im.inv_diag[i].iter_mut().zip(blk) {
                    *d += b;
                }
            }
        }
        for d in im.inv_diag.iter_mut() {
            for a in d.iter_mut() {
                *a = if *a > 0.0 { 1.0 / *a } else { 0.0 };
            }
        }
    }
}
