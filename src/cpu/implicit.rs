//! Backward Euler for the CPU stepper: the twin of `implicit_links.wgsl`,
//! `implicit_rhs.wgsl`, `cg_*.wgsl` and `implicit_finish.wgsl`, kernel for kernel.
//!
//! The unknown is the velocity change `dv` over the step; positions follow as
//! `u' = u + h (v + dv)`. Forces are taken at the step's end, linearised once about its
//! start:
//!
//! - A link's tension at the end, with its length rate `r` held over the step and the Voigt
//!   extension on its exact update, is `T = c r + t_ext x_keep x` with
//!   `c = t_rate + t_ext x_rate` ([`LinkCoeffs::implicit_damping_n_s_per_m`]): a damper
//!   (bounded by `C2`, however stiff `K`) plus a constant. Its direction turns with the
//!   ends' relative velocity; for a link in tension that adds the geometric stiffness
//!   `T / len` across it (links in compression leave it out, which keeps the system
//!   positive definite: buckling stays explicit).
//! - Plates and the floor on surface nodes: the penalty at the predicted end-of-step
//!   depth, with `lambda h + mu` along the normal in the system (active set from the
//!   prediction).
//! - Distance and volume tools and gravity: explicit (their step limit is what
//!   [`crate::model::stability`] still reports).
//!
//! So `(M + h C + h^2 K_g + h B) dv = h F*`, symmetric positive definite, solved by
//! conjugate gradients with a Jacobi (diagonal) preconditioner, matrix-free: each product
//! visits every node's links from both ends, as the GPU does. Constrained nodes take their
//! prescribed velocity change and drop out of the solve (projected CG). The solve stops at
//! `|r| <= tolerance * max(|b|, |r0|)` or after `max_iterations`; an unconverged iterate is
//! used as it is and counted in [`SolveStats`].
//!
//! [`LinkCoeffs::implicit_damping_n_s_per_m`]: crate::model::LinkCoeffs::implicit_damping_n_s_per_m

use rayon::prelude::*;

use super::{CHUNK, CpuStepper, PAR_MIN, Vec3, add};
use crate::contact::plane_penalty_predicted;
use crate::stepper::Stepper;

/// What the last implicit solve did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SolveStats {
    /// Conjugate-gradient iterations of the last step.
    pub iterations: u32,
    /// Its final residual relative to the right-hand side.
    pub relative_residual: f64,
    /// Whether it reached the tolerance.
    pub converged: bool,
    /// Iterations over every step so far.
    pub total_iterations: u64,
    /// Steps that stopped at the iteration cap.
    pub unconverged_steps: u64,
}

/// The implicit integrator's work space.
#[derive(Debug, Clone, Default)]
pub(super) struct Implicit {
    /// Per link slot `a * F + o`: unit direction from `a` to `b`, and the geometric
    /// stiffness `max(T, 0) / len` (N/m) in `w`; zero for slots without a link.
    jac: Vec<[f64; 4]>,
    /// Per link slot: the force on end `a` predicted for the step's end, N.
    rhs_link: Vec<Vec3>,
    /// Per node: right-hand side `h F*` (kg*m/s), unknown `dv` (m/s), residual, search
    /// direction, matrix product, preconditioned residual.
    b: Vec<Vec3>,
    x: Vec<Vec3>,
    r: Vec<Vec3>,
    p: Vec<Vec3>,
    ap: Vec<Vec3>,
    z: Vec<Vec3>,
    /// Inverse of the system's diagonal, 1/kg; zero on constrained nodes.
    inv_diag: Vec<Vec3>,
    /// Surface nodes in plate or floor contact: `h (lambda h + mu) n n^T` summed over the
    /// contacts (kg; xx, yy, zz, xy, xz, yz).
    blocks: Vec<(u32, [f64; 6])>,
    pub(super) stats: SolveStats,
}

impl Implicit {
    pub(super) fn new(nodes: usize, slots: usize) -> Implicit {
        let v = || vec![[0.0; 3]; nodes];
        Implicit {
            jac: vec![[0.0; 4]; slots],
            rhs_link: vec![[0.0; 3]; slots],
            b: v(),
            x: v(),
            r: v(),
            p: v(),
            ap: v(),
            z: v(),
            inv_diag: v(),
            blocks: Vec::new(),
            stats: SolveStats::default(),
        }
    }
}

#[inline]
fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
fn scale(a: Vec3, s: f64) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

#[inline]
fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Sum of `f(i)` over `0..n` in a fixed order (chunk partials, then in sequence), so the
/// result does not depend on the thread count.
fn fixed_sum(n: usize, par: bool, f: impl Fn(usize) -> f64 + Sync) -> f64 {
    let chunk = |k: usize| {
        let lo = k * CHUNK;
        (lo..(lo + CHUNK).min(n)).map(&f).sum::<f64>()
    };
    let chunks = n.div_ceil(CHUNK);
    if par {
        let parts: Vec<f64> = (0..chunks).into_par_iter().map(chunk).collect();
        parts.iter().sum()
    } else {
        (0..chunks).map(chunk).sum()
    }
}

/// Runs `f(first index, chunk)` over `CHUNK`-sized pieces of `out`, in parallel when `par`.
fn for_chunks<T: Send>(out: &mut [T], per: usize, par: bool, f: impl Fn(usize, &mut [T]) + Sync) {
    let size = CHUNK * per;
    if par {
        out.par_chunks_mut(size)
            .enumerate()
            .for_each(|(k, c)| f(k * CHUNK, c));
    } else {
        out.chunks_mut(size)
            .enumerate()
            .for_each(|(k, c)| f(k * CHUNK, c));
    }
}

/// The system's constant parts for a matrix product: per-link damping `h c` (kg/s... times
/// h: kg) and the step.
#[derive(Clone, Copy)]
struct SysCoeffs {
    /// `h c`, kg: the link damping's share of the system.
    hc: f64,
    /// `h^2`, s^2: multiplies the geometric stiffness.
    h2: f64,
}

impl CpuStepper {
    /// One backward-Euler step from the state at the current time (the link planes hold
    /// the current Voigt extensions; contact tools were evaluated), replacing the node
    /// kernel of the symplectic step.
    pub(super) fn implicit_nodes(&mut self) {
        let mut im = self.implicit.take().expect("implicit work space");
        self.implicit_links(&mut im);
        self.implicit_rhs(&mut im);
        self.cg_solve(&mut im);
        self.implicit_finish(&im);
        self.implicit = Some(im);
    }

    /// `implicit_links.wgsl`: per link slot its direction, geometric stiffness and the
    /// tension predicted for the step's end as a force on end `a`.
    fn implicit_links(&self, im: &mut Implicit) {
        let lat = &self.model.lattice;
        let f = lat.slots_per_node();
        let n = lat.node_count();
        if f == 0 {
            return;
        }
        let c = self.model.coeffs;
        let damping = c.implicit_damping_n_s_per_m();
        let keep = c.t_ext * c.x_keep;
        let h = self.model.h_s;
        let (disp, vel) = (&self.disp, &self.vel);
        let par = n * f >= PAR_MIN;
        let jac = &mut im.jac;
        let rhs = &mut im.rhs_link;
        let work = |a0: usize, jac: &mut [[f64; 4]], rhs: &mut [Vec3]| {
            for (k, (j, t)) in jac.iter_mut().zip(rhs.iter_mut()).enumerate() {
                let (a, o) = (a0 + k / f, k % f);
                *j = [0.0; 4];
                *t = [0.0; 3];
                if lat.node_mask[a] & (1 << o) == 0 {
                    continue;
                }
                let b = (a as i64 + lat.offset_delta[o]) as usize;
                let d = add(lat.offset_rest_vec_m[o], sub(disp.get(b), disp.get(a)));
                let len = dot(d, d).sqrt();
                if len <= 1e-12 * lat.offset_rest_len_m[o] {
                    continue;
                }
                let dir = scale(d, 1.0 / len);
                let w = sub(vel.get(b), vel.get(a));
                let ldot = dot(w, dir);
                let tension = damping * ldot + keep * self.ext[self.slot(a, o)];
                let kg = tension.max(0.0) / len;
                let across = sub(w, scale(dir, ldot));
                *j = [dir[0], dir[1], dir[2], kg];
                *t = add(scale(dir, tension), scale(across, h * kg));
            }
        };
        let size = CHUNK * f;
        if par {
            jac.par_chunks_mut(size)
                .zip(rhs.par_chunks_mut(size))
                .enumerate()
                .for_each(|(k, (j, t))| work(k * CHUNK, j, t));
        } else {
            jac.chunks_mut(size)
                .zip(rhs.chunks_mut(size))
                .enumerate()
                .for_each(|(k, (j, t))| work(k * CHUNK, j, t));
        }
    }

    /// `implicit_rhs.wgsl`: per node the right-hand side `h F*`, the diagonal's inverse,
    /// plate and floor blocks, and the starting guess: the prescribed velocity change on
    /// constrained nodes, the previous step's solution elsewhere (a warm start: the
    /// velocity change varies slowly from step to step).
    fn implicit_rhs(&self, im: &mut Implicit) {
        let m = &self.model;
        let lat = &m.lattice;
        let (n, f) = (lat.node_count(), lat.slots_per_node());
        let h = m.h_s;
        let sc = SysCoeffs {
            hc: h * m.coeffs.implicit_damping_n_s_per_m(),
            h2: h * h,
        };
        let par = n * f.max(1) >= PAR_MIN;
        // Plate and floor contacts (surface nodes only: few).
        im.blocks.clear();
        let mut contact_f: Vec<(u32, Vec3)> = Vec::new();
        let next_plate = self.plate_positions_at(self.time_s() + h);
        if m.has_contact() {
            for &s in &lat.surface {
                let i = s as usize;
                let pos = add(lat.rest_m[i], self.disp.get(i));
                let v = self.vel.get(i);
                let mut fsum = [0.0; 3];
                let mut blk = [0.0; 6];
                let mut any = false;
                let mut plane = |normal: Vec3, point: Vec3, next: Vec3, lambda: f64, mu: f64| {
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
                    plane(p.normal, self.tool_pos_m[t], next_plate[t], p.lambda, p.mu);
                }
                if let Some(fl) = &m.floor {
                    plane(fl.normal, fl.point, fl.point, fl.lambda, fl.mu);
                }
                if any {
                    im.blocks.push((s, blk));
                    contact_f.push((s, fsum));
                }
            }
        }
        let t_next = self.time_s() + h;
        let extra = (!m.contact_tools.is_empty()).then_some(&self.contact.extra);
        let (jac, rhs_link) = (&im.jac, &im.rhs_link);
        let (disp, vel, mass) = (&self.disp, &self.vel, &self.mass_kg);
        let node = |i: usize| -> (Vec3, Option<Vec3>, Vec3) {
            let mut acc = [0.0; 3];
            let mut diag = [mass[i]; 3];
            let mask = lat.node_mask[i];
            for o in 0..f {
                let mut visit = |s: usize, sign: f64| {
                    acc = add(acc, scale(rhs_link[s], sign));
                    let j = jac[s];
                    for (a, d) in diag.iter_mut().enumerate() {
                        *d += (sc.hc - sc.h2 * j[3]) * j[a] * j[a] + sc.h2 * j[3];
                    }
                };
                if mask & (1 << o) != 0 {
                    visit(i * f + o, 1.0);
                }
                if mask & (1 << (f + o)) != 0 {
                    let b = (i as i64 - lat.offset_delta[o]) as usize;
                    visit(b * f + o, -1.0);
                }
            }
            if let Some(e) = extra {
                acc = add(acc, e.get(i));
            }
            if let Some(g) = m.gravity {
                acc = add(acc, scale(g, mass[i]));
            }
            let c = m.node_constraint[i];
            if c != 0 {
                let target = m.constraints[c as usize - 1].track.at(t_next);
                let dv = sub(scale(sub(target, disp.get(i)), 1.0 / h), vel.get(i));
                return ([0.0; 3], Some(dv), [0.0; 3]);
            }
            (scale(acc, h), None, diag)
        };
        let b = &mut im.b;
        let x = &mut im.x;
        let inv = &mut im.inv_diag;
        let fill = |i0: usize, bs: &mut [Vec3], xs: &mut [Vec3], ds: &mut [Vec3]| {
            for k in 0..bs.len() {
                let (bb, xx, dd) = node(i0 + k);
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

    /// `cg_matvec.wgsl`: `out = A v` (kg*m/s for v in m/s).
    fn matvec(&self, im: &Implicit, v: &[Vec3], out: &mut [Vec3]) {
        let m = &self.model;
        let lat = &m.lattice;
        let (n, f) = (lat.node_count(), lat.slots_per_node());
        let h = m.h_s;
        let sc = SysCoeffs {
            hc: h * m.coeffs.implicit_damping_n_s_per_m(),
            h2: h * h,
        };
        let jac = &im.jac;
        let mass = &self.mass_kg;
        let par = n * f.max(1) >= PAR_MIN;
        for_chunks(out, 1, par, |i0, ys| {
            for (k, y) in ys.iter_mut().enumerate() {
                let i = i0 + k;
                let vi = v[i];
                let mut acc = scale(vi, mass[i]);
                let mask = lat.node_mask[i];
                for o in 0..f {
                    let mut link = |s: usize, other: usize| {
                        let j = jac[s];
                        let d = [j[0], j[1], j[2]];
                        let delta = sub(vi, v[other]);
                        let along = (sc.hc - sc.h2 * j[3]) * dot(d, delta);
                        acc = add(acc, add(scale(d, along), scale(delta, sc.h2 * j[3])));
                    };
                    let delta = lat.offset_delta[o];
                    if mask & (1 << o) != 0 {
                        link(i * f + o, (i as i64 + delta) as usize);
                    }
                    if mask & (1 << (f + o)) != 0 {
                        let b = (i as i64 - delta) as usize;
                        link(b * f + o, b);
                    }
                }
                *y = acc;
            }
        });
        for &(s, blk) in &im.blocks {
            let i = s as usize;
            let p = v[i];
            out[i] = add(
                out[i],
                [
                    blk[0] * p[0] + blk[3] * p[1] + blk[4] * p[2],
                    blk[3] * p[0] + blk[1] * p[1] + blk[5] * p[2],
                    blk[4] * p[0] + blk[5] * p[1] + blk[2] * p[2],
                ],
            );
        }
    }

    /// `cg_start.wgsl`, `cg_update.wgsl`, `cg_direction.wgsl` and the scalar kernels:
    /// preconditioned conjugate gradients on the free nodes.
    fn cg_solve(&self, im: &mut Implicit) {
        let n = self.model.lattice.node_count();
        let par = n * self.model.lattice.slots_per_node().max(1) >= PAR_MIN;
        let free = &self.model.node_constraint;
        let tol = self.model.integrator.tolerance;
        let cap = self.model.integrator.max_iterations;
        let mut ap = std::mem::take(&mut im.ap);
        self.matvec(im, &im.x, &mut ap);
        for i in 0..n {
            im.r[i] = if free[i] == 0 {
                sub(im.b[i], ap[i])
            } else {
                [0.0; 3]
            };
        }
        let bb = fixed_sum(n, par, |i| dot(im.b[i], im.b[i]));
        let mut rr = fixed_sum(n, par, |i| dot(im.r[i], im.r[i]));
        let ref2 = bb.max(rr);
        let mul = |a: Vec3, b: Vec3| [a[0] * b[0], a[1] * b[1], a[2] * b[2]];
        for i in 0..n {
            im.z[i] = mul(im.inv_diag[i], im.r[i]);
            im.p[i] = im.z[i];
        }
        let mut rz = fixed_sum(n, par, |i| dot(im.r[i], im.z[i]));
        let mut iterations = 0u32;
        let goal = tol * tol * ref2;
        while rr > goal && iterations < cap {
            self.matvec(im, &im.p, &mut ap);
            let pap = fixed_sum(n, par, |i| dot(im.p[i], ap[i]));
            if pap <= 0.0 || !pap.is_finite() {
                break;
            }
            let alpha = rz / pap;
            for i in 0..n {
                if free[i] == 0 {
                    im.x[i] = add(im.x[i], scale(im.p[i], alpha));
                    im.r[i] = sub(im.r[i], scale(ap[i], alpha));
                }
            }
            iterations += 1;
            rr = fixed_sum(n, par, |i| dot(im.r[i], im.r[i]));
            if rr <= goal {
                break;
            }
            for i in 0..n {
                im.z[i] = mul(im.inv_diag[i], im.r[i]);
            }
            let rz_new = fixed_sum(n, par, |i| dot(im.r[i], im.z[i]));
            let beta = rz_new / rz;
            rz = rz_new;
            for i in 0..n {
                im.p[i] = add(im.z[i], scale(im.p[i], beta));
            }
        }
        im.ap = ap;
        let s = &mut im.stats;
        s.iterations = iterations;
        s.relative_residual = if ref2 > 0.0 { (rr / ref2).sqrt() } else { 0.0 };
        s.converged = rr <= goal;
        s.total_iterations += iterations as u64;
        s.unconverged_steps += (!s.converged) as u64;
    }

    /// `implicit_finish.wgsl`: `v += dv; u += h v` (constrained nodes are then set to their
    /// prescribed state by the caller).
    fn implicit_finish(&mut self, im: &Implicit) {
        let h = self.model.h_s;
        let mut max_u2 = 0.0f64;
        for (i, dv) in im.x.iter().enumerate() {
            let v = add(self.vel.get(i), *dv);
            let u = add(self.disp.get(i), scale(v, h));
            self.vel.set(i, v);
            self.disp.set(i, u);
            max_u2 = max_u2.max(dot(u, u));
        }
        self.contact.max_disp_m = max_u2.sqrt();
    }

    /// The plates' positions at `t_s` (keyframed, or the externally set pose moved on
    /// along its velocity), m.
    fn plate_positions_at(&self, t_s: f64) -> Vec<Vec3> {
        let mut out = vec![[0.0; 3]; self.model.plates.len()];
        for (k, slot) in self.model.tool_slots.iter().enumerate() {
            if let crate::model::ToolSlot::Plate(i) = *slot {
                out[i] = match self.tool_override[k] {
                    Some(s) => s.position_at(t_s),
                    None => self.model.plates[i].track.at(t_s),
                };
            }
        }
        out
    }

    /// The last implicit solve's statistics (`None` with the symplectic integrator).
    pub fn solve_stats(&self) -> Option<SolveStats> {
        self.implicit.as_ref().map(|im| im.stats)
    }
}
