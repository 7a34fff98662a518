//! The CPU's implicit system on the slot planes: the link coefficients `implicit_links`
//! writes ([`PlaneSystem`]), the product's link part per piece of nodes
//! ([`product_piece`], which `cg_matvec` in `cg.rs` runs in parallel) and the gathers
//! `implicit_rhs` uses ([`gather_forces`], [`gather_diagonal`]).

use crate::cpu::simd::avx2_dispatch;
use crate::cpu::{CHUNK, Planes3, Vec3};
use crate::model::Lattice;

/// The implicit system's link part on the slot planes (plane `o`, node `a` at
/// `o * stride + pad + a`, the stepper's layout): per link `K_s = a g g^T + b I`, `g` its
/// link vector (from `a` to `b`), `a = (h c w - h^2 k_g) / len^2` (kg/m^2, `w` its cell
/// weight, `k_g` its geometric stiffness) and `b = h^2 k_g` (kg); zero where a slot has no
/// link. With it the product computes each link's `K_s (v_a - v_b)` once per piece of
/// nodes and gathers it per node, forward minus backward in offset order (deterministic),
/// over contiguous runs of the planes that vectorise, as the explicit kernels gather
/// ([`product_piece`]); the GPU's `cg_matvec.wgsl` computes each link from both ends, one
/// thread per node, with the unit direction.
#[derive(Debug, Clone, Default)]
pub(crate) struct PlaneSystem {
    pub(crate) stride: usize,
    pub(crate) pad: usize,
    /// Per slot: the link's cell weight, 0 where the slot has no link (fixed).
    pub(crate) weight: Vec<f64>,
    /// Per slot: `a` (kg/m^2; 0 where there is no link or it collapsed) and `b` (kg) of
    /// `K_s`. The link vector `g` is not stored: it is `r_o + u_b - u_a` from the
    /// displacements `u` ([`link_vector`]), cheaper to recompute than to read; with `1 /
    /// len^2` folded into `a`, no length either.
    pub(crate) a: Vec<f64>,
    pub(crate) b: Vec<f64>,
    /// Per slot: the link's predicted force on end `a`, N.
    pub(crate) rhs: Planes3,
    /// The step's displacements on padded planes (m; `implicit_links` loads them).
    pub(crate) u: Planes3,
    /// The product's input on padded planes, m/s.
    pub(crate) v: Planes3,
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
            a: vec![0.0; f * stride],
            b: vec![0.0; f * stride],
            rhs: planes(),
            u: Planes3::zeros(stride),
            v: Planes3::zeros(stride),
        }
    }
}

/// What [`product_piece`] reads.
pub(crate) struct PieceInput<'a> {
    /// Per offset, the node index difference to the forward neighbour and the rest
    /// vector to it (m).
    pub(crate) deltas: &'a [i64],
    pub(crate) rest: &'a [Vec3],
    /// The coefficients, and the product's input on its padded planes (`load_planes`).
    pub(crate) system: &'a PlaneSystem,
    /// Per node: mass (kg) and the product's input (m/s).
    pub(crate) mass: &'a [f64],
    pub(crate) v: &'a [Vec3],
}

/// Copies `v` (m/s) onto the padded planes `vp`, from element `pad` on.
pub(crate) fn load_planes(v: &[Vec3], vp: &mut Planes3, pad: usize) {
    load_planes_run(
        v,
        &mut vp.x[pad..pad + v.len()],
        &mut vp.y[pad..pad + v.len()],
        &mut vp.z[pad..pad + v.len()],
    )
}

avx2_dispatch! {
    fn load_planes_run(v: &[Vec3], x: &mut [f64], y: &mut [f64], z: &mut [f64]) {
        let n = v.len();
        let (x, y, z) = (&mut x[..n], &mut y[..n], &mut z[..n]);
        for j in 0..n {
            x[j] = v[j][0];
            y[j] = v[j][1];
            z[j] = v[j][2];
        }
    }
}

/// The most nodes in one piece of the product: twice the other passes' `CHUNK`, since
/// its halo (the links the neighbouring piece computes too) is about the largest offset's
/// reach per offset (253 nodes at 20 x 10 x 14).
pub(crate) const PRODUCT_CHUNK: usize = 2 * CHUNK;

/// Elements of the product's per-thread buffer: per component two runs of a piece.
pub(crate) const SCRATCH: usize = 6 * PRODUCT_CHUNK;

/// The run(s) of links a piece of nodes `i0 .. i0 + len` needs along an offset of index
/// difference `delta`, as `(first link, length)` (the second of length 0 where one run
/// covers both), and where the piece's forward and backward links start in the buffer the
/// runs are evaluated into, one after the other: `(runs, f0, b0)`. One run from the lower
/// of `i0` and `i0 - delta` over `len + |delta|` links where `|delta| < len` (a halo the
/// neighbouring piece evaluates too), else the forward and the backward run apart.
#[inline(always)]
pub(crate) fn halo_runs(i0: usize, len: usize, delta: i64) -> ([(i64, usize); 2], usize, usize) {
    let (fw, bw) = (i0 as i64, i0 as i64 - delta);
    let reach = delta.unsigned_abs() as usize;
    if reach >= len {
        ([(fw, len), (bw, len)], 0, len)
    } else {
        let lo = fw.min(bw);
        (
            [(lo, len + reach), (lo, 0)],
            (fw - lo) as usize,
            (bw - lo) as usize,
        )
    }
}

avx2_dispatch! {
    /// The product's mass and link part on the nodes `i0 .. i0 + ys.len()` (at most
    /// `PRODUCT_CHUNK`): `ys = m v + sum over the node's links` of, per offset, the forward link's
    /// `K_s (v_i - v_{i+delta})` minus the backward link's `K_s (v_{i-delta} - v_i)`.
    /// Each link's product is the same expression wherever it is computed (the same bits
    /// as computing it from both ends): per offset it is computed once over the run that
    /// covers both the piece's forward and backward links (a halo of `|delta|` links that
    /// the neighbouring piece computes too), into `t` (`SCRATCH` elements), then gathered
    /// forward minus backward in offset order (deterministic).
    pub(crate) fn product_piece(inp: &PieceInput, i0: usize, ys: &mut [Vec3], t: &mut [f64]) {
        let ps = inp.system;
        let (stride, pad) = (ps.stride, ps.pad);
        let len = ys.len();
        let (mut ax, mut ay, mut az) = (
            [0.0; PRODUCT_CHUNK],
            [0.0; PRODUCT_CHUNK],
            [0.0; PRODUCT_CHUNK],
        );
        let (ax, ay, az) = (&mut ax[..len], &mut ay[..len], &mut az[..len]);
        let (tx, rest) = t.split_at_mut(2 * PRODUCT_CHUNK);
        let (ty, tz) = rest.split_at_mut(2 * PRODUCT_CHUNK);
        for (o, &delta) in inp.deltas.iter().enumerate() {
            let (runs, f0, b0) = halo_runs(i0, len, delta);
            let mut at = 0;
            for (s0, m) in runs {
                if m == 0 {
                    continue;
                }
                let slot = ((o * stride + pad) as i64 + s0) as usize;
                let va = (pad as i64 + s0) as usize;
                let vb = (va as i64 + delta) as usize;
                let row = ProductRow {
                    r: inp.rest[o],
                    a: &ps.a[slot..slot + m],
                    b: &ps.b[slot..slot + m],
                    ua: ps.u.run(va, m),
                    ub: ps.u.run(vb, m),
                    va: ps.v.run(va, m),
                    vb: ps.v.run(vb, m),
                };
                link_products(&row, &mut tx[at..at + m], &mut ty[at..at + m], &mut tz[at..at + m]);
                at += m;
            }
            gather_difference(&tx[..at], f0, b0, ax);
            gather_difference(&ty[..at], f0, b0, ay);
            gather_difference(&tz[..at], f0, b0, az);
        }
        let (mass, v) = (&inp.mass[i0..i0 + len], &inp.v[i0..i0 + len]);
        for k in 0..len {
            ys[k] = [
                v[k][0] * mass[k] + ax[k],
                v[k][1] * mass[k] + ay[k],
                v[k][2] * mass[k] + az[k],
            ];
        }
    }
}

/// One run of one plane of the product: the offset's rest vector (m), the coefficients,
/// both ends' displacements and velocities.
struct ProductRow<'a> {
    r: Vec3,
    a: &'a [f64],
    b: &'a [f64],
    ua: [&'a [f64]; 3],
    ub: [&'a [f64]; 3],
    va: [&'a [f64]; 3],
    vb: [&'a [f64]; 3],
}

/// A link's vector from end `a` to end `b`, m: its rest vector `r` plus its ends'
/// displacements' difference (`implicit_links`' expression).
#[inline(always)]
pub(crate) fn link_vector(r: Vec3, ua: Vec3, ub: Vec3) -> Vec3 {
    [
        r[0] + ub[0] - ua[0],
        r[1] + ub[1] - ua[1],
        r[2] + ub[2] - ua[2],
    ]
}

/// Writes each link's `K_s (v_a - v_b)` of the run `q` to `px, py, pz` (separate
/// arguments, so that the compiler knows they do not overlap the row, and vectorises).
#[inline(always)]
fn link_products(q: &ProductRow, px: &mut [f64], py: &mut [f64], pz: &mut [f64]) {
    let n = px.len();
    let (py, pz) = (&mut py[..n], &mut pz[..n]);
    let (a, b) = (&q.a[..n], &q.b[..n]);
    let ([uax, uay, uaz], [ubx, uby, ubz]) = (q.ua.map(|p| &p[..n]), q.ub.map(|p| &p[..n]));
    let ([vax, vay, vaz], [vbx, vby, vbz]) = (q.va.map(|p| &p[..n]), q.vb.map(|p| &p[..n]));
    for j in 0..n {
        let [dx, dy, dz] = link_vector(q.r, [uax[j], uay[j], uaz[j]], [ubx[j], uby[j], ubz[j]]);
        let (ex, ey, ez) = (vax[j] - vbx[j], vay[j] - vby[j], vaz[j] - vbz[j]);
        let s = a[j] * (dx * ex + dy * ey + dz * ez);
        px[j] = dx * s + b[j] * ex;
        py[j] = dy * s + b[j] * ey;
        pz[j] = dz * s + b[j] * ez;
    }
}

/// Adds to `acc` the forward links' products (from `f0` in `t`) minus the backward
/// links' (from `b0`).
#[inline(always)]
pub(crate) fn gather_difference(t: &[f64], f0: usize, b0: usize, acc: &mut [f64]) {
    let n = acc.len();
    let (f, b) = (&t[f0..f0 + n], &t[b0..b0 + n]);
    for j in 0..n {
        acc[j] += f[j] - b[j];
    }
}

avx2_dispatch! {
    /// Adds to `acc` each node's links' predicted forces (`ps.rhs`), nodes `i0 .. i0 +
    /// len`: per offset the forward link's minus the backward one's (the explicit
    /// kernels' gather of forces).
    pub(crate) fn gather_forces(lat: &Lattice, ps: &PlaneSystem, i0: usize, acc: [&mut [f64]; 3]) {
        super::nodes::gather_links(lat, &ps.rhs, ps.stride, ps.pad, i0, acc)
    }
}

avx2_dispatch! {
    /// Adds to `acc` the diagonal of each node's links' `K_s` (`a g_e^2 + b` per
    /// component; both ends take it), from the coefficients of `ps`, nodes `i0 .. i0 +
    /// len`: per offset the forward link plus the backward one.
    pub(crate) fn gather_diagonal(
        lat: &Lattice,
        ps: &PlaneSystem,
        i0: usize,
        ax: &mut [f64],
        ay: &mut [f64],
        az: &mut [f64],
    ) {
        let n = ax.len();
        let (ay, az) = (&mut ay[..n], &mut az[..n]);
        for o in 0..lat.slots_per_node() {
            let delta = lat.offset_delta[o];
            let r = lat.offset_rest_vec_m[o];
            let fw = o * ps.stride + ps.pad + i0;
            let bw = (fw as i64 - delta) as usize;
            // Node indices on the padded node planes: this node, its forward and its
            // backward neighbour.
            let i = ps.pad + i0;
            let (f, b) = ((i as i64 + delta) as usize, (i as i64 - delta) as usize);
            let ([ux, uy, uz], [fx, fy, fz], [bx, by, bz]) =
                (ps.u.run(i, n), ps.u.run(f, n), ps.u.run(b, n));
            let (fa, fb) = (&ps.a[fw..fw + n], &ps.b[fw..fw + n]);
            let (ba, bb) = (&ps.a[bw..bw + n], &ps.b[bw..bw + n]);
            for j in 0..n {
                let u = [ux[j], uy[j], uz[j]];
                let df = link_vector(r, u, [fx[j], fy[j], fz[j]]);
                let db = link_vector(r, [bx[j], by[j], bz[j]], u);
                ax[j] += (fa[j] * df[0] * df[0] + fb[j]) + (ba[j] * db[0] * db[0] + bb[j]);
                ay[j] += (fa[j] * df[1] * df[1] + fb[j]) + (ba[j] * db[1] * db[1] + bb[j]);
                az[j] += (fa[j] * df[2] * df[2] + fb[j]) + (ba[j] * db[2] * db[2] + bb[j]);
            }
        }
    }
}
