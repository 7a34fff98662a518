//! CPU twin of `shaders/cg/`: the matrix-free product and the preconditioned conjugate
//! gradients on the free nodes.

use super::implicit_common::{Implicit, SysCoeffs, dot, fixed_sum, for_chunks, scale, sub};
use crate::cpu::{CpuStepper, PAR_MIN, Vec3, add};

impl CpuStepper {
    /// `cg_matvec.wgsl`: `out = A v` (kg*m/s for v in m/s).
    pub(crate) fn cg_matvec(&self, im: &Implicit, v: &[Vec3], out: &mut [Vec3]) {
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
    pub(crate) fn cg_solve(&self, im: &mut Implicit) {
        let n = self.model.lattice.node_count();
        let par = n * self.model.lattice.slots_per_node().max(1) >= PAR_MIN;
        let free = &self.model.node_constraint;
        let tol = self.model.integrator.tolerance;
        let cap = self.model.integrator.max_iterations;
        let mut ap = std::mem::take(&mut im.ap);
        self.cg_matvec(im, &im.x, &mut ap);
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
            self.cg_matvec(im, &im.p, &mut ap);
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
}
