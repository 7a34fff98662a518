//! CPU twin of `shaders/implicit_common.wgsl`: the implicit integrator's work space, the
//! fixed-order sums (the twin of `wg_sum` and `partials_sum`), the link term of the
//! system (`link_apply`), the plates' predicted penalty (`plate_linear`, per plane) and
//! the step driver that runs the implicit kernels in the GPU's order.
//!
//! Backward Euler for the CPU stepper (`implicit_links.rs`, `implicit_rhs.rs`, `cg.rs`,
//! `implicit_finish.rs`, kernel for kernel).
//!
//! The unknown is the velocity change `dv` over the step; positions follow as
//! `u' = u + h (v + dv)`. Forces are taken at the step's end, linearised once about its
//! start:
//!
//! - A link's tension at the end, with its length rate `r` held over the step and the Voigt
//!   extension on its exact update, is `T = w (c r + t_ext x_keep x)` (`w` its cell weight) with
//!   `c = t_rate + t_ext x_rate` ([`LinkCoeffs::implicit_damping_n_s_per_m`]): a damper
//!   (bounded by `C2`, however stiff `K`) plus a constant. Its direction turns with the
//!   ends' relative velocity; for a link in tension that adds the geometric stiffness
//!   `T / len` across it (links in compression leave it out, which keeps the system
//!   positive definite: buckling stays explicit).
//! - Plates and the floor on surface nodes: the penalty at the predicted end-of-step
//!   depth, with `lambda h + mu` along the normal in the system (active set from the
//!   prediction).
//! - The volume term (cells): the pressure at the step's end linearised about its start,
//!   `p* = p - h bulk (dV/dt) / V0`, on the corners as `p* dV/dx_k`, with the symmetric
//!   positive semi-definite `h (bulk_viscosity + h bulk) / V0 dV/dx dV/dx^T` per cell in
//!   the system (the term with the gradient's own derivative is left out, as the links'
//!   compressive geometric stiffness is).
//! - Distance and volume tools on the nodes they push: their force at the step's start plus
//!   its predicted change, with `h (h k + c) d d^T` per node in the system
//!   ([`super::contact_force::ToolTerm`]: each node's share of the penalty's stiffness and
//!   damping along the force's direction `d`).
//! - Friction of plates and the floor: at the step's start, and for a sticking node its
//!   anchor spring and damper in the system (`h (h k_t + c_t) (I - n n^T)`, the spring's
//!   growth over the step in the right-hand side: [`friction_linear`]); a sliding node's
//!   cone force explicit. A distance or volume tool's friction and gravity: explicit (the
//!   tool's friction is what the critical-step estimate still counts).
//!
//! So `(M + h C + h^2 K_g + h B + V + T) dv = h F*`, symmetric positive definite, solved by
//! conjugate gradients with a Jacobi (diagonal) preconditioner, matrix-free: each product
//! visits every node's links from both ends, as the GPU does. Constrained nodes take their
//! prescribed velocity change and drop out of the solve (projected CG). The solve stops at
//! `|r| <= tolerance * max(|b|, |r0|)` or after `max_iterations`; an unconverged iterate is
//! used as it is and counted in [`SolveStats`].
//!
//! [`LinkCoeffs::implicit_damping_n_s_per_m`]: crate::model::LinkCoeffs::implicit_damping_n_s_per_m

use rayon::prelude::*;

use crate::cpu::{CHUNK, CpuStepper, Vec3, add};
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
pub(crate) struct Implicit {
    /// Per node: right-hand side `h F*` (kg*m/s), unknown `dv` (m/s), residual, search
    /// direction, matrix product, preconditioned residual.
    pub(crate) b: Vec<Vec3>,
    pub(crate) x: Vec<Vec3>,
    pub(crate) r: Vec<Vec3>,
    pub(crate) p: Vec<Vec3>,
    pub(crate) ap: Vec<Vec3>,
    pub(crate) z: Vec<Vec3>,
    /// The previous step's solution `dv` (m/s): the start is extrapolated from the last two.
    pub(crate) x_prev: Vec<Vec3>,
    /// Inverse of the system's diagonal, 1/kg; zero on constrained nodes.
    pub(crate) inv_diag: Vec<Vec3>,
    /// Per node and component: 1 where the node is free, 0 where it is constrained (the
    /// solve's unknowns).
    pub(crate) free: Vec<f64>,
    /// Surface nodes in plate or floor contact: `h (lambda h + mu) n n^T` summed over the
    /// contacts (kg; xx, yy, zz, xy, xz, yz).
    pub(crate) blocks: Vec<(u32, [f64; 6])>,
    /// Friction anchors for the next step (index node * planes + plane, anchor), set by
    /// the right-hand side (friction is explicit) and stored after the solve.
    pub(crate) anchor_updates: Vec<(usize, super::common::Anchor)>,
    /// The product's per-link coefficients and scratch on the slot planes
    /// ([`super::cg_planes::PlaneSystem`]).
    pub(crate) planes: super::cg_planes::PlaneSystem,
    pub(crate) stats: SolveStats,
}

impl Implicit {
    /// The work space for `model`, on slot planes of `stride` elements with `pad`
    /// leading ones (the stepper's layout).
    pub(crate) fn new(model: &crate::model::Model, stride: usize, pad: usize) -> Implicit {
        let nodes = model.lattice.node_count();
        let v = || vec![[0.0; 3]; nodes];
        Implicit {
            b: v(),
            x: v(),
            r: v(),
            p: v(),
            ap: v(),
            z: v(),
            x_prev: v(),
            inv_diag: v(),
            free: model
                .node_constraint
                .iter()
                .flat_map(|&c| [(c == 0) as u8 as f64; 3])
                .collect(),
            blocks: Vec::new(),
            anchor_updates: Vec::new(),
            planes: super::cg_planes::PlaneSystem::new(model, stride, pad),
            stats: SolveStats::default(),
        }
    }
}

#[inline]
pub(crate) fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
pub(crate) fn scale(a: Vec3, s: f64) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

#[inline]
pub(crate) fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Runs `f(first index, piece)` over `len`-sized pieces of `out`, in parallel when
/// `par`.
pub(crate) fn for_pieces<T: Send>(
    out: &mut [T],
    len: usize,
    par: bool,
    f: impl Fn(usize, &mut [T]) + Sync,
) {
    if par {
        out.par_chunks_mut(len)
            .enumerate()
            .for_each(|(k, c)| f(k * len, c));
    } else {
        out.chunks_mut(len)
            .enumerate()
            .for_each(|(k, c)| f(k * len, c));
    }
}

/// Nodes per piece of a node pass over `n` nodes: `CHUNK` on one thread; in parallel the
/// nodes in equal pieces of at most `CHUNK`, as many as a multiple of the threads (so
/// that the threads finish together). Where a result sums over pieces it must not use
/// these (they depend on the thread count); per-node results do not depend on them.
pub(crate) fn piece_len(n: usize, par: bool) -> usize {
    piece_len_at_most(n, par, CHUNK, 1)
}

/// [`piece_len`] with pieces of at most `max` nodes and, in parallel, at least
/// `per_thread` pieces per thread (more than one lets a thread take over work from one
/// that is held up; on one thread, one piece of `max`).
pub(crate) fn piece_len_at_most(n: usize, par: bool, max: usize, per_thread: usize) -> usize {
    if !par {
        return max;
    }
    let threads = rayon::current_num_threads().max(1);
    let pieces = n.div_ceil(max).div_ceil(threads).max(per_thread.max(1)) * threads;
    n.div_ceil(pieces).max(1)
}

/// One link's term of the product `A v` at a node: the link damping `h c w` along its
/// direction and the geometric stiffness `h^2 T / len` across it (`T` already weighted),
/// for the relative velocity `delta` (m/s) of the node to the link's other end, `w` the
/// link's cell weight; kg*m/s. The GPU's per-end form (`cg_matvec.wgsl` visits each link
/// from both ends); the CPU product computes `K_s (v_a - v_b)` once per link on the slot
/// planes ([`super::cg_planes::PlaneSystem`]), and its test checks the two agree.
#[cfg_attr(not(test), allow(dead_code))]
#[inline]
pub(crate) fn link_apply(jac: [f64; 4], delta: Vec3, sc: SysCoeffs, w: f64) -> Vec3 {
    let d = [jac[0], jac[1], jac[2]];
    let along = (sc.hc * w - sc.h2 * jac[3]) * dot(d, delta);
    add(scale(d, along), scale(delta, sc.h2 * jac[3]))
}

/// The system's constant parts for a matrix product: per-link damping `h c` (kg/s... times
/// h: kg) and the step.
#[derive(Clone, Copy)]
pub(crate) struct SysCoeffs {
    /// `h c`, kg: the link damping's share of the system.
    pub(crate) hc: f64,
    /// `h^2`, s^2: multiplies the geometric stiffness.
    pub(crate) h2: f64,
    /// The volume term's `h (bulk_viscosity + h bulk) / V0`, kg/m^4 (times `dV/dx dV/dx^T`,
    /// m^4: kg); 0 without one.
    pub(crate) cell: f64,
    /// `h bulk / V0`, Pa/m^3*s: the elastic pressure's change per volume rate over the step.
    pub(crate) cell_rate: f64,
}

impl SysCoeffs {
    /// The coefficients of `model`'s step.
    pub(crate) fn of(model: &crate::model::Model) -> SysCoeffs {
        let h = model.h_s;
        let (cell, cell_rate) = model.volume.map_or((0.0, 0.0), |v| {
            (
                h * (v.bulk_viscosity_pa_s + h * v.bulk_pa) / v.rest_volume_m3,
                h * v.bulk_pa / v.rest_volume_m3,
            )
        });
        SysCoeffs {
            hc: h * model.coeffs.implicit_damping_n_s_per_m(),
            h2: h * h,
            cell,
            cell_rate,
        }
    }
}

impl CpuStepper {
    /// One backward-Euler step from the state at the current time (the link planes hold
    /// the current Voigt extensions; contact tools were evaluated), replacing the node
    /// kernel of the symplectic step.
    pub(crate) fn implicit_nodes(&mut self) {
        let mut im = self.implicit.take().expect("implicit work space");
        let mut ext = std::mem::take(&mut self.ext);
        self.implicit_links(&mut im, &mut ext, self.implicit_advance);
        self.ext = ext;
        self.implicit_advance = false;
        let tools = self.tool_terms();
        self.implicit_rhs(&mut im, &tools);
        self.cg_solve(&mut im);
        self.implicit_finish(&im);
        for &(k, a) in &im.anchor_updates {
            self.anchors[k] = a;
        }
        self.implicit = Some(im);
    }

    /// The plates' positions at `t_s` (keyframed, or the externally set pose moved on
    /// along its velocity), m.
    pub(crate) fn plate_positions_at(&self, t_s: f64) -> Vec<Vec3> {
        crate::kinematics::plate_positions(&self.model, &self.tool_override, t_s)
    }

    /// The last implicit solve's statistics (`None` with the symplectic integrator).
    pub fn solve_stats(&self) -> Option<SolveStats> {
        self.implicit.as_ref().map(|im| im.stats)
    }
}

/// The plane penalty predicted for the end of a step of `h_s` seconds (the twin of `plate_linear`, one plane
/// at a time; [`CpuStepper::implicit_rhs`] sums them and builds the block): the plane moves from `point` to `point_next` over the
/// step and the node keeps its velocity. Returns the force on the node (N) for a node in
/// contact now or by the prediction. Its derivative with respect to the node's velocity
/// change is `-(lambda h + mu) n n^T`. The force is linear over the step (it may pull a
/// little on a node that is leaving, for that one step): an active set that switched on
/// the predicted force's sign would make a node that was pushed out fast lose contact
/// every other step and chatter.
#[allow(clippy::too_many_arguments)]
pub(crate) fn plane_penalty_predicted(
    normal: [f64; 3],
    point: [f64; 3],
    point_next: [f64; 3],
    node_pos: [f64; 3],
    node_vel: [f64; 3],
    lambda: f64,
    mu: f64,
    h_s: f64,
) -> Option<[f64; 3]> {
    let now = super::common::dot(super::common::sub(point, node_pos), normal);
    let plane_vel = super::common::dot(super::common::sub(point_next, point), normal) / h_s;
    let closing = plane_vel - super::common::dot(node_vel, normal);
    let depth = now + h_s * closing;
    let mag = lambda * depth + mu * closing;
    (now > 0.0 || depth > 0.0).then(|| [normal[0] * mag, normal[1] * mag, normal[2] * mag])
}

/// `w d d^T` as a symmetric block (xx, yy, zz, xy, xz, yz): the form every contact block
/// of the system takes, kg for `w` in kg and a unit `d`.
#[inline]
pub(crate) fn outer_block(d: [f64; 3], w: f64) -> [f64; 6] {
    [
        w * (d[0] * d[0]),
        w * (d[1] * d[1]),
        w * (d[2] * d[2]),
        w * (d[0] * d[1]),
        w * (d[0] * d[2]),
        w * (d[1] * d[2]),
    ]
}

/// A sticking node's friction over a step of `h_s` s (one plane of `plate_linear`'s
/// friction part in implicit_common.wgsl): the anchor spring `k_t` (N/m) and damper `c_t` (N*s/m) hold
/// the node to where it touched down, so the spring's force grows over the step by `-h
/// k_t v_t` (`v_t` the node's velocity relative to the plane moving from `point` to
/// `point_next`, tangential to `normal`), and its derivative with respect to the node's
/// velocity change is `-(h k_t + c_t) (I - n n^T)`. Returns that change (N) and the block
/// `h (h k_t + c_t) (I - n n^T)` (kg; xx, yy, zz, xy, xz, yz) where `anchor` (the one the
/// step's start wrote) says the node sticks; `None` for a sliding node (its cone force
/// stays explicit) or one out of contact.
#[allow(clippy::too_many_arguments)]
pub(crate) fn friction_linear(
    normal: [f64; 3],
    point: [f64; 3],
    point_next: [f64; 3],
    node_vel: [f64; 3],
    k_t: f64,
    c_t: f64,
    h_s: f64,
    anchor: super::common::Anchor,
) -> Option<([f64; 3], [f64; 6])> {
    if anchor[3] != super::common::STICKING {
        return None;
    }
    let n = normal;
    let rel = sub(node_vel, scale(sub(point_next, point), 1.0 / h_s));
    let d = dot(rel, n);
    let vt = sub(rel, scale(n, d));
    let w = h_s * (h_s * k_t + c_t);
    // w (I - n n^T).
    let nn = outer_block(n, -w);
    Some((
        scale(vt, -h_s * k_t),
        [w + nn[0], w + nn[1], w + nn[2], nn[3], nn[4], nn[5]],
    ))
}

/// `sum_m dV/dx_m . v_m` over the corners of cell `c` (index `ci`), m^3/s for `v` in m/s:
/// the cell's volume rate for the velocities `v`.
#[inline]
pub(crate) fn cell_rate(
    cells: &[super::cells::CellCorner],
    grid: &crate::model::Grid,
    ci: usize,
    c: [u32; 3],
    v: impl Fn(usize) -> Vec3,
) -> f64 {
    let nodes = grid.cell_corners(c);
    let mut s = 0.0;
    for m in 0..8 {
        let e = cells[ci * 8 + m];
        let vm = v(nodes[m]);
        s += e[0] * vm[0] + e[1] * vm[1] + e[2] * vm[2];
    }
    s
}

/// The volume term's part of the implicit system at node `g` for velocities `v`
/// (`cg_matvec`): `coef (dV/dx . v) dV/dx_k` over its cells, `coef = h (bulk_viscosity +
/// h bulk) / V0` (kg/m^4... times m^4: kg), kg*m/s.
#[inline]
pub(crate) fn cell_apply(
    cells: &[super::cells::CellCorner],
    grid: &crate::model::Grid,
    g: [u32; 3],
    coef: f64,
    v: impl Fn(usize) -> Vec3,
) -> Vec3 {
    let mut out = [0.0; 3];
    super::common::for_cells_of(grid, g, |ci, k, c| {
        let s = coef * cell_rate(cells, grid, ci, c, &v);
        let e = cells[ci * 8 + k];
        out = [out[0] + s * e[0], out[1] + s * e[1], out[2] + s * e[2]];
    });
    out
}
