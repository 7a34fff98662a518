//! CPU twin of `shaders/cg/`: the matrix-free product and the preconditioned conjugate
//! gradients on the free nodes.

use super::implicit_common::cell_apply;
use super::implicit_common::{Implicit, SysCoeffs, dot, fixed_sum, for_chunks, scale, sub};
use crate::cpu::{CHUNK, CpuStepper, PAR_MIN, Planes3, Vec3, add};
use crate::model::Lattice;

/// The implicit system's link part on the slot planes (plane `o`, node `a` at `o * stride
/// + pad + a`, the stepper's layout): per link `K_s = a d d^T + b I`, `d` its unit
/// direction, `a = h c w - h^2 k_g` and `b = h^2 k_g` (kg, `w` its cell weight, `k_g` its
/// geometric stiffness); zero where a slot has no link. With it the product computes each
/// link's `K_s (v_a - v_b)` as the same expression from both ends (so the same bits, and
/// no per-link product through memory), per node forward minus backward in offset order
/// (deterministic), over contiguous runs of the planes that vectorise, as the explicit
/// kernels gather; the GPU's `cg_matvec.wgsl` does the same per node, one thread each.
#[derive(Debug, Clone, Default)]
pub(crate) struct PlaneSystem {
    pub(crate) stride: usize,
    pub(crate) pad: usize,
    /// Per slot: the link's cell weight, 0 where the slot has no link (fixed).
    pub(crate) weight: Vec<f64>,
    /// Per slot: the unit direction from `a` to `b` and `a`, `b` of `K_s`, kg.
    pub(crate) d: Planes3,
    pub(crate) a: Vec<f64>,
    pub(crate) b: Vec<f64>,
    /// Per slot: the link's predicted force on end `a`, N.
    pub(crate) rhs: Planes3,
    /// Per slot: `K_s`'s diagonal, kg (both ends' diagonals take it).
    pub(crate) diag: Planes3,
    /// The product's input on padded planes, m/s.
    v: Planes3,
}

impl PlaneSystem {
    /// For `model`'s lattice on planes of `stride` elements with `pad` leading ones.
    pub(crate) fn new(model: &crate::model::Model, stride: usize, pad: usize) -> PlaneSystem {
        let lat = &model.lattice;
        let f = lat.slots_per_node();
        let mut weight = vec![0.0; f * stride];
        for o in 0..f {
            for a in 0..lat.node_count() {
                if lat.node_mask[a] & (1 << o) != 0 {
                    weight[o * stride + pad + a] = model.link_weight(a, o);
                }
            }
        }
        let planes = || Planes3::zeros(f * stride);
        PlaneSystem {
            stride,
            pad,
            weight,
            d: planes(),
            a: vec![0.0; f * stride],
            b: vec![0.0; f * stride],
            rhs: planes(),
            diag: planes(),
            v: Planes3::zeros(stride),
        }
    }
}

impl CpuStepper {
    /// `cg_matvec.wgsl`: `out = A v` (kg*m/s for v in m/s), the links on the slot planes
    /// ([`PlaneSystem`]).
    pub(crate) fn cg_matvec(
        &self,
        ps: &mut PlaneSystem,
        blocks: &[(u32, [f64; 6])],
        v: &[Vec3],
        out: &mut [Vec3],
    ) {
        let m = &self.model;
        let lat = &m.lattice;
        let n = lat.node_count();
        let sc = SysCoeffs::of(m);
        let mass = &self.mass_kg;
        let par = n * lat.slots_per_node().max(1) >= PAR_MIN;
        let cells = m
            .grid
            .filter(|_| !self.cells.is_empty())
            .map(|g| (g, &self.cells[..]));
        let PlaneSystem {
            stride,
            pad,
            d,
            a,
            b,
            v: vp,
            ..
        } = ps;
        let (stride, pad) = (*stride, *pad);
        for (i, vi) in v.iter().enumerate() {
            vp.x[pad + i] = vi[0];
            vp.y[pad + i] = vi[1];
            vp.z[pad + i] = vi[2];
        }
        // Per node chunk and offset, the forward links' `K_s (v_i - v_{i+delta})` minus
        // the backward links' `K_s (v_{i-delta} - v_i)`: each link's product is the same
        // expression from both ends (the same bits), computed where it is gathered, so
        // that no per-link product goes through memory.
        let (d, a, b, vp) = (&*d, &*a, &*b, &*vp);
        for_chunks(out, 1, par, |i0, ys| {
            let len = ys.len();
            let (mut ax, mut ay, mut az) = ([0.0; CHUNK], [0.0; CHUNK], [0.0; CHUNK]);
            let (ax, ay, az) = (&mut ax[..len], &mut ay[..len], &mut az[..len]);
            for o in 0..lat.slots_per_node() {
                let delta = lat.offset_delta[o];
                let sf = o * stride + pad + i0;
                let sb = (sf as i64 - delta) as usize;
                let vi = pad + i0;
                let (vf, vbk) = ((vi as i64 + delta) as usize, (vi as i64 - delta) as usize);
                let fwd = ProductRow {
                    d: d.run(sf, len),
                    a: &a[sf..sf + len],
                    b: &b[sf..sf + len],
                    va: vp.run(vi, len),
                    vb: vp.run(vf, len),
                };
                let bwd = ProductRow {
                    d: d.run(sb, len),
                    a: &a[sb..sb + len],
                    b: &b[sb..sb + len],
                    va: vp.run(vbk, len),
                    vb: vp.run(vi, len),
                };
                product_gather(&fwd, &bwd, [&mut *ax, &mut *ay, &mut *az]);
            }
            for (k, y) in ys.iter_mut().enumerate() {
                let i = i0 + k;
                let mut acc = add(scale(v[i], mass[i]), [ax[k], ay[k], az[k]]);
                if let Some((grid, cells)) = cells {
                    let g = lat.grid_index(i as u32);
                    acc = add(acc, cell_apply(cells, &grid, g, sc.cell, |j| v[j]));
                }
                *y = acc;
            }
        });
        for &(s, blk) in blocks {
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
        // The start: the last two solutions extrapolated (the velocity change varies
        // smoothly from step to step; the previous one alone leaves a residual about 100
        // times larger once the motion is steady), on the free nodes.
        let free = &self.model.node_constraint;
        for ((x, p), &c) in im.x.iter_mut().zip(im.x_prev.iter_mut()).zip(free) {
            let (xi, pi) = (*x, *p);
            *p = xi;
            if c == 0 {
                *x = [
                    2.0 * xi[0] - pi[0],
                    2.0 * xi[1] - pi[1],
                    2.0 * xi[2] - pi[2],
                ];
            }
        }
        let mut ps = std::mem::take(&mut im.planes);
        self.cg_start(im, &mut ps, &mut ap);
        let mut sc = self.cg_begin(im, par);
        let mut iterations = 0u32;
        while sc.rr > sc.goal && iterations < cap {
            self.cg_matvec(&mut ps, &im.blocks, &im.p, &mut ap);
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
        im.planes = ps;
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
    fn cg_start(&self, im: &mut Implicit, ps: &mut PlaneSystem, ap: &mut [Vec3]) {
        let free = &self.model.node_constraint;
        self.cg_matvec(ps, &im.blocks, &im.x, ap);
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

/// One run of one plane of the product: coefficients and both ends' velocities.
struct ProductRow<'a> {
    d: [&'a [f64]; 3],
    a: &'a [f64],
    b: &'a [f64],
    va: [&'a [f64]; 3],
    vb: [&'a [f64]; 3],
}

/// Adds `K_s (v_a - v_b)` of the forward run minus that of the backward run to `acc`
/// (the AVX2 build where the processor has it: the same IEEE operations, so the same
/// bits).
fn product_gather(f: &ProductRow, b: &ProductRow, acc: [&mut [f64]; 3]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 is present (checked just above).
            return unsafe { product_gather_avx2(f, b, acc) };
        }
    }
    let [ax, ay, az] = acc;
    product_gather_body(f, b, ax, ay, az)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn product_gather_avx2(f: &ProductRow, b: &ProductRow, acc: [&mut [f64]; 3]) {
    let [ax, ay, az] = acc;
    product_gather_body(f, b, ax, ay, az)
}

/// The accumulators as separate arguments, so that the compiler knows they do not
/// overlap the rows (and vectorises the loop).
#[inline(always)]
fn product_gather_body(
    f: &ProductRow,
    b: &ProductRow,
    ax: &mut [f64],
    ay: &mut [f64],
    az: &mut [f64],
) {
    let n = ax.len();
    let (ay, az) = (&mut ay[..n], &mut az[..n]);
    let ([fdx, fdy, fdz], fa, fb) = (f.d.map(|p| &p[..n]), &f.a[..n], &f.b[..n]);
    let ([fax, fay, faz], [fbx, fby, fbz]) = (f.va.map(|p| &p[..n]), f.vb.map(|p| &p[..n]));
    let ([bdx, bdy, bdz], ba, bb) = (b.d.map(|p| &p[..n]), &b.a[..n], &b.b[..n]);
    let ([wax, way, waz], [wbx, wby, wbz]) = (b.va.map(|p| &p[..n]), b.vb.map(|p| &p[..n]));
    for j in 0..n {
        let (ex, ey, ez) = (fax[j] - fbx[j], fay[j] - fby[j], faz[j] - fbz[j]);
        let s = fa[j] * (fdx[j] * ex + fdy[j] * ey + fdz[j] * ez);
        let (px, py, pz) = (
            fdx[j] * s + fb[j] * ex,
            fdy[j] * s + fb[j] * ey,
            fdz[j] * s + fb[j] * ez,
        );
        let (ex, ey, ez) = (wax[j] - wbx[j], way[j] - wby[j], waz[j] - wbz[j]);
        let s = ba[j] * (bdx[j] * ex + bdy[j] * ey + bdz[j] * ez);
        let (qx, qy, qz) = (
            bdx[j] * s + bb[j] * ex,
            bdy[j] * s + bb[j] * ey,
            bdz[j] * s + bb[j] * ez,
        );
        ax[j] += px - qx;
        ay[j] += py - qy;
        az[j] += pz - qz;
    }
}

/// Adds to `acc` each node's links of `planes`, `i0..i0 + len`: per offset the forward
/// link plus `backward` (-1: minus, the explicit kernels' gather of forces; 1: plus, for
/// a term both ends take) times the backward one.
pub(crate) fn gather_planes(
    lat: &Lattice,
    stride: usize,
    pad: usize,
    i0: usize,
    planes: &Planes3,
    backward: f64,
    acc: [&mut [f64]; 3],
) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 is present (checked just above).
            return unsafe { gather_planes_avx2(lat, stride, pad, i0, planes, backward, acc) };
        }
    }
    gather_planes_body(lat, stride, pad, i0, planes, backward, acc)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn gather_planes_avx2(
    lat: &Lattice,
    stride: usize,
    pad: usize,
    i0: usize,
    planes: &Planes3,
    backward: f64,
    acc: [&mut [f64]; 3],
) {
    gather_planes_body(lat, stride, pad, i0, planes, backward, acc)
}

#[inline(always)]
fn gather_planes_body(
    lat: &Lattice,
    stride: usize,
    pad: usize,
    i0: usize,
    planes: &Planes3,
    backward: f64,
    acc: [&mut [f64]; 3],
) {
    let [ax, ay, az] = acc;
    let n = ax.len();
    let (ay, az) = (&mut ay[..n], &mut az[..n]);
    for o in 0..lat.slots_per_node() {
        let fw = o * stride + pad + i0;
        let bw = (fw as i64 - lat.offset_delta[o]) as usize;
        let [fx, fy, fz] = planes.run(fw, n);
        let [bx, by, bz] = planes.run(bw, n);
        for j in 0..n {
            ax[j] += fx[j] + backward * bx[j];
            ay[j] += fy[j] + backward * by[j];
            az[j] += fz[j] + backward * bz[j];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::implicit_common::link_apply;
    use super::*;
    use crate::stepper::Stepper;

    /// The plane product equals the GPU's per-end form (`link_apply` from both ends of
    /// every link, per node) on a deformed, moving lattice, and is symmetric.
    #[test]
    fn plane_product_matches_the_per_end_form_and_is_symmetric() {
        let mut scene = crate::Scene::default_scene();
        scene.simulation.integrator = crate::model::IntegratorKind::Implicit;
        scene.simulation.dt = 1e-3;
        let mut st = CpuStepper::new(crate::Model::from_scene(&scene).unwrap());
        st.advance(400).unwrap();
        let mut im = st.implicit.take().unwrap();
        st.implicit_links(&mut im);
        let m = &st.model;
        let lat = &m.lattice;
        let (n, f) = (lat.node_count(), lat.slots_per_node());
        let sc = SysCoeffs::of(m);
        let mut rng = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let v: Vec<Vec3> = (0..n).map(|_| [next(), next(), next()]).collect();
        let w: Vec<Vec3> = (0..n).map(|_| [next(), next(), next()]).collect();
        let mut ps = std::mem::take(&mut im.planes);
        let (mut av, mut aw) = (vec![[0.0; 3]; n], vec![[0.0; 3]; n]);
        st.cg_matvec(&mut ps, &[], &v, &mut av);
        st.cg_matvec(&mut ps, &[], &w, &mut aw);
        let (stride, pad) = (ps.stride, ps.pad);
        let mut worst = 0.0f64;
        let mut scale_max = 0.0f64;
        for i in 0..n {
            let mut acc = scale(v[i], st.mass_kg[i]);
            let mask = lat.node_mask[i];
            for o in 0..f {
                let mut link = |a: usize, other: usize| {
                    let s = o * stride + pad + a;
                    let d = ps.d.get(s);
                    let kg = ps.b[s] / sc.h2;
                    let jac = [d[0], d[1], d[2], kg];
                    acc = add(acc, link_apply(jac, sub(v[i], v[other]), sc, ps.weight[s]));
                };
                let delta = lat.offset_delta[o];
                if mask & (1 << o) != 0 {
                    link(i, (i as i64 + delta) as usize);
                }
                if mask & (1 << (f + o)) != 0 {
                    let b = (i as i64 - delta) as usize;
                    link(b, b);
                }
            }
            for e in 0..3 {
                worst = worst.max((acc[e] - av[i][e]).abs());
                scale_max = scale_max.max(acc[e].abs());
            }
        }
        assert!(
            worst <= 1e-13 * scale_max,
            "differ by {worst:e} of {scale_max:e}"
        );
        let vaw: f64 = (0..n).map(|i| dot(v[i], aw[i])).sum();
        let wav: f64 = (0..n).map(|i| dot(w[i], av[i])).sum();
        assert!(
            (vaw - wav).abs() <= 1e-12 * vaw.abs().max(wav.abs()),
            "{vaw} vs {wav}"
        );
    }
}
