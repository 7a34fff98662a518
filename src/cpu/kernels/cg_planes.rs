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
    /// `K_s` (empty with an f32 solve, whose `low` planes hold them). The link vector `g`
    /// is not stored: it is `r_o + u_b - u_a` from the displacements `u`
    /// ([`link_vector`]), cheaper to recompute than to read; with `1 / len^2` folded into
    /// `a`, no length either.
    pub(crate) a: Vec<f64>,
    pub(crate) b: Vec<f64>,
    /// Per slot: the link's predicted force on end `a`, N.
    pub(crate) rhs: Planes3,
    /// The step's displacements on padded planes (m; `implicit_links` loads them).
    pub(crate) u: Planes3,
    /// The product's input on padded planes, m/s.
    pub(crate) v: Planes3,
    /// With an f32 solve ([`crate::model::SolvePrecision::F32`]): the f32 copies its
    /// product reads instead of `a`, `b`, `u` and `v`.
    pub(crate) low: Option<LowPlanes>,
}

/// The f32 solve's product planes (the layout of [`PlaneSystem`]'s): `a` (kg/m^2) and `b`
/// (kg) per slot, which `implicit_links` computes in f64 and writes rounded; the
/// displacements (m) and the product's input (m/s) per node, rounded copies.
#[derive(Debug, Clone, Default)]
pub(crate) struct LowPlanes {
    pub(crate) a: Vec<f32>,
    pub(crate) b: Vec<f32>,
    pub(crate) u: [Vec<f32>; 3],
    pub(crate) v: [Vec<f32>; 3],
}

impl LowPlanes {
    fn new(slots: usize, stride: usize) -> LowPlanes {
        let node = || [vec![0.0; stride], vec![0.0; stride], vec![0.0; stride]];
        LowPlanes {
            a: vec![0.0; slots],
            b: vec![0.0; slots],
            u: node(),
            v: node(),
        }
    }

    /// The planes the f32 product and diagonal read.
    fn planes(&self) -> ProductPlanes<'_, f32> {
        let ([ux, uy, uz], [vx, vy, vz]) = (&self.u, &self.v);
        ProductPlanes {
            a: &self.a,
            b: &self.b,
            u: [ux, uy, uz],
            v: [vx, vy, vz],
        }
    }
}

impl PlaneSystem {
    /// The planes the f64 product and diagonal read (without an f32 solve).
    fn planes(&self) -> ProductPlanes<'_, f64> {
        ProductPlanes {
            a: &self.a,
            b: &self.b,
            u: [&self.u.x, &self.u.y, &self.u.z],
            v: [&self.v.x, &self.v.y, &self.v.z],
        }
    }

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
        let low = (model.integrator.solve_precision == crate::model::SolvePrecision::F32)
            .then(|| LowPlanes::new(f * stride, stride));
        // With an f32 solve only its f32 coefficient planes are written and read.
        let f64_slots = if low.is_some() { 0 } else { f * stride };
        PlaneSystem {
            stride,
            pad,
            weight,
            a: vec![0.0; f64_slots],
            b: vec![0.0; f64_slots],
            rhs: planes(),
            u: Planes3::zeros(stride),
            v: Planes3::zeros(stride),
            low,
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

/// Copies `v` (m/s) onto the product's padded input planes, from element `pad` on: the
/// f32 ones with an f32 solve, else the f64 ones.
pub(crate) fn load_input(v: &[Vec3], ps: &mut PlaneSystem) {
    let (pad, n) = (ps.pad, v.len());
    match &mut ps.low {
        Some(lo) => {
            let [x, y, z] = &mut lo.v;
            load_planes_f32(
                v,
                &mut x[pad..pad + n],
                &mut y[pad..pad + n],
                &mut z[pad..pad + n],
            )
        }
        None => load_planes_run(
            v,
            &mut ps.v.x[pad..pad + n],
            &mut ps.v.y[pad..pad + n],
            &mut ps.v.z[pad..pad + n],
        ),
    }
}

avx2_dispatch! {
    fn load_planes_run(v: &[Vec3], x: &mut [f64], y: &mut [f64], z: &mut [f64]) {
        load_body(v, x, y, z)
    }
}

avx2_dispatch! {
    fn load_planes_f32(v: &[Vec3], x: &mut [f32], y: &mut [f32], z: &mut [f32]) {
        load_body(v, x, y, z)
    }
}

#[inline(always)]
fn load_body<T: Lane>(v: &[Vec3], x: &mut [T], y: &mut [T], z: &mut [T]) {
    let n = v.len();
    let (x, y, z) = (&mut x[..n], &mut y[..n], &mut z[..n]);
    for j in 0..n {
        x[j] = T::narrow(v[j][0]);
        y[j] = T::narrow(v[j][1]);
        z[j] = T::narrow(v[j][2]);
    }
}

avx2_dispatch! {
    /// `out[j] = x[j]` rounded to f32 (the f32 solve's copies of f64 planes).
    pub(crate) fn narrow_run(x: &[f64], out: &mut [f32]) {
        let n = out.len();
        let x = &x[..n];
        for j in 0..n {
            out[j] = x[j] as f32;
        }
    }
}

/// The arithmetic of a product: f64 (the reference) or f32 (the f32 solve's). Rust does
/// not contract a multiply and an add, so each is the same IEEE operations on every
/// processor.
pub(crate) trait Lane:
    bytemuck::Pod
    + Default
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::AddAssign
{
    /// `x` rounded to this type.
    fn narrow(x: f64) -> Self;
    /// This value as f64 (exact).
    fn wide(self) -> f64;
}

impl Lane for f64 {
    #[inline(always)]
    fn narrow(x: f64) -> f64 {
        x
    }
    #[inline(always)]
    fn wide(self) -> f64 {
        self
    }
}

impl Lane for f32 {
    #[inline(always)]
    fn narrow(x: f64) -> f32 {
        x as f32
    }
    #[inline(always)]
    fn wide(self) -> f64 {
        self as f64
    }
}

/// The planes one product reads, in its arithmetic: per slot `a` and `b`, per node the
/// displacements `u` and the input `v` (the layout of [`PlaneSystem`]).
struct ProductPlanes<'a, T> {
    a: &'a [T],
    b: &'a [T],
    u: [&'a [T]; 3],
    v: [&'a [T]; 3],
}

/// The most nodes in one piece of the product: twice the other passes' `CHUNK`, since
/// its halo (the links the neighbouring piece computes too) is about the largest offset's
/// reach per offset (253 nodes at 20 x 10 x 14).
pub(crate) const PRODUCT_CHUNK: usize = 2 * CHUNK;

/// Elements of the product's per-thread buffer: per component two runs of a piece and
/// the piece's sums (only the piece's length of them zeroed, not a stack array of
/// `PRODUCT_CHUNK`).
pub(crate) const SCRATCH: usize = 9 * PRODUCT_CHUNK;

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
    /// forward minus backward in offset order (deterministic). In f64 on the f64 planes,
    /// or with an f32 solve ([`PlaneSystem::low`]) the links' part in f32 on its planes
    /// (the mass part and the sum with it in f64).
    pub(crate) fn product_piece(inp: &PieceInput, i0: usize, ys: &mut [Vec3], t: &mut [f64]) {
        let ps = inp.system;
        match &ps.low {
            Some(lo) => {
                product_piece_body(inp, &lo.planes(), i0, ys, bytemuck::cast_slice_mut(t))
            }
            None => product_piece_body(inp, &ps.planes(), i0, ys, t),
        }
    }
}

/// [`product_piece`] in the arithmetic `T` on `planes`, `t` at least `SCRATCH` elements.
#[inline(always)]
fn product_piece_body<T: Lane>(
    inp: &PieceInput,
    planes: &ProductPlanes<T>,
    i0: usize,
    ys: &mut [Vec3],
    t: &mut [T],
) {
    let ps = inp.system;
    let (stride, pad) = (ps.stride, ps.pad);
    let len = ys.len();
    let (tx, rest) = t.split_at_mut(2 * PRODUCT_CHUNK);
    let (ty, rest) = rest.split_at_mut(2 * PRODUCT_CHUNK);
    let (tz, rest) = rest.split_at_mut(2 * PRODUCT_CHUNK);
    let (ax, rest) = rest.split_at_mut(PRODUCT_CHUNK);
    let (ay, az) = rest.split_at_mut(PRODUCT_CHUNK);
    let (ax, ay, az) = (&mut ax[..len], &mut ay[..len], &mut az[..len]);
    for acc in [&mut *ax, &mut *ay, &mut *az] {
        acc.fill(T::default());
    }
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
                r: inp.rest[o].map(T::narrow),
                a: &planes.a[slot..slot + m],
                b: &planes.b[slot..slot + m],
                ua: planes.u.map(|p| &p[va..va + m]),
                ub: planes.u.map(|p| &p[vb..vb + m]),
                va: planes.v.map(|p| &p[va..va + m]),
                vb: planes.v.map(|p| &p[vb..vb + m]),
            };
            link_products(
                &row,
                &mut tx[at..at + m],
                &mut ty[at..at + m],
                &mut tz[at..at + m],
            );
            at += m;
        }
        gather_difference(&tx[..at], f0, b0, ax);
        gather_difference(&ty[..at], f0, b0, ay);
        gather_difference(&tz[..at], f0, b0, az);
    }
    let (mass, v) = (&inp.mass[i0..i0 + len], &inp.v[i0..i0 + len]);
    for k in 0..len {
        ys[k] = [
            v[k][0] * mass[k] + ax[k].wide(),
            v[k][1] * mass[k] + ay[k].wide(),
            v[k][2] * mass[k] + az[k].wide(),
        ];
    }
}

/// One run of one plane of the product: the offset's rest vector (m), the coefficients,
/// both ends' displacements and velocities.
struct ProductRow<'a, T> {
    r: [T; 3],
    a: &'a [T],
    b: &'a [T],
    ua: [&'a [T]; 3],
    ub: [&'a [T]; 3],
    va: [&'a [T]; 3],
    vb: [&'a [T]; 3],
}

/// A link's vector from end `a` to end `b`, m: its rest vector `r` plus its ends'
/// displacements' difference (`implicit_links`' expression).
#[inline(always)]
pub(crate) fn link_vector<T: Lane>(r: [T; 3], ua: [T; 3], ub: [T; 3]) -> [T; 3] {
    [
        r[0] + ub[0] - ua[0],
        r[1] + ub[1] - ua[1],
        r[2] + ub[2] - ua[2],
    ]
}

/// Writes each link's `K_s (v_a - v_b)` of the run `q` to `px, py, pz` (separate
/// arguments, so that the compiler knows they do not overlap the row, and vectorises).
#[inline(always)]
fn link_products<T: Lane>(q: &ProductRow<T>, px: &mut [T], py: &mut [T], pz: &mut [T]) {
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
pub(crate) fn gather_difference<T: Lane>(t: &[T], f0: usize, b0: usize, acc: &mut [T]) {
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
    /// len`: per offset the forward link plus the backward one. With an f32 solve from its
    /// f32 planes, in f32 (the diagonal is only the preconditioner's).
    pub(crate) fn gather_diagonal(
        lat: &Lattice,
        ps: &PlaneSystem,
        i0: usize,
        ax: &mut [f64],
        ay: &mut [f64],
        az: &mut [f64],
    ) {
        match &ps.low {
            Some(lo) => diagonal_body(lat, ps, &lo.planes(), i0, [ax, ay, az]),
            None => diagonal_body(lat, ps, &ps.planes(), i0, [ax, ay, az]),
        }
    }
}

/// [`gather_diagonal`] in the arithmetic `T` on `planes` (their `v` is not read).
#[inline(always)]
fn diagonal_body<T: Lane>(
    lat: &Lattice,
    ps: &PlaneSystem,
    planes: &ProductPlanes<T>,
    i0: usize,
    [ax, ay, az]: [&mut [f64]; 3],
) {
    let n = ax.len();
    let (ay, az) = (&mut ay[..n], &mut az[..n]);
    for o in 0..lat.slots_per_node() {
        let delta = lat.offset_delta[o];
        let r = lat.offset_rest_vec_m[o].map(T::narrow);
        let fw = o * ps.stride + ps.pad + i0;
        let bw = (fw as i64 - delta) as usize;
        // Node indices on the padded node planes: this node, its forward and its
        // backward neighbour.
        let i = ps.pad + i0;
        let (f, b) = ((i as i64 + delta) as usize, (i as i64 - delta) as usize);
        let u = |k: usize| planes.u.map(|p| &p[k..k + n]);
        let ([ux, uy, uz], [fx, fy, fz], [bx, by, bz]) = (u(i), u(f), u(b));
        let (fa, fb) = (&planes.a[fw..fw + n], &planes.b[fw..fw + n]);
        let (ba, bb) = (&planes.a[bw..bw + n], &planes.b[bw..bw + n]);
        for j in 0..n {
            let u = [ux[j], uy[j], uz[j]];
            let df = link_vector(r, u, [fx[j], fy[j], fz[j]]);
            let db = link_vector(r, [bx[j], by[j], bz[j]], u);
            let d = |e: usize| (fa[j] * df[e] * df[e] + fb[j]) + (ba[j] * db[e] * db[e] + bb[j]);
            ax[j] += d(0).wide();
            ay[j] += d(1).wide();
            az[j] += d(2).wide();
        }
    }
}
