//! The explicit step's link kernel and node kernel in one pass over pieces of nodes
//! (CPU only: not a WGSL kernel; the GPU runs `links.wgsl`, then `nodes.wgsl`).
//!
//! The two-pass step stores every link's force on the slot planes (24 bytes per slot
//! written) and the node kernel reads them back from both ends (48 more): about 80 % of
//! what a step moves through memory on a large lattice. Here each piece of nodes
//! evaluates, per offset, the links of the one run that covers its nodes' forward and
//! backward links (a halo of `|delta|` links that the neighbouring piece evaluates too,
//! as the implicit product does, `cg_planes::product_piece`) into a per-thread buffer
//! that stays in cache, gathers them per node forward minus backward in offset order, and
//! moves its nodes ([`node_update`]). What remains in memory is the Voigt extensions
//! (read and written once) and the nodes.
//!
//! Each link is evaluated by the expressions of [`link_row`](super::links) (the shared
//! [`link_state`] and [`link_force`]) and gathered in the same order, so every node's
//! force, position and velocity are the two-pass step's to the last bit. Since a piece
//! reads its neighbours' nodes and extensions while they move, the pass reads the
//! current state and writes the next ([`NextState`]); the two are swapped afterwards.
//! Sampled steps (whose link forces the reductions read), the implicit integrator and a
//! step whose extensions are already current run the two passes.

use rayon::prelude::*;

use super::cg_planes::{gather_difference, halo_runs};
use super::common::Anchor;
use super::links::{RowArgs, link_force, link_state, row_args, run_range};
use super::nodes::{NodeCtx, node_update};
use crate::cpu::simd::avx2_dispatch;
use crate::cpu::{Bounds, CHUNK, CpuStepper, PAR_MIN, Planes3, with_scratch};
use crate::model::weights::share;

/// What a one-pass step writes: the next Voigt extensions (m, the link planes' layout),
/// displacements (m) and velocities (m/s). Allocated on the first one-pass step (a scene
/// that never runs one does not pay for it).
#[derive(Debug, Clone, Default)]
pub(crate) struct NextState {
    pub(crate) ext: Vec<f64>,
    pub(crate) disp: Planes3,
    pub(crate) vel: Planes3,
}

impl CpuStepper {
    /// Kernels 1 and 3 of an unsampled explicit step in one pass (see the module docs);
    /// the stored extensions are advanced from the previous step, as `links(true)` does.
    pub(crate) fn links_nodes(&mut self) {
        let lat = &self.model.lattice;
        let (n, f) = (lat.node_count(), lat.slots_per_node());
        let par = n * f.max(1) >= PAR_MIN;
        let len = self
            .one_pass_piece
            .unwrap_or_else(|| piece_len(n, self.pad, par))
            .clamp(1, n.max(1));
        let mut next = std::mem::take(&mut self.next);
        if next.disp.x.len() != n || next.ext.len() != self.ext.len() {
            next = NextState {
                // Its pads and the slots outside each offset's run are never written:
                // zero, as in `ext`.
                ext: vec![0.0; self.ext.len()],
                disp: Planes3::zeros(n),
                vel: Planes3::zeros(n),
            };
        }
        let mut anchors = std::mem::take(&mut self.anchors);
        let np = self.model.plane_count();
        let (stride, pad) = (self.stride, self.pad);
        let pieces = n.div_ceil(len);
        // Per piece: its slice of each next-extension plane, of the next node state and
        // of the anchors.
        let mut ext_out: Vec<Vec<&mut [f64]>> =
            (0..pieces).map(|_| Vec::with_capacity(f)).collect();
        for plane in next.ext.chunks_mut(stride) {
            for (k, c) in plane[pad..pad + n].chunks_mut(len).enumerate() {
                ext_out[k].push(c);
            }
        }
        let mut anchor_out: Vec<&mut [Anchor]> = if anchors.is_empty() {
            Vec::new()
        } else {
            anchors.chunks_mut(len * np).collect()
        };
        anchor_out.resize_with(pieces, Default::default);
        let (d, v) = (&mut next.disp, &mut next.vel);
        let items: Vec<(usize, PieceOut)> = ext_out
            .into_iter()
            .zip(d.x.chunks_mut(len).zip(d.y.chunks_mut(len)))
            .zip(d.z.chunks_mut(len).zip(v.x.chunks_mut(len)))
            .zip(v.y.chunks_mut(len).zip(v.z.chunks_mut(len)))
            .zip(anchor_out)
            .enumerate()
            .map(|(k, ((((ext, (ux, uy)), (uz, vx)), (vy, vz)), anchors))| {
                let s = [ux, uy, uz, vx, vy, vz];
                (k * len, PieceOut { ext, s, anchors })
            })
            .collect();
        let ctx = self.node_ctx();
        let inp = PassInput {
            ext: &self.ext,
            disp: &self.disp,
            vel: &self.vel,
            not_links: &self.not_links,
            stride,
            pad,
        };
        let run =
            |(i0, out): (usize, PieceOut)| with_scratch(9 * len, |t| piece(&inp, &ctx, i0, out, t));
        let bounds = if par {
            items
                .into_par_iter()
                .map(run)
                .reduce(|| Bounds::EMPTY, Bounds::union)
        } else {
            items
                .into_iter()
                .map(run)
                .fold(Bounds::EMPTY, Bounds::union)
        };
        std::mem::swap(&mut self.ext, &mut next.ext);
        std::mem::swap(&mut self.disp, &mut next.disp);
        std::mem::swap(&mut self.vel, &mut next.vel);
        self.next = next;
        self.anchors = anchors;
        self.contact.object_bounds = bounds;
    }
}

/// Nodes per piece of the one-pass step over `n` nodes whose largest offset reaches
/// `reach` nodes: about `16 reach` (the halo then costs a sixteenth more link evaluations; at
/// 32^3 pieces of `4 reach` nodes made the step 2 % slower, of `reach` 40 %)
/// and at least `CHUNK`; in parallel as many pieces as a multiple of the threads, equal.
/// Per-node results do not depend on it.
pub(crate) fn piece_len(n: usize, reach: usize, par: bool) -> usize {
    let target = CHUNK.max(16 * reach);
    let mut pieces = n.div_ceil(target).max(1);
    if par {
        let threads = rayon::current_num_threads().max(1);
        pieces = pieces.div_ceil(threads) * threads;
    }
    n.div_ceil(pieces).max(1)
}

/// What the pass reads: the current Voigt extensions (m), displacements (m) and
/// velocities (m/s), the slots without a link per offset, the planes' layout.
struct PassInput<'a> {
    ext: &'a [f64],
    disp: &'a Planes3,
    vel: &'a Planes3,
    not_links: &'a [Vec<u32>],
    stride: usize,
    pad: usize,
}

/// One piece's share of the next state: per offset its slots' extensions, its nodes'
/// displacements and velocities (`[ux, uy, uz, vx, vy, vz]`) and anchors.
struct PieceOut<'a> {
    ext: Vec<&'a mut [f64]>,
    s: [&'a mut [f64]; 6],
    anchors: &'a mut [Anchor],
}

avx2_dispatch! {
    /// The pass on the nodes `i0 .. i0 + len`; `t` holds `9 len` elements (the gathered
    /// forces and the link buffer). Returns the box of the new positions, m (with volume
    /// tools; else empty).
    fn piece(inp: &PassInput, ctx: &NodeCtx, i0: usize, out: PieceOut, t: &mut [f64]) -> Bounds {
        let lat = &ctx.model.lattice;
        let PieceOut { mut ext, s, anchors } = out;
        let len = s[0].len();
        let (acc, t) = t.split_at_mut(3 * len);
        acc.fill(0.0);
        let (ax, rest) = acc.split_at_mut(len);
        let (ay, az) = rest.split_at_mut(len);
        let (tx, rest) = t.split_at_mut(2 * len);
        let (ty, tz) = rest.split_at_mut(2 * len);
        for (o, ext_o) in ext.iter_mut().enumerate() {
            let (runs, f0, b0) = halo_runs(i0, len, lat.offset_delta[o]);
            let mut at = 0;
            for (s0, m) in runs {
                if m == 0 {
                    continue;
                }
                let run = Run { o, s0, i0, len };
                let buf = [&mut tx[at..at + m], &mut ty[at..at + m], &mut tz[at..at + m]];
                run_links(inp, ctx, run, ext_o, buf);
                at += m;
            }
            gather_difference(&tx[..at], f0, b0, ax);
            gather_difference(&ty[..at], f0, b0, ay);
            gather_difference(&tz[..at], f0, b0, az);
        }
        let [ux, uy, uz, vx, vy, vz] = s;
        let np = ctx.model.plane_count();
        let mut bounds = Bounds::EMPTY;
        for k in (0..len).step_by(CHUNK) {
            let m = CHUNK.min(len - k);
            let (r, a) = (k..k + m, i0 + k..i0 + k + m);
            ux[r.clone()].copy_from_slice(&inp.disp.x[a.clone()]);
            uy[r.clone()].copy_from_slice(&inp.disp.y[a.clone()]);
            uz[r.clone()].copy_from_slice(&inp.disp.z[a.clone()]);
            vx[r.clone()].copy_from_slice(&inp.vel.x[a.clone()]);
            vy[r.clone()].copy_from_slice(&inp.vel.y[a.clone()]);
            vz[r.clone()].copy_from_slice(&inp.vel.z[a]);
            let an = if anchors.is_empty() {
                &mut []
            } else {
                &mut anchors[k * np..(k + m) * np]
            };
            let s = [
                &mut ux[r.clone()],
                &mut uy[r.clone()],
                &mut uz[r.clone()],
                &mut vx[r.clone()],
                &mut vy[r.clone()],
                &mut vz[r.clone()],
            ];
            let acc = [&mut ax[r.clone()], &mut ay[r.clone()], &mut az[r]];
            bounds = bounds.union(node_update(ctx, i0 + k, s, an, acc));
        }
        bounds
    }
}

/// The links `(s0 .. s0 + m, o)` a piece `i0 .. i0 + len` evaluates into its buffer (`m`
/// its length; `s0` may lie before the first node or `s0 + m` past the last).
#[derive(Clone, Copy)]
struct Run {
    o: usize,
    s0: i64,
    i0: usize,
    len: usize,
}

/// Evaluates the run `q`'s links into `buf` (N, the force on end `a`; zero where a slot
/// is outside the offset's run or holds no link), and writes the next extensions of the
/// ones the piece owns (its nodes' forward links) to `ext_o` (the piece's slice of
/// offset `q.o`'s next plane).
#[inline(always)]
fn run_links(inp: &PassInput, ctx: &NodeCtx, q: Run, ext_o: &mut [f64], buf: [&mut [f64]; 3]) {
    let lat = &ctx.model.lattice;
    let [bx, by, bz] = buf;
    let m = bx.len() as i64;
    let (lo, hi) = run_range(lat.node_count(), lat.offset_delta[q.o]);
    // The slots that are links of the offset's run, then the piece's own among them.
    let vlo = q.s0.max(lo as i64).min(q.s0 + m);
    let vhi = (q.s0 + m).min(hi as i64).max(vlo);
    let olo = (q.i0 as i64).clamp(vlo, vhi);
    let ohi = ((q.i0 + q.len) as i64).clamp(vlo, vhi);
    let at = |a: i64| (a - q.s0) as usize;
    for b in [&mut *bx, &mut *by, &mut *bz] {
        b[..at(vlo)].fill(0.0);
        b[at(vhi)..].fill(0.0);
    }
    let plane = q.o * inp.stride + inp.pad;
    for (a0, a1, own) in [(vlo, olo, false), (olo, ohi, true), (ohi, vhi, false)] {
        if a1 <= a0 {
            continue;
        }
        let (a0u, k) = (a0 as usize, (a1 - a0) as usize);
        let args = row_args(ctx.model, inp.disp, inp.vel, q.o, a0u, k);
        let ext_in = &inp.ext[plane + a0u..plane + a0u + k];
        let (r, fx) = (at(a0)..at(a1), &mut bx[at(a0)..at(a1)]);
        let (fy, fz) = (&mut by[r.clone()], &mut bz[r]);
        if own {
            let e = &mut ext_o[a0u - q.i0..a0u - q.i0 + k];
            link_run::<true>(&args, ext_in, e, [fx, fy, fz]);
        } else {
            link_run::<false>(&args, ext_in, &mut [], [fx, fy, fz]);
        }
    }
    // The slots in the run that hold no link (wrapping around a row or layer).
    let list = &inp.not_links[q.o];
    let first = list.partition_point(|&a| (a as i64) < vlo);
    for &a in list[first..].iter().take_while(|&&a| (a as i64) < vhi) {
        let a = a as i64;
        let j = at(a);
        bx[j] = 0.0;
        by[j] = 0.0;
        bz[j] = 0.0;
        if (olo..ohi).contains(&a) {
            ext_o[(a - q.i0 as i64) as usize] = 0.0;
        }
    }
}

/// Kernel 1 on a contiguous run of links: each link's advanced extension (written to
/// `ext_out` with `OWN`) and force on end `a` (to `f`), by [`link_row`](super::links)'s
/// expressions.
#[inline(always)]
fn link_run<const OWN: bool>(a: &RowArgs, ext_in: &[f64], ext_out: &mut [f64], f: [&mut [f64]; 3]) {
    let [fx, fy, fz] = f;
    let n = fx.len();
    let (fy, fz, ext_in) = (&mut fy[..n], &mut fz[..n], &ext_in[..n]);
    let ext_out = if OWN { &mut ext_out[..n] } else { ext_out };
    let mask = &a.mask[..n];
    let ([uax, uay, uaz], [ubx, uby, ubz]) = (a.ua.map(|p| &p[..n]), a.ub.map(|p| &p[..n]));
    let ([vax, vay, vaz], [vbx, vby, vbz]) = (a.va.map(|p| &p[..n]), a.vb.map(|p| &p[..n]));
    for j in 0..n {
        let (x, ldot, inv, d) = link_state::<true>(
            &a.c,
            a.r,
            a.eps,
            [[uax[j], uay[j], uaz[j]], [ubx[j], uby[j], ubz[j]]],
            [[vax[j], vay[j], vaz[j]], [vbx[j], vby[j], vbz[j]]],
            ext_in[j],
        );
        if OWN {
            ext_out[j] = x;
        }
        let [gx, gy, gz] = link_force(&a.c, ldot, x, share(mask[j], a.bits), inv, d);
        fx[j] = gx;
        fy[j] = gy;
        fz[j] = gz;
    }
}

#[cfg(test)]
mod tests {
    use crate::Stepper;
    use crate::cpu::CpuStepper;

    /// The state's bits after `steps` steps sampled every `every` (each sample's forces
    /// too), run in one pass with pieces of `piece` nodes (`None`: automatic) or, with
    /// `one_pass` off, in two.
    fn run(toml: &str, steps: u64, every: u64, one_pass: bool, piece: Option<usize>) -> Vec<u64> {
        let scene = crate::Scene::from_toml_str(toml, "test").unwrap();
        let mut st = CpuStepper::new(crate::Model::from_scene(&scene).unwrap());
        st.set_one_pass(one_pass);
        st.one_pass_piece = piece;
        let mut out = Vec::new();
        for _ in 0..steps / every {
            st.advance_sampled(every).unwrap();
            for s in st.poll_samples().unwrap() {
                out.extend(s.tool_force_n.iter().flatten().map(|f| f.to_bits()));
            }
        }
        let state = [
            &st.disp.x, &st.disp.y, &st.disp.z, &st.vel.x, &st.vel.y, &st.vel.z,
        ];
        out.extend(state.iter().flat_map(|p| p.iter()).map(|x| x.to_bits()));
        out.extend(st.voigt_extensions_m().iter().map(|x| x.to_bits()));
        out
    }

    /// Checks the one-pass step against the two-pass one, bit for bit, with the given
    /// piece lengths; the motion must be non-trivial (else the test could not fail).
    fn same_bits(name: &str, toml: &str, steps: u64, every: u64, pieces: &[Option<usize>]) {
        let two = run(toml, steps, every, false, None);
        assert!(
            two.iter().any(|&b| f64::from_bits(b).abs() > 1e-9),
            "{name}: nothing moved"
        );
        for &p in pieces {
            let one = run(toml, steps, every, true, p);
            let differ = two.iter().zip(&one).filter(|(a, b)| a != b).count();
            assert_eq!(
                differ, 0,
                "{name}, pieces of {p:?} nodes: {differ} values differ"
            );
            assert_eq!(one.len(), two.len());
        }
    }

    const DEFAULT: &str = include_str!("../../../scenes/default.toml");
    const DOUGH: &str = include_str!("../../../scenes/dough.toml");
    const PRISM: &str = include_str!("../../../scenes/prism.toml");

    /// The plates' contact (default scene), friction anchors and the volume term (dough),
    /// a constraint and a volume tool (prism), on pieces of 1 node (every offset two runs),
    /// 7, 100 and the automatic length (one piece here).
    #[test]
    fn one_pass_is_the_two_pass_step_bit_for_bit() {
        let pieces = [None, Some(1), Some(7), Some(100)];
        same_bits("default", DEFAULT, 400, 10, &pieces);
        same_bits("dough", DOUGH, 400, 10, &pieces);
        same_bits("prism", PRISM, 400, 10, &pieces);
    }

    /// The parallel path (12^3 cells: 28 561 slots), with gravity, and the face and axis
    /// neighbourhoods and a flat lattice (no divisions along one axis).
    #[test]
    fn one_pass_is_bit_identical_in_parallel_and_on_other_lattices() {
        let fine = DEFAULT
            .replace("divisions = [10, 5, 7]", "divisions = [12, 12, 12]")
            .replace("dt = 1e-4", "dt = 2e-5")
            .replace("gravity = false", "gravity = [0.0, 0.0, -9.81]");
        same_bits(
            "12^3 with gravity",
            &fine,
            200,
            50,
            &[None, Some(300), Some(1000)],
        );
        for nb in ["face", "axis"] {
            let t = DEFAULT.replace("neighbours = \"full\"", &format!("neighbours = \"{nb}\""));
            same_bits(nb, &t, 300, 10, &[None, Some(5)]);
        }
        let flat = DEFAULT.replace("divisions = [10, 5, 7]", "divisions = [10, 0, 7]");
        same_bits("flat", &flat, 300, 10, &[None, Some(9)]);
    }

    /// Pieces: at least `CHUNK` and about 16 reaches; a multiple of the threads in
    /// parallel; they cover the nodes.
    #[test]
    fn piece_lengths_cover_the_nodes() {
        for (n, reach) in [
            (1, 0),
            (528, 78),
            (3_465, 253),
            (32_768, 1_057),
            (100_000, 3_000),
        ] {
            for par in [false, true] {
                let len = super::piece_len(n, reach, par);
                assert!(len >= 1 && len * n.div_ceil(len) >= n);
                if !par {
                    assert!(len >= super::CHUNK.min(n), "{n} {reach}: {len}");
                } else if n >= rayon::current_num_threads() {
                    let t = rayon::current_num_threads();
                    assert_eq!(n.div_ceil(len) % t, 0, "{n} {reach} {len}");
                }
            }
        }
    }
}
