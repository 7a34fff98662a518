//! CPU twin of `shaders/cg/`: the matrix-free product and the preconditioned conjugate
//! gradients on the free nodes.

use super::cg_planes::{self, PlaneSystem};
use super::cg_vectors::{self, fixed_dot};
use super::implicit_common::cell_apply;
use super::implicit_common::{Implicit, SysCoeffs, for_pieces, piece_len_at_most, sub};
use crate::cpu::{CpuStepper, PAR_MIN, Vec3, add};

impl CpuStepper {
    /// `cg_matvec.wgsl`: `out = A v` (kg*m/s for v in m/s), the links on the slot planes
    /// ([`PlaneSystem`]; [`cg_planes::product_piece`]), the volume term per node, and the
    /// plate and floor blocks.
    pub(crate) fn cg_matvec(
        &self,
        ps: &mut PlaneSystem,
        blocks: &[(u32, [f64; 6])],
        v: &[Vec3],
        out: &mut [Vec3],
    ) {
        let lat = &self.model.lattice;
        let n = lat.node_count();
        let par = n * lat.slots_per_node().max(1) >= PAR_MIN;
        // Pieces of up to `PRODUCT_CHUNK` nodes (a smaller halo), but in parallel at
        // least two per thread: where one thread is held up (another process, the servo
        // loop), the other takes a piece of its work instead of waiting for it.
        let piece = piece_len_at_most(n, par, cg_planes::PRODUCT_CHUNK, 2);
        self.cg_matvec_in(ps, blocks, v, out, piece, par);
    }

    /// [`Self::cg_matvec`] in pieces of `piece` nodes (at most `PRODUCT_CHUNK`), in parallel
    /// when `par`: the result does not depend on either.
    fn cg_matvec_in(
        &self,
        ps: &mut PlaneSystem,
        blocks: &[(u32, [f64; 6])],
        v: &[Vec3],
        out: &mut [Vec3],
        piece: usize,
        par: bool,
    ) {
        let m = &self.model;
        let lat = &m.lattice;
        cg_planes::load_input(v, ps);
        let input = cg_planes::PieceInput {
            deltas: &lat.offset_delta,
            rest: &lat.offset_rest_vec_m,
            system: ps,
            mass: &self.mass_kg,
            v,
        };
        let cells = m
            .grid
            .filter(|_| !self.cells.is_empty())
            .map(|g| (g, &self.cells[..]));
        let sc = SysCoeffs::of(m);
        for_pieces(out, piece, par, |i0, ys| {
            crate::cpu::with_scratch(cg_planes::SCRATCH, |t| {
                cg_planes::product_piece(&input, i0, ys, t)
            });
            if let Some((grid, cells)) = cells {
                for (k, y) in ys.iter_mut().enumerate() {
                    let g = lat.grid_index((i0 + k) as u32);
                    *y = add(*y, cell_apply(cells, &grid, g, sc.cell, |j| v[j]));
                }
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
    /// runs them: [`Self::cg_start`], [`Self::cg_open`] (with [`Self::cg_begin`]), then
    /// per iteration while the last gate let it run [`Self::cg_search`] (the direction and
    /// [`Self::cg_matvec`]), [`cg_alpha`], [`cg_update`] and [`cg_gate`] (with
    /// [`cg_beta`]).
    pub(crate) fn cg_solve(&self, im: &mut Implicit) {
        let n = self.model.lattice.node_count();
        // The dot products in parallel only where they are long: one costs about a
        // nanosecond per node, a fork-join several microseconds.
        let par = n >= PAR_SUM_MIN;
        let cap = self.model.integrator.max_iterations;
        let mut ap = std::mem::take(&mut im.ap);
        // The start (the last two solutions extrapolated on the free nodes) is
        // `implicit_rhs`'s, as on the GPU.
        let mut ps = std::mem::take(&mut im.planes);
        self.cg_start(im, &mut ps, &mut ap);
        let (mut sc, live) = self.cg_open(im, par);
        let mut iterations = 0u32;
        let mut beta = None;
        while live && iterations < cap {
            self.cg_search(&mut ps, im, beta, &mut ap);
            let Some(alpha) = cg_alpha(im, &ap, sc.rz, par) else {
                break;
            };
            let rz_new = cg_update(im, &ap, alpha, &mut sc, par);
            iterations += 1;
            let Some(b) = cg_gate(&mut sc, rz_new) else {
                break;
            };
            beta = Some(b);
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

    /// `cg_search.wgsl`: the iteration's search direction `p = z + beta p` (`p = z`, as
    /// `cg_start` left it, at the first iteration: `beta` is `None`) and `ap = A p`.
    fn cg_search(
        &self,
        ps: &mut PlaneSystem,
        im: &mut Implicit,
        beta: Option<f64>,
        ap: &mut [Vec3],
    ) {
        if let Some(b) = beta {
            cg_direction(im, b);
        }
        self.cg_matvec(ps, &im.blocks, &im.p, ap);
    }

    /// `cg_open.wgsl`: [`Self::cg_begin`]'s scalars and whether the first iteration runs
    /// (the starting guess does not meet the goal).
    fn cg_open(&self, im: &Implicit, par: bool) -> (CgScalars, bool) {
        let sc = self.cg_begin(im, par);
        let live = sc.rr > sc.goal;
        (sc, live)
    }

    /// `cg_begin.wgsl`: `r.z`, `r.r` and the goal, tolerance^2 times the larger of `b.b`
    /// and `r.r`.
    fn cg_begin(&self, im: &Implicit, par: bool) -> CgScalars {
        let tol = self.model.integrator.tolerance;
        let bb = fixed_dot(&im.b, &im.b, par);
        let rr = fixed_dot(&im.r, &im.r, par);
        let ref2 = bb.max(rr);
        let rz = fixed_dot(&im.r, &im.z, par);
        CgScalars {
            rr,
            rz,
            ref2,
            goal: tol * tol * ref2,
        }
    }
}

/// Nodes from which the solve's dot products run in parallel.
const PAR_SUM_MIN: usize = 1 << 16;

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
    let pap = fixed_dot(&im.p, ap, par);
    (pap > 0.0 && pap.is_finite()).then(|| rz / pap)
}

/// `cg_update.wgsl`: `x += alpha p`, `r -= alpha A p` on the free nodes, and with them
/// `cg_beta.wgsl`'s first half: the new `r.r` into `sc`, `z = M^-1 r` and the new `r.z`
/// (returned), in one pass ([`cg_vectors::update_precondition`]). `z` and `r.z` are
/// computed also where the solve then ends (unused there).
fn cg_update(im: &mut Implicit, ap: &[Vec3], alpha: f64, sc: &mut CgScalars, par: bool) -> f64 {
    let (rr, rz) = cg_vectors::update_precondition(
        &mut im.x,
        &mut im.r,
        &mut im.z,
        &im.p,
        ap,
        &im.inv_diag,
        &im.free,
        alpha,
        par,
    );
    sc.rr = rr;
    rz
}

/// `cg_beta.wgsl`'s second half: `None` when the new `r.r` (in `sc`) meets the goal (the
/// solve ends), else `beta = r.z (new) / r.z (old)`.
fn cg_beta(sc: &mut CgScalars, rz_new: f64) -> Option<f64> {
    if sc.rr <= sc.goal {
        return None;
    }
    let beta = rz_new / sc.rz;
    sc.rz = rz_new;
    Some(beta)
}

/// `cg_gate.wgsl`: [`cg_beta`]; the next iteration runs where it gives a beta (the GPU
/// writes that iteration's workgroups, or zero).
fn cg_gate(sc: &mut CgScalars, rz_new: f64) -> Option<f64> {
    cg_beta(sc, rz_new)
}

/// [`CpuStepper::cg_search`]'s direction: `p = z + beta p` (the GPU forms it per node as
/// the product reads it, `search_at`).
fn cg_direction(im: &mut Implicit, beta: f64) {
    cg_vectors::direction(&mut im.p, &im.z, beta);
}

#[cfg(test)]
mod tests {
    use super::super::implicit_common::{dot, link_apply, scale};
    use super::*;
    use crate::cpu::CHUNK;
    use crate::stepper::Stepper;

    /// `n` vectors with components in [-0.5, 0.5) (m/s), xorshift from `seed`.
    fn random_vectors(n: usize, seed: u64) -> Vec<Vec3> {
        let mut rng = seed;
        let mut next = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        (0..n).map(|_| [next(), next(), next()]).collect()
    }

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
        let mut ext = st.ext.clone();
        st.implicit_links(&mut im, &mut ext, false);
        let m = &st.model;
        let lat = &m.lattice;
        let (n, f) = (lat.node_count(), lat.slots_per_node());
        let sc = SysCoeffs::of(m);
        let (v, w) = (
            random_vectors(n, 0x9e37_79b9_7f4a_7c15),
            random_vectors(n, 0x2545_f491_4f6c_dd1d),
        );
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
                let delta = lat.offset_delta[o];
                let mut link = |a: usize, other: usize| {
                    let s = o * stride + pad + a;
                    let ub = (pad as i64 + a as i64 + delta) as usize;
                    let (ua, ub) = (ps.u.get(pad + a), ps.u.get(ub));
                    let r = lat.offset_rest_vec_m[o];
                    let g = cg_planes::link_vector(r, ua, ub);
                    let inv = 1.0 / dot(g, g).sqrt();
                    let d = scale(g, inv);
                    let kg = ps.b[s] / sc.h2;
                    let jac = [d[0], d[1], d[2], kg];
                    acc = add(acc, link_apply(jac, sub(v[i], v[other]), sc, ps.weight[s]));
                };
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
        // Any partition into pieces, serial or parallel, gives the same bits (the halo
        // runs: offsets reaching past a short piece take two runs).
        for (piece, par) in [
            (1, false),
            (7, true),
            (100, false),
            (300, true),
            (CHUNK, true),
            (cg_planes::PRODUCT_CHUNK, true),
        ] {
            let mut ap = vec![[0.0; 3]; n];
            st.cg_matvec_in(&mut ps, &[], &v, &mut ap, piece, par);
            assert!(
                ap.iter()
                    .zip(&av)
                    .all(|(x, y)| x.map(f64::to_bits) == y.map(f64::to_bits)),
                "pieces of {piece} differ"
            );
        }
        let vaw: f64 = (0..n).map(|i| dot(v[i], aw[i])).sum();
        let wav: f64 = (0..n).map(|i| dot(w[i], av[i])).sum();
        assert!(
            (vaw - wav).abs() <= 1e-12 * vaw.abs().max(wav.abs()),
            "{vaw} vs {wav}"
        );
    }

    /// The f32 solve's product (`SolvePrecision::F32`: the links' part in f32 on f32
    /// planes) agrees with the f64 product to f32 rounding, node by node against the sum
    /// of the magnitudes of the node's terms, on a deformed, moving lattice; and its
    /// diagonal (the preconditioner's) likewise.
    #[test]
    fn f32_product_agrees_with_the_f64_product_to_f32_rounding() {
        let mut scene = crate::Scene::default_scene();
        scene.simulation.integrator = crate::model::IntegratorKind::Implicit;
        scene.simulation.dt = 1e-3;
        let mut st = CpuStepper::new(crate::Model::from_scene(&scene).unwrap());
        st.advance(400).unwrap();
        let mut m32 = st.model.clone();
        m32.integrator.solve_precision = crate::model::SolvePrecision::F32;
        m32.integrator.tolerance = 1e-3;
        let mut im = st.implicit.take().unwrap();
        let mut im32 = Implicit::new(&m32, st.stride, st.pad);
        assert!(im32.planes.low.is_some() && im32.planes.a.is_empty());
        let (mut e64, mut e32) = (st.ext.clone(), st.ext.clone());
        st.implicit_links(&mut im, &mut e64, false);
        st.implicit_links(&mut im32, &mut e32, false);
        st.implicit_rhs(&mut im, &[]);
        st.implicit_rhs(&mut im32, &[]);
        let unit = f32::EPSILON as f64 / 2.0;
        // The diagonal: per component the mass plus a sum of non-negative link terms
        // (`a g_e^2 + b >= h c w g_e^2 / len^2`), so it rounds relatively.
        for (d32, d64) in im32.inv_diag.iter().zip(&im.inv_diag) {
            for c in 0..3 {
                let rel = (d32[c] - d64[c]).abs() / d64[c].abs().max(f64::MIN_POSITIVE);
                assert!(
                    rel <= 32.0 * unit,
                    "diagonal's inverse {} against {}",
                    d32[c],
                    d64[c]
                );
            }
        }
        let lat = &st.model.lattice;
        let n = lat.node_count();
        let v = random_vectors(n, 0x2545_f491_4f6c_dd1d);
        let (mut ps, mut ps32) = (
            std::mem::take(&mut im.planes),
            std::mem::take(&mut im32.planes),
        );
        let (mut a64, mut a32) = (vec![[0.0; 3]; n], vec![[0.0; 3]; n]);
        st.cg_matvec(&mut ps, &[], &v, &mut a64);
        st.cg_matvec(&mut ps32, &[], &v, &mut a32);
        // Per node the magnitudes of its terms: the mass term and each link's
        // `|K_s (v_a - v_b)|` from the f64 planes, by the per-end form (one f32 rounding
        // of each operand and of each operation: a few units of 2^-24 of them).
        let (stride, pad) = (ps.stride, ps.pad);
        let mut worst = 0.0f64;
        for i in 0..n {
            let mut mag = scale(v[i], st.mass_kg[i]).map(f64::abs);
            for o in 0..lat.slots_per_node() {
                let delta = lat.offset_delta[o];
                let mut link = |a: usize, other: usize| {
                    let s = o * stride + pad + a;
                    let ub = (pad as i64 + a as i64 + delta) as usize;
                    let g = cg_planes::link_vector(
                        lat.offset_rest_vec_m[o],
                        ps.u.get(pad + a),
                        ps.u.get(ub),
                    );
                    let e = sub(v[i], v[other]);
                    for c in 0..3 {
                        mag[c] += (ps.a[s] * g[c] * dot(g, e)).abs() + (ps.b[s] * e[c]).abs();
                    }
                };
                let mask = lat.node_mask[i];
                if mask & (1 << o) != 0 {
                    link(i, (i as i64 + delta) as usize);
                }
                if mask & (1 << (lat.slots_per_node() + o)) != 0 {
                    let b = (i as i64 - delta) as usize;
                    link(b, b);
                }
            }
            for c in 0..3 {
                let err = (a32[i][c] - a64[i][c]).abs();
                assert!(
                    err <= 64.0 * unit * mag[c],
                    "node {i}: {} against {} (terms {:e})",
                    a32[i][c],
                    a64[i][c],
                    mag[c]
                );
                worst = worst.max(err / (unit * mag[c]));
            }
        }
        assert!(
            worst > 0.0,
            "the f32 product must round (it is not the f64 one)"
        );
        eprintln!("f32 product: worst error {worst:.2} units of 2^-24 of its terms");
    }
}
