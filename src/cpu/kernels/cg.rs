//! CPU twin of `shaders/cg/`: the matrix-free product and the preconditioned conjugate
//! gradients on the free nodes.

use super::implicit_common::cell_apply;
use super::implicit_common::{
    Implicit, SysCoeffs, dot, fixed_sum, for_chunks, link_apply, scale, sub,
};
use crate::cpu::{CpuStepper, PAR_MIN, Vec3, add};
use crate::model::weights::share;

impl CpuStepper {
    /// `cg_matvec.wgsl`: `out = A v` (kg*m/s for v in m/s).
    pub(crate) fn cg_matvec(&self, im: &Implicit, v: &[Vec3], out: &mut [Vec3]) {
        let m = &self.model;
        let lat = &m.lattice;
        let (n, f) = (lat.node_count(), lat.slots_per_node());
        let sc = SysCoeffs::of(m);
        let jac = &im.jac;
        let mass = &self.mass_kg;
        let par = n * f.max(1) >= PAR_MIN;
        let cells = m
            .grid
            .filter(|_| !self.cells.is_empty())
            .map(|g| (g, &self.cells[..]));
        for_chunks(out, 1, par, |i0, ys| {
            for (k, y) in ys.iter_mut().enumerate() {
                let i = i0 + k;
                let vi = v[i];
                let mut acc = scale(vi, mass[i]);
                let mask = lat.node_mask[i];
                for o in 0..f {
                    // Both ends of a link share its weight's boundary bits.
                    let w = share(mask, m.offset_share_bits[o]);
                    let mut link = |s: usize, other: usize| {
                        acc = add(acc, link_apply(jac[s], sub(vi, v[other]), sc, w));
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
                if let Some((grid, cells)) = cells {
                    let g = lat.grid_index(i as u32);
                    acc = add(acc, cell_apply(cells, &grid, g, sc.cell, |j| v[j]));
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

    /// Preconditioned conjugate gradients on the free nodes, kernel by kernel as the GPU
    /// runs them: [`Self::cg_start`], [`Self::cg_begin`], then per iteration
    /// [`Self::cg_matvec`], [`Self::cg_alpha`], [`Self::cg_update`], [`Self::cg_beta`] and
    /// [`Self::cg_direction`].
    pub(crate) fn cg_solve(&self, im: &mut Implicit) {
        let n = self.model.lattice.node_count();
        let par = n * self.model.lattice.slots_per_node().max(1) >= PAR_MIN;
        let cap = self.model.integrator.max_iterations;
        let mut ap = std::mem::take(&mut im.ap);
        self.cg_start(im, &mut ap);
        let mut sc = self.cg_begin(im, par);
        let mut iterations = 0u32;
        while sc.rr > sc.goal && iterations < cap {
            self.cg_matvec(im, &im.p, &mut ap);
            let Some(alpha) = cg_alpha(im, &ap, sc.rz, par) else {
                break;
            };
            self.cg_update(im, &ap, alpha);
            iterations += 1;
            let Some(beta) = cg_beta(im, &mut sc, par) else {
                break;
            };
            cg_direction(im, beta);
        }
        im.ap = ap;
        let s = &mut im.stats;
        s.iterations = iterations;
        s.relative_residual = if sc.ref2 > 0.0 {
            (sc.rr / sc.ref2).sqrt()
        } else {
            0.0
        };
        s.converged = sc.rr <= sc.goal;
        s.total_iterations += iterations as u64;
        s.unconverged_steps += (!s.converged) as u64;
    }

    /// `cg_start.wgsl`: the starting residual `r = b - A x` on the free nodes (zero on
    /// constrained ones), `z = M^-1 r` and the first search direction `p = z`.
    fn cg_start(&self, im: &mut Implicit, ap: &mut [Vec3]) {
        let free = &self.model.node_constraint;
        self.cg_matvec(im, &im.x, ap);
        for i in 0..im.r.len() {
            im.r[i] = if free[i] == 0 {
                sub(im.b[i], ap[i])
            } else {
                [0.0; 3]
            };
        }
        for i in 0..im.r.len() {
            im.z[i] = precondition(im.inv_diag[i], im.r[i]);
            im.p[i] = im.z[i];
        }
    }

    /// `cg_begin.wgsl`: `r.z`, `r.r` and the goal, tolerance^2 times the larger of `b.b`
    /// and `r.r`.
    fn cg_begin(&self, im: &Implicit, par: bool) -> CgScalars {
        let n = im.r.len();
        let tol = self.model.integrator.tolerance;
        let bb = fixed_sum(n, par, |i| dot(im.b[i], im.b[i]));
        let rr = fixed_sum(n, par, |i| dot(im.r[i], im.r[i]));
        let ref2 = bb.max(rr);
        let rz = fixed_sum(n, par, |i| dot(im.r[i], im.z[i]));
        CgScalars {
            rr,
            rz,
            ref2,
            goal: tol * tol * ref2,
        }
    }

    /// `cg_update.wgsl`: `x += alpha p`, `r -= alpha A p` on the free nodes.
    fn cg_update(&self, im: &mut Implicit, ap: &[Vec3], alpha: f64) {
        let free = &self.model.node_constraint;
        for i in 0..im.x.len() {
            if free[i] == 0 {
                im.x[i] = add(im.x[i], scale(im.p[i], alpha));
                im.r[i] = sub(im.r[i], scale(ap[i], alpha));
            }
        }
    }
}

/// The solve's scalars (`cg_scal` on the GPU).
struct CgScalars {
    /// `r.r`, (kg*m/s)^2.
    rr: f64,
    /// `r.z`.
    rz: f64,
    /// The larger of `b.b` and the first `r.r`.
    ref2: f64,
    /// `r.r` at which the solve has converged.
    goal: f64,
}

/// The Jacobi preconditioner `M^-1 r`.
#[inline]
fn precondition(inv_diag: Vec3, r: Vec3) -> Vec3 {
    [inv_diag[0] * r[0], inv_diag[1] * r[1], inv_diag[2] * r[2]]
}

/// `cg_alpha.wgsl`: the step length `r.z / p.A p`; `None` when `p.A p` is not positive
/// (the solve stops).
fn cg_alpha(im: &Implicit, ap: &[Vec3], rz: f64, par: bool) -> Option<f64> {
    let pap = fixed_sum(im.p.len(), par, |i| dot(im.p[i], ap[i]));
    (pap > 0.0 && pap.is_finite()).then(|| rz / pap)
}

/// `cg_beta.wgsl`: the new `r.r`; `None` when it meets the goal (the solve ends), else
/// `z = M^-1 r` and `beta = r.z (new) / r.z (old)`.
fn cg_beta(im: &mut Implicit, sc: &mut CgScalars, par: bool) -> Option<f64> {
    let n = im.r.len();
    sc.rr = fixed_sum(n, par, |i| dot(im.r[i], im.r[i]));
    if sc.rr <= sc.goal {
        return None;
    }
    for i in 0..n {
        im.z[i] = precondition(im.inv_diag[i], im.r[i]);
    }
    let rz_new = fixed_sum(n, par, |i| dot(im.r[i], im.z[i]));
    let beta = rz_new / sc.rz;
    sc.rz = rz_new;
    Some(beta)
}

/// `cg_direction.wgsl`: the next search direction `p = z + beta p`.
fn cg_direction(im: &mut Implicit, beta: f64) {
    for i in 0..im.p.len() {
        im.p[i] = add(im.z[i], scale(im.p[i], beta));
    }
}
