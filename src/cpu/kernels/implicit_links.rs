//! CPU twin of `shaders/implicit_links.wgsl`: per link slot its direction, geometric
//! stiffness and the tension predicted for the step's end, here on the slot planes (plane
//! `o`, node `a` at `o * stride + pad + a`) in contiguous runs, as the explicit link
//! kernel runs, so that it vectorises. It writes the system's link coefficients
//! (`PlaneSystem`: the product's `K_s = a g g^T + b I`, `g` the link vector) and each
//! link's predicted force on its end `a`; `implicit_rhs` gathers the force and the
//! diagonal of `K_s` (its share of both ends' diagonals, computed there from the
//! coefficients: one set of planes fewer to write and read) per node, the product gathers
//! `K_s (v_a - v_b)`.

use rayon::prelude::*;

use super::cg_planes::{Lane, PlaneSystem};
use super::implicit_common::{Implicit, SysCoeffs};
use super::links::run_range;
use crate::cpu::simd::avx2_dispatch;
use crate::cpu::{CHUNK, CpuStepper, PAR_MIN, Vec3};
use crate::model::LinkCoeffs;

/// One run's slices of the planes `implicit_links` writes.
struct LinkPlanesOut<'a> {
    /// The Voigt extensions, m: read, and with `advance` brought up to date first.
    ext: &'a mut [f64],
    /// The system's `a` and `b`: f64, or with an f32 solve f32 (what its product and
    /// diagonal read).
    ab: Coefficients<'a>,
    rhs: [&'a mut [f64]; 3],
}

/// One run's slices of `a` and `b` in the solve's precision.
enum Coefficients<'a> {
    F64([&'a mut [f64]; 2]),
    F32([&'a mut [f32]; 2]),
}

impl Coefficients<'_> {
    fn len(&self) -> usize {
        match self {
            Coefficients::F64([a, _]) => a.len(),
            Coefficients::F32([a, _]) => a.len(),
        }
    }
}

/// What one run reads.
struct LinkPlanesIn<'a> {
    c: LinkCoeffs,
    sc: SysCoeffs,
    h: f64,
    r: Vec3,
    eps: f64,
    /// The links' cell weights (0: no link).
    w: &'a [f64],
    /// Whether the Voigt extensions are advanced over the last step here.
    advance: bool,
    ua: [&'a [f64]; 3],
    ub: [&'a [f64]; 3],
    va: [&'a [f64]; 3],
    vb: [&'a [f64]; 3],
}

impl CpuStepper {
    /// `implicit_links.wgsl`, on the slot planes (module docs). With `advance`, it first
    /// brings the Voigt extensions `ext` (the stepper's, taken out) from the previous step
    /// to the current one, the explicit link pass's exact update (`links(true)`; the GPU
    /// runs `links.wgsl` for it): from the same direction and velocities, so one square
    /// root and one read of the extensions per link instead of two passes' worth.
    pub(crate) fn implicit_links(&self, im: &mut Implicit, ext: &mut [f64], advance: bool) {
        let lat = &self.model.lattice;
        let f = lat.slots_per_node();
        let n = lat.node_count();
        if f == 0 {
            return;
        }
        let sc = SysCoeffs::of(&self.model);
        let (stride, pad) = (self.stride, self.pad);
        let ps = &mut im.planes;
        // The step's displacements on padded planes, for the product (which computes each
        // link's direction from them and `inv`).
        let nd = self.disp.x.len();
        ps.u.x[pad..pad + nd].copy_from_slice(&self.disp.x);
        ps.u.y[pad..pad + nd].copy_from_slice(&self.disp.y);
        ps.u.z[pad..pad + nd].copy_from_slice(&self.disp.z);
        let PlaneSystem {
            a,
            b,
            rhs,
            weight,
            low,
            ..
        } = ps;
        let weight = &*weight;
        if let Some(lo) = low.as_mut() {
            for (c, d) in [&self.disp.x, &self.disp.y, &self.disp.z]
                .into_iter()
                .enumerate()
            {
                super::cg_planes::narrow_run(d, &mut lo.u[c][pad..pad + nd]);
            }
        }
        let mut items: Vec<(usize, usize, LinkPlanesOut)> = Vec::new();
        let deltas = &lat.offset_delta;
        // The f64 planes' pieces (the f32 ones through `run_chunks` itself: a closure is not
        // generic).
        let chunks = |p| run_chunks(p, n, stride, pad, deltas);
        let mut heads = Vec::new();
        for o in 0..f {
            let (lo, hi) = run_range(n, lat.offset_delta[o]);
            for a0 in (lo..hi).step_by(CHUNK) {
                heads.push((o, a0));
            }
        }
        let ab: Vec<Coefficients> = match low {
            Some(lo) => run_chunks(&mut lo.a[..], n, stride, pad, deltas)
                .into_iter()
                .zip(run_chunks(&mut lo.b[..], n, stride, pad, deltas))
                .map(|(a, b)| Coefficients::F32([a, b]))
                .collect(),
            None => chunks(&mut a[..])
                .into_iter()
                .zip(chunks(&mut b[..]))
                .map(|(a, b)| Coefficients::F64([a, b]))
                .collect(),
        };
        let mut ab = ab.into_iter();
        let mut rx = chunks(&mut rhs.x[..]).into_iter();
        let mut ry = chunks(&mut rhs.y[..]).into_iter();
        let mut rz = chunks(&mut rhs.z[..]).into_iter();
        let mut pe = chunks(ext).into_iter();
        for (o, a0) in heads {
            items.push((
                o,
                a0,
                LinkPlanesOut {
                    ext: pe.next().expect("run"),
                    ab: ab.next().expect("run"),
                    rhs: [
                        rx.next().expect("run"),
                        ry.next().expect("run"),
                        rz.next().expect("run"),
                    ],
                },
            ));
        }
        let (disp, vel) = (&self.disp, &self.vel);
        let c = self.model.coeffs;
        let h = self.model.h_s;
        let run = |(o, a0, out): (usize, usize, LinkPlanesOut)| {
            let len = out.ab.len();
            let s = o * stride + pad + a0;
            let b0 = (a0 as i64 + lat.offset_delta[o]) as usize;
            let args = LinkPlanesIn {
                c,
                sc,
                h,
                r: lat.offset_rest_vec_m[o],
                eps: 1e-12 * lat.offset_rest_len_m[o],
                w: &weight[s..s + len],
                advance,
                ua: disp.run(a0, len),
                ub: disp.run(b0, len),
                va: vel.run(a0, len),
                vb: vel.run(b0, len),
            };
            crate::cpu::with_scratch(4 * CHUNK, |t| link_planes_row(&args, out, t));
        };
        if n * f >= PAR_MIN {
            items.into_par_iter().for_each(run);
        } else {
            items.into_iter().for_each(run);
        }
    }
}

/// Plane by plane, the `CHUNK`-long pieces of each plane's run of links (plane `o`'s
/// nodes `a` with `a + delta_o` a node), in order.
fn run_chunks<'a, T>(
    p: &'a mut [T],
    n: usize,
    stride: usize,
    pad: usize,
    deltas: &[i64],
) -> Vec<&'a mut [T]> {
    let mut out = Vec::new();
    for (o, plane) in p.chunks_mut(stride).enumerate() {
        let (lo, hi) = run_range(n, deltas[o]);
        out.extend(plane[pad + lo..pad + hi].chunks_mut(CHUNK));
    }
    out
}

avx2_dispatch! {
    /// One run of [`CpuStepper::implicit_links`] ([`link_planes_row_body`]), `t` the
    /// thread's scratch (`4 * CHUNK` elements).
    fn link_planes_row(r: &LinkPlanesIn, out: LinkPlanesOut, t: &mut [f64]) {
        link_planes_row_body(r, out, t)
    }
}

/// Per slot: the direction `d` from `a` to `b`, the predicted tension `T = w (c r + t_ext
/// x_keep x)` (`r` the length rate, `x` the Voigt extension, `w` the cell weight), the
/// geometric stiffness `k_g = max(T, 0) / len`; the force on `a`, `T d + h k_g (the
/// relative velocity across d)`; the system's `a = (h c w - h^2 k_g) / len^2` and `b = h^2
/// k_g` (the diagonal and the product use them with the link vector, recomputed). A
/// slot without a link (weight 0) or of zero length gets zeros.
#[inline(always)]
fn link_planes_row_body(r: &LinkPlanesIn, out: LinkPlanesOut, t: &mut [f64]) {
    let LinkPlanesOut { ext, ab, rhs } = out;
    let [rx, ry, rz] = rhs;
    let n = ab.len();
    // The directions and `1 / len`, for the tensions, in the scratch (not zeroed arrays
    // on the stack: `directions` writes every element it reads back).
    let (dx, rest) = t.split_at_mut(CHUNK);
    let (dy, rest) = rest.split_at_mut(CHUNK);
    let (dz, inv) = rest.split_at_mut(CHUNK);
    // Two loops of few streams each, on slices passed as arguments (so the compiler
    // knows they do not overlap): each vectorises.
    directions(
        r.r,
        r.eps,
        &r.w[..n],
        [r.ua, r.ub],
        &mut dx[..n],
        &mut dy[..n],
        &mut dz[..n],
        &mut inv[..n],
    );
    let damping = r.c.implicit_damping_n_s_per_m();
    let keep = r.c.t_ext * (1.0 - r.c.x_loss);
    let k = [damping, keep, r.sc.hc, r.sc.h2, r.h];
    let v = [r.va, r.vb];
    let d = [&dx[..n], &dy[..n], &dz[..n], &inv[..n]];
    let (w, ext) = (&r.w[..n], &mut ext[..n]);
    let f = [&mut rx[..n], &mut ry[..n], &mut rz[..n]];
    match (ab, r.advance) {
        (Coefficients::F64(ab), true) => tensions::<true, f64>(k, r.c, w, ext, v, d, ab, f),
        (Coefficients::F64(ab), false) => tensions::<false, f64>(k, r.c, w, ext, v, d, ab, f),
        (Coefficients::F32(ab), true) => tensions::<true, f32>(k, r.c, w, ext, v, d, ab, f),
        (Coefficients::F32(ab), false) => tensions::<false, f32>(k, r.c, w, ext, v, d, ab, f),
    }
}

/// The unit directions `d` from `a` to `b` (rest vector `r` plus the displacements'
/// difference), and `1 / len` in `inv`; zero for a slot without a link (`w` 0) or
/// collapsed to under `eps` (m).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn directions(
    r: Vec3,
    eps: f64,
    w: &[f64],
    [ua, ub]: [[&[f64]; 3]; 2],
    dx: &mut [f64],
    dy: &mut [f64],
    dz: &mut [f64],
    inv: &mut [f64],
) {
    let n = w.len();
    let (uax, uay, uaz) = (&ua[0][..n], &ua[1][..n], &ua[2][..n]);
    let (ubx, uby, ubz) = (&ub[0][..n], &ub[1][..n], &ub[2][..n]);
    let (dx, dy, dz, inv) = (&mut dx[..n], &mut dy[..n], &mut dz[..n], &mut inv[..n]);
    for j in 0..n {
        let ex = r[0] + ubx[j] - uax[j];
        let ey = r[1] + uby[j] - uay[j];
        let ez = r[2] + ubz[j] - uaz[j];
        let len = (ex * ex + ey * ey + ez * ez).sqrt();
        // 1 for a live link, 0 else: selects, not branches, so that the loop vectorises.
        let live = ((w[j] != 0.0) & (len > eps)) as u8 as f64;
        let i = live / len.max(eps);
        (dx[j], dy[j], dz[j]) = (ex * i, ey * i, ez * i);
        inv[j] = i;
    }
}

/// From the directions and `1 / len` (`inv`): with `ADVANCE` first the Voigt extension's
/// exact update over the last step (`x - x_loss x + x_rate r`, `r` the length rate; the
/// explicit link kernel's, the rate here from the unit direction), then the predicted
/// tension `T = w (c r + t_ext x_keep x)`, the geometric stiffness `k_g = max(T, 0) /
/// len`, the force on `a` (`T d + h k_g` times the relative velocity across `d`), and the
/// system's `a = (h c w - h^2 k_g) / len^2`, `b = h^2 k_g`. `k = [c, t_ext x_keep, h c,
/// h^2, h]`;
/// `ab = [a, b]` (rounded to `A`), `f` the force's components.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn tensions<const ADVANCE: bool, A: Lane>(
    k: [f64; 5],
    c: LinkCoeffs,
    w: &[f64],
    ext: &mut [f64],
    [va, vb]: [[&[f64]; 3]; 2],
    [dx, dy, dz, inv]: [&[f64]; 4],
    [a, b]: [&mut [A]; 2],
    [rx, ry, rz]: [&mut [f64]; 3],
) {
    let [damping, keep, hc, h2, h] = k;
    let n = w.len();
    let (vax, vay, vaz) = (&va[0][..n], &va[1][..n], &va[2][..n]);
    let (vbx, vby, vbz) = (&vb[0][..n], &vb[1][..n], &vb[2][..n]);
    let (dx, dy, dz, ext, inv) = (&dx[..n], &dy[..n], &dz[..n], &mut ext[..n], &inv[..n]);
    let (a, b, rx, ry, rz) = (
        &mut a[..n],
        &mut b[..n],
        &mut rx[..n],
        &mut ry[..n],
        &mut rz[..n],
    );
    for j in 0..n {
        let (ux, uy, uz) = (dx[j], dy[j], dz[j]);
        let live = (inv[j] != 0.0) as u8 as f64;
        let (wx, wy, wz) = (vbx[j] - vax[j], vby[j] - vay[j], vbz[j] - vaz[j]);
        let ldot = wx * ux + wy * uy + wz * uz;
        let x = if ADVANCE {
            // A slot without a link keeps its zero.
            let x = ext[j] - c.x_loss * ext[j] + c.x_rate * ldot;
            let x = if w[j] != 0.0 { x } else { 0.0 };
            ext[j] = x;
            x
        } else {
            ext[j]
        };
        let tension = (damping * ldot + keep * x) * w[j] * live;
        let kg = ((tension > 0.0) as u8 as f64) * tension * inv[j];
        let (cx, cy, cz) = (wx - ux * ldot, wy - uy * ldot, wz - uz * ldot);
        rx[j] = ux * tension + cx * (h * kg);
        ry[j] = uy * tension + cy * (h * kg);
        rz[j] = uz * tension + cz * (h * kg);
        a[j] = A::narrow((hc * w[j] * live - h2 * kg) * (inv[j] * inv[j]));
        b[j] = A::narrow(h2 * kg);
    }
}

#[cfg(test)]
mod tests {
    use crate::Stepper;
    use crate::cpu::CpuStepper;

    /// The extensions advanced inside the implicit link pass are the explicit link
    /// kernel's (`links(true)`), and the system built from them the same, to rounding
    /// (the length rate comes from the unit direction there, from the link vector in the
    /// link kernel), on the default scene pressed and moving (implicit, 1 ms).
    #[test]
    fn advancing_in_the_implicit_pass_is_the_link_kernels_update() {
        let mut scene = crate::Scene::default_scene();
        scene.simulation.integrator = crate::model::IntegratorKind::Implicit;
        scene.simulation.dt = 1e-3;
        let mut st = CpuStepper::new(crate::Model::from_scene(&scene).unwrap());
        st.advance(500).unwrap();
        let mut im = st.implicit.take().unwrap();
        // Fused: from the stored (previous step's) extensions.
        let mut fused = st.ext.clone();
        st.implicit_links(&mut im, &mut fused, true);
        let planes = |im: &super::Implicit| {
            let p = &im.planes;
            [
                p.a.clone(),
                p.b.clone(),
                p.rhs.x.clone(),
                p.rhs.y.clone(),
                p.rhs.z.clone(),
            ]
        };
        let fused_planes = planes(&im);
        // Separate: the link kernel's update, then the pass on current extensions.
        st.links(true);
        let mut separate = st.ext.clone();
        st.implicit_links(&mut im, &mut separate, false);
        let separate_planes = planes(&im);
        let scale = separate.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        assert!(scale > 1e-6, "the links must be stretched: {scale}");
        for (a, b) in fused.iter().zip(&separate) {
            assert!((a - b).abs() <= 1e-13 * scale, "extension {a} against {b}");
        }
        for (p, q) in fused_planes.iter().zip(&separate_planes) {
            let s = q.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            assert!(s > 0.0);
            for (a, b) in p.iter().zip(q) {
                assert!((a - b).abs() <= 1e-12 * s, "{a} against {b}");
            }
        }
    }
}
