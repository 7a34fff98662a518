//! CPU twin of `shaders/links.wgsl`: per link slot, the length rate, the exact update
//! of the Voigt extension (equation 3) and the tension, times the link's cell weight
//! (`share` of end `a`'s boundary bits, see [`crate::model::weights`]), as the force on
//! end `a` (`link_update` in `common.wgsl`, inlined in `link_row` so that it
//! vectorises).

use rayon::prelude::*;

use crate::cpu::{CHUNK, CpuStepper, PAR_MIN, Planes3, Vec3};
use crate::model::weights::share;
use crate::model::{LinkCoeffs, Model};

impl CpuStepper {
    /// Kernel 1 over every link plane; `advance` first brings the stored Voigt extensions
    /// from the previous step to the current one (see [`link_row`]).
    ///
    /// Plane `o` is processed as one contiguous run over every node `a` whose `a + delta`
    /// is a node index (long runs vectorise); the few slots in it that are not links
    /// (wrapping around a row or layer) are zeroed afterwards.
    pub(crate) fn links(&mut self, advance: bool) {
        let lat = &self.model.lattice;
        let f = lat.slots_per_node();
        if f == 0 {
            return;
        }
        let n = lat.node_count();
        let ctx = LinkCtx {
            model: &self.model,
            disp: &self.disp,
            vel: &self.vel,
        };
        let (stride, pad) = (self.stride, self.pad);
        // Work items: (offset, first node, the item's slices of the ext and force planes).
        let mut items = Vec::new();
        let planes = self
            .ext
            .chunks_mut(stride)
            .zip(self.force.x.chunks_mut(stride))
            .zip(self.force.y.chunks_mut(stride))
            .zip(self.force.z.chunks_mut(stride));
        for (o, (((e, fx), fy), fz)) in planes.enumerate() {
            let (lo, hi) = run_range(n, lat.offset_delta[o]);
            let r = pad + lo..pad + hi;
            let body = e[r.clone()]
                .chunks_mut(CHUNK)
                .zip(fx[r.clone()].chunks_mut(CHUNK))
                .zip(fy[r.clone()].chunks_mut(CHUNK))
                .zip(fz[r].chunks_mut(CHUNK));
            for (k, (((e, fx), fy), fz)) in body.enumerate() {
                items.push((o, lo + k * CHUNK, LinkOut { ext: e, fx, fy, fz }));
            }
        }
        let not_links = &self.not_links;
        // The implicit integrator's system has its own predicted link forces
        // (`implicit_links`): there these are read only for the constraints' reactions
        // (`sample_nodes`), so not stored without constraints.
        let forces = self.implicit.is_none() || !self.model.constraints.is_empty();
        let run = |(o, a0, out): (usize, usize, LinkOut)| {
            let len = out.ext.len();
            ctx.run(
                o,
                a0,
                [advance, forces],
                LinkOut {
                    ext: &mut *out.ext,
                    fx: &mut *out.fx,
                    fy: &mut *out.fy,
                    fz: &mut *out.fz,
                },
            );
            // Zero the slots of this item that are not links, while they are in cache.
            let list = &not_links[o];
            let first = list.partition_point(|&a| (a as usize) < a0);
            for &a in list[first..]
                .iter()
                .take_while(|&&a| (a as usize) < a0 + len)
            {
                let j = a as usize - a0;
                out.ext[j] = 0.0;
                if forces {
                    out.fx[j] = 0.0;
                    out.fy[j] = 0.0;
                    out.fz[j] = 0.0;
                }
            }
        };
        if n * f < PAR_MIN {
            items.into_iter().for_each(run);
        } else {
            items.into_par_iter().for_each(run);
        }
    }
}

/// What the link kernel reads.
struct LinkCtx<'a> {
    model: &'a Model,
    disp: &'a Planes3,
    vel: &'a Planes3,
}

/// One row's slice of one link plane.
struct LinkOut<'a> {
    ext: &'a mut [f64],
    fx: &'a mut [f64],
    fy: &'a mut [f64],
    fz: &'a mut [f64],
}

impl LinkCtx<'_> {
    /// Kernel 1 on the slots `(a0 .. a0 + out.len(), o)`; `[advance, forces]`: whether
    /// the extensions are advanced and the forces stored.
    fn run(&self, o: usize, a0: usize, flags: [bool; 2], out: LinkOut) {
        let args = row_args(self.model, self.disp, self.vel, o, a0, out.ext.len());
        link_row_dispatch(&args, out, flags);
    }
}

/// The inputs of the links `(a0 .. a0 + len, o)`: the coefficients, offset `o`'s rest
/// vector and cell-weight bits, the ends' masks, displacements `disp` (m) and velocities
/// `vel` (m/s).
#[inline(always)]
pub(crate) fn row_args<'a>(
    model: &'a Model,
    disp: &'a Planes3,
    vel: &'a Planes3,
    o: usize,
    a0: usize,
    len: usize,
) -> RowArgs<'a> {
    let lat = &model.lattice;
    let b0 = (a0 as i64 + lat.offset_delta[o]) as usize;
    RowArgs {
        c: model.coeffs,
        r: lat.offset_rest_vec_m[o],
        eps: 1e-12 * lat.offset_rest_len_m[o],
        bits: model.offset_share_bits[o],
        mask: &lat.node_mask[a0..a0 + len],
        ua: disp.run(a0, len),
        ub: disp.run(b0, len),
        va: vel.run(a0, len),
        vb: vel.run(b0, len),
    }
}

/// The nodes `a` with `0 <= a + delta < n`: `lo..hi`.
pub(crate) fn run_range(n: usize, delta: i64) -> (usize, usize) {
    let lo = (-delta).max(0) as usize;
    let hi = (n as i64 - delta.max(0)).max(lo as i64) as usize;
    (lo.min(hi), hi)
}

/// Inputs of one contiguous run of links along one offset.
pub(crate) struct RowArgs<'a> {
    pub(crate) c: LinkCoeffs,
    pub(crate) r: Vec3,
    pub(crate) eps: f64,
    /// The boundary bits that halve this offset's links.
    pub(crate) bits: u32,
    /// Node masks of the ends `a`.
    pub(crate) mask: &'a [u32],
    pub(crate) ua: [&'a [f64]; 3],
    pub(crate) ub: [&'a [f64]; 3],
    pub(crate) va: [&'a [f64]; 3],
    pub(crate) vb: [&'a [f64]; 3],
}

/// Runs [`link_row`] with AVX2 where the processor has it (the arithmetic is the same
/// IEEE operations either way, so results do not depend on it); `[advance, forces]` as
/// its parameters.
fn link_row_dispatch(a: &RowArgs, out: LinkOut, flags: [bool; 2]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the processor supports AVX2, checked just above.
            unsafe {
                match flags {
                    [true, true] => link_row_avx2::<true, true>(a, out),
                    [true, false] => link_row_avx2::<true, false>(a, out),
                    [false, true] => link_row_avx2::<false, true>(a, out),
                    [false, false] => link_row_avx2::<false, false>(a, out),
                }
            }
            return;
        }
    }
    match flags {
        [true, true] => link_row::<true, true>(a, out),
        [true, false] => link_row::<true, false>(a, out),
        [false, true] => link_row::<false, true>(a, out),
        [false, false] => link_row::<false, false>(a, out),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn link_row_avx2<const ADVANCE: bool, const FORCES: bool>(a: &RowArgs, out: LinkOut) {
    link_row::<ADVANCE, FORCES>(a, out)
}

/// Kernel 1 for a contiguous run: the link from `a` to `b`, its rest vector plus the
/// displacement difference, the length rate along it, the tension (equation 2 with
/// equation 3 eliminated) times the link's cell weight as a force on end `a`, and the
/// exact Voigt update (which the weight does not change: it scales `K`, `C1` and `C2`
/// alike, so the rate `K / (C1 + C2)` stays). A link
/// collapsed to (almost) zero length has no direction and carries no force. Without
/// `FORCES` only the extensions are updated.
#[inline(always)]
fn link_row<const ADVANCE: bool, const FORCES: bool>(a: &RowArgs, out: LinkOut) {
    let n = out.ext.len();
    let (c, r, eps, bits) = (a.c, a.r, a.eps, a.bits);
    let mask = &a.mask[..n];
    let (uax, uay, uaz) = (&a.ua[0][..n], &a.ua[1][..n], &a.ua[2][..n]);
    let (ubx, uby, ubz) = (&a.ub[0][..n], &a.ub[1][..n], &a.ub[2][..n]);
    let (vax, vay, vaz) = (&a.va[0][..n], &a.va[1][..n], &a.va[2][..n]);
    let (vbx, vby, vbz) = (&a.vb[0][..n], &a.vb[1][..n], &a.vb[2][..n]);
    let (ext, fx, fy, fz) = (
        &mut out.ext[..n],
        &mut out.fx[..n],
        &mut out.fy[..n],
        &mut out.fz[..n],
    );
    for j in 0..n {
        let (x, ldot, inv, d) = link_state::<ADVANCE>(
            &c,
            r,
            eps,
            [[uax[j], uay[j], uaz[j]], [ubx[j], uby[j], ubz[j]]],
            [[vax[j], vay[j], vaz[j]], [vbx[j], vby[j], vbz[j]]],
            ext[j],
        );
        if ADVANCE {
            ext[j] = x;
        }
        if FORCES {
            let [gx, gy, gz] = link_force(&c, ldot, x, share(mask[j], bits), inv, d);
            fx[j] = gx;
            fy[j] = gy;
            fz[j] = gz;
        }
    }
}

/// One link's kinematics and Voigt extension: from its rest vector `r` (m), its ends'
/// displacements `u = [u_a, u_b]` (m) and velocities `v = [v_a, v_b]` (m/s) and its
/// stored extension `ext` (m), the vector `d = r + u_b - u_a` (m), `1 / |d|` (1/m; 0 for
/// a link shorter than `eps`, m: collapsed, no direction), the length rate `ldot` (m/s)
/// along it and the extension `x` (m): with `ADVANCE` brought over the last step by the
/// exact update (equation 3) with the rate that actually happened (the velocities that
/// moved the nodes to their current positions), so that it tracks the geometry; else
/// `ext`. Returns `(x, ldot, inv, d)`. [`link_row`] and the one-pass step
/// (`links_nodes.rs`) both evaluate links through it: the same bits.
#[inline(always)]
pub(crate) fn link_state<const ADVANCE: bool>(
    c: &LinkCoeffs,
    r: Vec3,
    eps: f64,
    u: [Vec3; 2],
    v: [Vec3; 2],
    ext: f64,
) -> (f64, f64, f64, Vec3) {
    let [ua, ub] = u;
    let [va, vb] = v;
    let dx = r[0] + (ub[0] - ua[0]);
    let dy = r[1] + (ub[1] - ua[1]);
    let dz = r[2] + (ub[2] - ua[2]);
    let len = (dx * dx + dy * dy + dz * dz).sqrt();
    // 1 / len, or 0 for a collapsed link (a select: it vectorises).
    let inv = if len > eps { 1.0 / len } else { 0.0 };
    let ldot = ((vb[0] - va[0]) * dx + (vb[1] - va[1]) * dy + (vb[2] - va[2]) * dz) * inv;
    let x = if ADVANCE {
        ext - c.x_loss * ext + c.x_rate * ldot
    } else {
        ext
    };
    (x, ldot, inv, [dx, dy, dz])
}

/// A link's force on its end `a` (N): the tension (equation 2 with equation 3
/// eliminated) from the length rate `ldot` (m/s) and extension `x` (m), times its cell
/// weight `w`, along `d` (m) scaled by `inv = 1 / |d|` (1/m).
#[inline(always)]
pub(crate) fn link_force(c: &LinkCoeffs, ldot: f64, x: f64, w: f64, inv: f64, d: Vec3) -> Vec3 {
    let tension = (c.t_rate * ldot + c.t_ext * x) * w;
    let t = tension * inv;
    [t * d[0], t * d[1], t * d[2]]
}
