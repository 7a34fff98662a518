//! CPU twin of `shaders/implicit_links.wgsl`.

use rayon::prelude::*;

use super::implicit_common::{Implicit, dot, scale, sub};
use crate::cpu::{CHUNK, CpuStepper, PAR_MIN, Vec3, add};

impl CpuStepper {
    /// `implicit_links.wgsl`: per link slot its direction, geometric stiffness and the
    /// tension predicted for the step's end (times the link's cell weight) as a force on
    /// end `a`.
    pub(crate) fn implicit_links(&self, im: &mut Implicit) {
        let lat = &self.model.lattice;
        let f = lat.slots_per_node();
        let n = lat.node_count();
        if f == 0 {
            return;
        }
        let c = self.model.coeffs;
        let damping = c.implicit_damping_n_s_per_m();
        let keep = c.t_ext * (1.0 - c.x_loss);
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
                let tension = (damping * ldot + keep * self.ext[self.slot(a, o)])
                    * self.model.link_weight(a, o);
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
}
