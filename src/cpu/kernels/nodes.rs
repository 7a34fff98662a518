//! CPU twin of `shaders/nodes.wgsl`: per node, gather the incident links
//! (`gather_links` in `common.wgsl`: per offset the forward link minus the backward one),
//! add plate and floor contact on surface nodes (`NodeCtx::contact_force`), the
//! distance and volume tools' reactions, the cells' volume term and gravity, then symplectic Euler
//! `v += h F / m; u += h v`.

use rayon::prelude::*;

use super::cells::CellCorner;
use super::common::{Anchor, cell_gather, plane_friction, plane_penalty};
use crate::cpu::{Bounds, CHUNK, CpuStepper, PAR_MIN, Planes3, Vec3, add};
use crate::model::lattice::SURFACE_BIT;
use crate::model::weights::share;
use crate::model::{Grid, Lattice, Model};

impl CpuStepper {
    /// Kernel 3 over every node, then the constrained nodes' kinematics for the new time.
    pub(crate) fn nodes(&mut self) {
        let n = self.model.lattice.node_count();
        // The planes it writes are taken out while the kernel reads the rest of the state.
        let mut d = std::mem::take(&mut self.disp);
        let mut v = std::mem::take(&mut self.vel);
        let mut anchors = std::mem::take(&mut self.anchors);
        let np = self.model.plane_count();
        let ctx = self.node_ctx();
        // Each chunk's anchors (none without friction).
        let mut anchor_chunks: Vec<&mut [Anchor]> = if anchors.is_empty() {
            Vec::new()
        } else {
            anchors.chunks_mut(CHUNK * np).collect()
        };
        anchor_chunks.resize_with(n.div_ceil(CHUNK), Default::default);
        let chunks =
            d.x.chunks_mut(CHUNK)
                .zip(d.y.chunks_mut(CHUNK))
                .zip(d.z.chunks_mut(CHUNK))
                .zip(v.x.chunks_mut(CHUNK))
                .zip(v.y.chunks_mut(CHUNK))
                .zip(v.z.chunks_mut(CHUNK))
                .zip(anchor_chunks)
                .enumerate()
                .map(|(k, ((((((ux, uy), uz), vx), vy), vz), a))| {
                    (k * CHUNK, [ux, uy, uz, vx, vy, vz], a)
                });
        let bounds = if n * self.model.lattice.slots_per_node().max(1) < PAR_MIN {
            chunks
                .map(|(i0, s, a)| nodes_chunk(&ctx, i0, s, a))
                .fold(Bounds::EMPTY, Bounds::union)
        } else {
            chunks
                .collect::<Vec<_>>()
                .into_par_iter()
                .map(|(i0, s, a)| nodes_chunk(&ctx, i0, s, a))
                .reduce(|| Bounds::EMPTY, Bounds::union)
        };
        self.disp = d;
        self.vel = v;
        self.anchors = anchors;
        self.contact.object_bounds = bounds;
    }

    /// What the node kernel reads, at the current state.
    pub(crate) fn node_ctx(&self) -> NodeCtx<'_> {
        NodeCtx {
            model: &self.model,
            force: &self.force,
            stride: self.stride,
            pad: self.pad,
            mass: &self.mass_kg,
            tool_pos: &self.tool_pos_m,
            tool_vel: &self.tool_vel_m_s,
            extra: (!self.model.contact_tools.is_empty()).then_some(&self.contact.extra),
            anchors: &self.anchors,
            cells: self
                .model
                .grid
                .filter(|_| !self.cells.is_empty())
                .map(|g| (g, self.cells.as_slice())),
        }
    }
}

/// What the node kernel reads.
pub(crate) struct NodeCtx<'a> {
    pub(crate) model: &'a Model,
    pub(crate) force: &'a Planes3,
    pub(crate) stride: usize,
    pub(crate) pad: usize,
    pub(crate) mass: &'a [f64],
    pub(crate) tool_pos: &'a [Vec3],
    pub(crate) tool_vel: &'a [Vec3],
    /// Reactions of the distance and volume tools per node, when the scene has any.
    pub(crate) extra: Option<&'a Planes3>,
    /// Friction anchors, per node per plane (empty without friction).
    pub(crate) anchors: &'a [Anchor],
    /// The volume term's per-corner data ([`super::cells`]), when the scene has one.
    pub(crate) cells: Option<(Grid, &'a [CellCorner])>,
}

impl NodeCtx<'_> {
    /// Plane `t`'s (the plates in order, then the floor) contact on a surface node with
    /// mask `mask` at `pos` (m) moving at `vel` (m/s), its friction anchor `anchor`: the
    /// penalty times the node's share of its face and, with friction, the tangential
    /// force (N, zero without); the depth (m; > 0 in contact) and the anchor for the next
    /// step (the twin of `plane_contact` in common.wgsl).
    pub(crate) fn plane_contact(
        &self,
        t: usize,
        mask: u32,
        pos: Vec3,
        vel: Vec3,
        anchor: Anchor,
    ) -> (Vec3, Vec3, f64, Anchor) {
        let (normal, point, pvel, lambda, mu, bits, friction) = match self.model.plates.get(t) {
            Some(p) => (
                p.normal,
                self.tool_pos[t],
                self.tool_vel[t],
                p.lambda,
                p.mu,
                p.share_bits,
                p.friction,
            ),
            None => {
                let fl = self.model.floor.as_ref().expect("plane t is the floor");
                (
                    fl.normal,
                    fl.point,
                    [0.0; 3],
                    fl.lambda,
                    fl.mu,
                    fl.share_bits,
                    fl.friction,
                )
            }
        };
        let w = share(mask, bits);
        let Some((fp, depth)) = plane_penalty(normal, point, pvel, pos, vel, lambda * w, mu * w)
        else {
            return ([0.0; 3], [0.0; 3], 0.0, [0.0; 4]);
        };
        let Some(fr) = friction else {
            return (fp, [0.0; 3], depth, [0.0; 4]);
        };
        let fn_mag = fp[0] * normal[0] + fp[1] * normal[1] + fp[2] * normal[2];
        let (ft, next) = plane_friction(
            normal,
            point,
            pvel,
            pos,
            vel,
            depth,
            fn_mag,
            lambda * w,
            mu * w,
            fr.coefficient,
            anchor,
        );
        (fp, ft, depth, next)
    }

    /// Contact force on a surface node with node mask `mask` at `pos` (m) moving at `vel`
    /// (m/s), N: each plate's and the floor's contact ([`Self::plane_contact`]). With
    /// friction, `anchors` holds the node's anchor per plane and takes the next step's;
    /// empty otherwise.
    pub(crate) fn contact_force(
        &self,
        mask: u32,
        pos: Vec3,
        vel: Vec3,
        anchors: &mut [Anchor],
    ) -> Vec3 {
        if anchors.is_empty() {
            return self.penalty_force(mask, pos, vel);
        }
        let mut f = [0.0; 3];
        for t in 0..self.model.plane_count() {
            let a = anchors.get(t).copied().unwrap_or([0.0; 4]);
            let (fp, ft, _, next) = self.plane_contact(t, mask, pos, vel, a);
            f = add(add(f, fp), ft);
            if let Some(slot) = anchors.get_mut(t) {
                *slot = next;
            }
        }
        f
    }

    /// The plates' and the floor's penalty on a surface node (no friction: the fast path of
    /// [`Self::contact_force`] for scenes without it), N.
    #[inline]
    fn penalty_force(&self, mask: u32, pos: Vec3, vel: Vec3) -> Vec3 {
        let mut f = [0.0; 3];
        for (t, p) in self.model.plates.iter().enumerate() {
            let w = share(mask, p.share_bits);
            if let Some((fp, _)) = plane_penalty(
                p.normal,
                self.tool_pos[t],
                self.tool_vel[t],
                pos,
                vel,
                p.lambda * w,
                p.mu * w,
            ) {
                f = add(f, fp);
            }
        }
        if let Some(fl) = &self.model.floor {
            let w = share(mask, fl.share_bits);
            if let Some((fp, _)) = plane_penalty(
                fl.normal,
                fl.point,
                [0.0; 3],
                pos,
                vel,
                fl.lambda * w,
                fl.mu * w,
            ) {
                f = add(f, fp);
            }
        }
        f
    }

    /// Node `i`'s anchors (a copy; empty without friction).
    pub(crate) fn anchors_of(&self, i: usize) -> Vec<Anchor> {
        let np = self.model.plane_count();
        if self.anchors.is_empty() {
            Vec::new()
        } else {
            self.anchors[i * np..(i + 1) * np].to_vec()
        }
    }

    /// Total force on node `i` (N), in the kernel's order: per offset the forward link
    /// minus the backward one, then contact (surface nodes), the tools, the volume term, then gravity.
    pub(crate) fn node_force(&self, i: usize, disp: Vec3, vel: Vec3) -> Vec3 {
        let lat = &self.model.lattice;
        let f = lat.slots_per_node();
        let mut acc = [0.0; 3];
        for o in 0..f {
            let fw = o * self.stride + self.pad + i;
            let bw = (fw as i64 - lat.offset_delta[o]) as usize;
            acc = [
                acc[0] + (self.force.x[fw] - self.force.x[bw]),
                acc[1] + (self.force.y[fw] - self.force.y[bw]),
                acc[2] + (self.force.z[fw] - self.force.z[bw]),
            ];
        }
        let mask = lat.node_mask[i];
        if mask & SURFACE_BIT != 0 && self.model.has_contact() {
            let mut a = self.anchors_of(i);
            acc = add(
                acc,
                self.contact_force(mask, add(lat.rest_m[i], disp), vel, &mut a),
            );
        }
        if let Some(extra) = self.extra {
            acc = add(acc, extra.get(i));
        }
        if let Some((grid, cells)) = self.cells {
            acc = add(acc, cell_gather(cells, &grid, lat.grid_index(i as u32)));
        }
        if let Some(g) = self.model.gravity {
            let m = self.mass[i];
            acc = add(acc, [m * g[0], m * g[1], m * g[2]]);
        }
        acc
    }
}

/// [`nodes_chunk_body`] with AVX2 where the processor has it (same IEEE operations);
/// returns the box of the chunk's new node positions (with volume tools; else empty).
fn nodes_chunk(ctx: &NodeCtx, i0: usize, s: [&mut [f64]; 6], anchors: &mut [Anchor]) -> Bounds {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the processor supports AVX2, checked just above.
            return unsafe { nodes_chunk_avx2(ctx, i0, s, anchors) };
        }
    }
    nodes_chunk_body(ctx, i0, s, anchors)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn nodes_chunk_avx2(
    ctx: &NodeCtx,
    i0: usize,
    s: [&mut [f64]; 6],
    anchors: &mut [Anchor],
) -> Bounds {
    nodes_chunk_body(ctx, i0, s, anchors)
}

/// Kernel 3 on nodes `i0..i0 + len`: gather (vectorised over the chunk, plane by plane),
/// then [`node_update`]. Returns the box of the new positions, m (with volume tools; else
/// empty).
#[inline(always)]
fn nodes_chunk_body(
    ctx: &NodeCtx,
    i0: usize,
    s: [&mut [f64]; 6],
    anchors: &mut [Anchor],
) -> Bounds {
    let n = s[0].len();
    let (mut ax, mut ay, mut az) = ([0.0; CHUNK], [0.0; CHUNK], [0.0; CHUNK]);
    let (ax, ay, az) = (&mut ax[..n], &mut ay[..n], &mut az[..n]);
    let lat = &ctx.model.lattice;
    gather_links(lat, ctx.force, ctx.stride, ctx.pad, i0, [ax, ay, az]);
    node_update(ctx, i0, s, anchors, [ax, ay, az])
}

/// Adds to `acc` (N) the link forces `force` (slot planes of `stride` elements, `pad`
/// leading zeros) on the nodes `i0 .. i0 + acc.len()`: per offset the forward link minus
/// the backward one, in offset order (`gather_links` in `common.wgsl`). Inline in every
/// caller's AVX2 build (the node kernel, the implicit right-hand side's gather).
#[inline(always)]
pub(crate) fn gather_links(
    lat: &Lattice,
    force: &Planes3,
    stride: usize,
    pad: usize,
    i0: usize,
    acc: [&mut [f64]; 3],
) {
    let [ax, ay, az] = acc;
    let n = ax.len();
    let (ay, az) = (&mut ay[..n], &mut az[..n]);
    for o in 0..lat.slots_per_node() {
        let fw = o * stride + pad + i0;
        let bw = (fw as i64 - lat.offset_delta[o]) as usize;
        let [fx, fy, fz] = force.run(fw, n);
        let [bx, by, bz] = force.run(bw, n);
        for j in 0..n {
            ax[j] += fx[j] - bx[j];
            ay[j] += fy[j] - by[j];
            az[j] += fz[j] - bz[j];
        }
    }
}

/// The rest of kernel 3 on nodes `i0..i0 + len` (at most `CHUNK`) whose links' forces
/// are gathered in `acc` (N): contact, the tools' reactions, the volume term, gravity,
/// symplectic Euler on `s` (displacements m, velocities m/s; in place). Constrained nodes
/// are integrated too and then overwritten by their prescribed state. Returns the box of
/// the new positions, m (with volume tools; else empty). Inline in every caller's AVX2
/// build ([`nodes_chunk`] and the one-pass step, `links_nodes.rs`).
#[inline(always)]
pub(crate) fn node_update(
    ctx: &NodeCtx,
    i0: usize,
    s: [&mut [f64]; 6],
    anchors: &mut [Anchor],
    acc: [&mut [f64]; 3],
) -> Bounds {
    let [ux, uy, uz, vx, vy, vz] = s;
    let n = ux.len();
    let lat = &ctx.model.lattice;
    let [ax, ay, az] = acc;
    let (ax, ay, az) = (&mut ax[..n], &mut ay[..n], &mut az[..n]);
    if ctx.model.has_contact() {
        let np = ctx.model.plane_count();
        for j in 0..n {
            let i = i0 + j;
            let mask = lat.node_mask[i];
            if mask & SURFACE_BIT != 0 {
                let a = if anchors.is_empty() {
                    &mut []
                } else {
                    &mut anchors[j * np..(j + 1) * np]
                };
                let c = ctx.contact_force(
                    mask,
                    add(lat.rest_m[i], [ux[j], uy[j], uz[j]]),
                    [vx[j], vy[j], vz[j]],
                    a,
                );
                ax[j] += c[0];
                ay[j] += c[1];
                az[j] += c[2];
            }
        }
    }
    if let Some(extra) = ctx.extra {
        let [ex, ey, ez] = extra.run(i0, n);
        for j in 0..n {
            ax[j] += ex[j];
            ay[j] += ey[j];
            az[j] += ez[j];
        }
    }
    if let Some((grid, cells)) = ctx.cells {
        for j in 0..n {
            let c = cell_gather(cells, &grid, lat.grid_index((i0 + j) as u32));
            ax[j] += c[0];
            ay[j] += c[1];
            az[j] += c[2];
        }
    }
    let m = &ctx.mass[i0..i0 + n];
    if let Some(g) = ctx.model.gravity {
        for j in 0..n {
            ax[j] += m[j] * g[0];
            ay[j] += m[j] * g[1];
            az[j] += m[j] * g[2];
        }
    }
    let h = ctx.model.h_s;
    for j in 0..n {
        let w = h / m[j];
        vx[j] += w * ax[j];
        vy[j] += w * ay[j];
        vz[j] += w * az[j];
        ux[j] += h * vx[j];
        uy[j] += h * vy[j];
        uz[j] += h * vz[j];
    }
    // Only the volume tools' skip test needs it (see `voxel_overlap::may_touch`).
    let mut b = Bounds::EMPTY;
    if ctx.extra.is_some() {
        let rest = &lat.rest_m[i0..i0 + n];
        for j in 0..n {
            b.add([rest[j][0] + ux[j], rest[j][1] + uy[j], rest[j][2] + uz[j]]);
        }
    }
    b
}
