//! The CPU reference stepper: f64, multi-threaded with rayon, deterministic.
//!
//! One step from `t_n` to `t_n + h` runs the same kernels, in the same order, as the GPU
//! path (`shaders/`):
//!
//! 1. [`link_row`] (`links.wgsl`): per link slot, the length rate `dl/dt` from the end
//!    velocities (symplectic Euler's velocities: those of the step that ended at `t_n`),
//!    the exact update of the Voigt extension over that step (equation 3, in place), and
//!    the tension at `t_n`, stored as the force on end `a`.
//! 2. On a sampled step, [`CpuStepper::sample_now`] (`sample_nodes.wgsl`, `health.wgsl`,
//!    `reduce.wgsl`): tool forces, constraint reactions and health at `t_n`.
//! 3. [`nodes_chunk`] (`nodes.wgsl`): per node, gather the incident links (per offset, the
//!    forward link minus the backward one), add contact on surface nodes and gravity,
//!    then symplectic Euler `v += h F / m; u += h v`; then constrained nodes take their
//!    prescribed state for `t_n + h`.
//!
//! With `integrator = "implicit"`, kernel 3 is replaced by the backward-Euler solve of
//! `implicit.rs` (predicted link forces, conjugate gradients, update), the same kernels as
//! the GPU's `implicit_*` and `cg_*`.
//!
//! Layout (structure of arrays, for SIMD): displacements and velocities are one plane per
//! component; link state is one plane per forward offset `o` (node-major within it), with
//! `pad` zeros in front so that backward reads never leave the plane. Slots without a link
//! keep a zero force forever, so the gather needs no masks. Every sum has a fixed order, so
//! the result is bit-identical whatever the thread count. Nodes store their displacement
//! from the rest position, as the f32 GPU path does.

mod implicit;

pub use implicit::SolveStats;

use std::collections::VecDeque;

use rayon::prelude::*;

use glam::DVec3;

use crate::contact::distance::DistanceProxy;
use crate::contact::geom::NodeField;
use crate::contact::volume::{self, VolumeState};
use crate::contact::{ContactResult, ToolPose, plane_penalty};
use crate::error::{Error, Result};
use crate::model::lattice::SURFACE_BIT;
use crate::model::{ContactKind, LinkCoeffs, Model, ToolSlot};
use crate::stepper::{HealthLimits, Sample, Stepper, ToolState};

type Vec3 = [f64; 3];

/// Nodes per work item of the node kernel (and rows are grouped to about this many
/// slots per work item in the link kernel).
const CHUNK: usize = 1024;
/// Lattices with fewer link slots than this run on the calling thread: below it rayon's
/// fork-join costs more than it saves.
const PAR_MIN: usize = 16384;
/// Steps between divergence checks inside [`Stepper::advance`].
const CHECK_EVERY: u64 = 16;

/// Three planes of f64, one per component.
#[derive(Debug, Clone, PartialEq)]
struct Planes3 {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
}

impl Planes3 {
    fn zeros(n: usize) -> Self {
        Planes3 {
            x: vec![0.0; n],
            y: vec![0.0; n],
            z: vec![0.0; n],
        }
    }

    #[inline]
    fn get(&self, i: usize) -> Vec3 {
        [self.x[i], self.y[i], self.z[i]]
    }

    /// The three components of elements `i..i + len`.
    #[inline]
    fn run(&self, i: usize, len: usize) -> [&[f64]; 3] {
        [
            &self.x[i..i + len],
            &self.y[i..i + len],
            &self.z[i..i + len],
        ]
    }

    #[inline]
    fn set(&mut self, i: usize, v: Vec3) {
        self.x[i] = v[0];
        self.y[i] = v[1];
        self.z[i] = v[2];
    }
}

/// The CPU reference stepper.
#[derive(Debug, Clone)]
pub struct CpuStepper {
    model: Model,
    /// Displacement of each node from its rest position, m.
    disp: Planes3,
    /// Velocity of each node, m/s.
    vel: Planes3,
    /// Voigt extension `l_v - L` per link slot, m; plane `o` starts at `o * stride`.
    ext: Vec<f64>,
    /// Force of each link slot on its end `a`, N (end `b` gets the opposite); same layout.
    force: Planes3,
    /// Distance between link planes: `pad + nodes + pad`.
    stride: usize,
    /// Zero slots on each side of a plane: the largest offset's node-index difference
    /// (positive or negative), so that backward reads stay inside the plane.
    pad: usize,
    /// Per offset, the nodes inside its run whose slot holds no link.
    not_links: Vec<Vec<u32>>,
    /// Node mass, kg.
    mass_kg: Vec<f64>,
    /// Plate positions (m) and velocities (m/s) at the current time.
    tool_pos_m: Vec<Vec3>,
    tool_vel_m_s: Vec<Vec3>,
    /// Externally set poses, in scene tool order.
    tool_override: Vec<Option<ToolState>>,
    /// Distance and volume tools' state.
    contact: CpuContact,
    step: u64,
    /// Link forces hold the forces at the current time.
    forces_current: bool,
    /// The stored Voigt extensions are those of the current time already (after a sample
    /// without a step, or `set_state`), not of the previous step.
    ext_current: bool,
    latest: Option<Sample>,
    pending: VecDeque<Sample>,
    limits: HealthLimits,
    /// The implicit integrator's work space (`None` with the symplectic one).
    implicit: Option<implicit::Implicit>,
}

impl CpuStepper {
    /// A stepper at rest at t = 0.
    pub fn new(model: Model) -> CpuStepper {
        let n = model.lattice.node_count();
        let f = model.lattice.slots_per_node();
        let pad = model
            .lattice
            .offset_delta
            .iter()
            .map(|&d| d.unsigned_abs() as usize)
            .max()
            .unwrap_or(0);
        let stride = pad + n + pad;
        let tools = model.plates.len();
        let contact = CpuContact::new(&model);
        let extent = model.lattice.extent_m();
        let lat = &model.lattice;
        let not_links = (0..f)
            .map(|o| {
                let (lo, hi) = run_range(n, lat.offset_delta[o]);
                (lo..hi)
                    .filter(|&a| lat.node_mask[a] & (1 << o) == 0)
                    .map(|a| a as u32)
                    .collect()
            })
            .collect();
        let mut s = CpuStepper {
            not_links,
            disp: Planes3::zeros(n),
            vel: Planes3::zeros(n),
            ext: vec![0.0; f * stride],
            force: Planes3::zeros(f * stride),
            stride,
            pad,
            mass_kg: model.lattice.mass_kg.clone(),
            tool_pos_m: vec![[0.0; 3]; tools],
            tool_vel_m_s: vec![[0.0; 3]; tools],
            tool_override: vec![None; model.tool_count()],
            contact,
            step: 0,
            forces_current: false,
            ext_current: true,
            latest: None,
            pending: VecDeque::new(),
            limits: HealthLimits::new(extent, model.h_s),
            implicit: model
                .integrator
                .is_implicit()
                .then(|| implicit::Implicit::new(n, n * f)),
            model,
        };
        s.constraint_kinematics();
        s
    }

    /// Index of slot `(a, o)` in the link planes.
    #[inline]
    fn slot(&self, a: usize, o: usize) -> usize {
        o * self.stride + self.pad + a
    }

    /// Node displacements from rest, m.
    pub fn displacements_m(&self) -> Vec<Vec3> {
        (0..self.model.lattice.node_count())
            .map(|i| self.disp.get(i))
            .collect()
    }

    /// Voigt extensions `l_v - L` in slot order `a * F + o` (see
    /// [`crate::model::Lattice`]), m; empty slots are 0. After [`Stepper::sample`] they are
    /// those of the current time; after [`Stepper::advance`], those of the step before (a
    /// link's extension is brought up to date at the start of the next step).
    pub fn voigt_extensions_m(&self) -> Vec<f64> {
        let f = self.model.lattice.slots_per_node();
        (0..self.model.lattice.node_count() * f)
            .map(|s| self.ext[self.slot(s / f.max(1), s % f.max(1))])
            .collect()
    }

    /// Sets the full state: displacements (m), velocities (m/s) and Voigt extensions (m,
    /// one per link slot in slot order `a * F + o`). Constrained nodes keep their
    /// prescribed state.
    pub fn set_state(&mut self, disp_m: &[Vec3], vel_m_s: &[Vec3], voigt_ext_m: &[f64]) {
        let f = self.model.lattice.slots_per_node();
        for i in 0..self.model.lattice.node_count() {
            self.disp.set(i, disp_m[i]);
            self.vel.set(i, vel_m_s[i]);
            for o in 0..f {
                let s = self.slot(i, o);
                self.ext[s] = voigt_ext_m[i * f + o];
            }
        }
        self.constraint_kinematics();
        self.forces_current = false;
        self.ext_current = true;
        self.contact.max_disp_m = disp_m
            .iter()
            .map(|u| (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt())
            .fold(0.0, f64::max);
    }

    /// Constrained nodes' prescribed displacements count towards the largest displacement
    /// (the node kernel integrated them before they were overwritten).
    fn note_constraint_reach(&mut self) {
        if self.model.contact_tools.is_empty() {
            return;
        }
        let t = self.time_s();
        for c in &self.model.constraints {
            let d = c.track.at(t);
            let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            self.contact.max_disp_m = self.contact.max_disp_m.max(r);
        }
    }

    /// Kinetic energy plus the energy stored in the Voigt springs, J.
    pub fn mechanical_energy_j(&self) -> f64 {
        let ke: f64 = (0..self.mass_kg.len())
            .map(|i| {
                let v = self.vel.get(i);
                0.5 * self.mass_kg[i] * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
            })
            .sum();
        let pe: f64 = self
            .ext
            .iter()
            .map(|x| 0.5 * self.model.params.k * x * x)
            .sum();
        ke + pe
    }

    /// Total linear momentum, kg*m/s.
    pub fn momentum_kg_m_s(&self) -> Vec3 {
        let mut p = [0.0; 3];
        for i in 0..self.mass_kg.len() {
            let v = self.vel.get(i);
            for a in 0..3 {
                p[a] += self.mass_kg[i] * v[a];
            }
        }
        p
    }

    /// Constrained nodes take their prescribed displacement at the current time and, as
    /// symplectic Euler's velocities mean, the chord velocity over the step that brought
    /// them there.
    fn constraint_kinematics(&mut self) {
        let t = self.time_s();
        let h = self.model.h_s;
        for c in &self.model.constraints {
            let d = c.track.at(t);
            let v = c.track.chord_velocity(t - h, h);
            for &n in &c.nodes {
                self.disp.set(n as usize, d);
                self.vel.set(n as usize, v);
            }
        }
    }

    /// Tools take their pose at the current time (or the externally set one).
    fn tool_kinematics(&mut self) {
        let t = self.time_s();
        let h = self.model.h_s;
        for (k, slot) in self.model.tool_slots.iter().enumerate() {
            let over = self.tool_override[k];
            match *slot {
                ToolSlot::Plate(i) => {
                    let p = &self.model.plates[i];
                    let (pos, vel) = match over {
                        Some(s) => (s.position_at(t), s.velocity_m_s),
                        None => (p.track.at(t), p.track.chord_velocity(t - h, h)),
                    };
                    self.tool_pos_m[i] = pos;
                    self.tool_vel_m_s[i] = vel;
                }
                ToolSlot::Contact(i) => {
                    let mut pose = self.model.contact_tools[i].pose_at(t, h);
                    if let Some(s) = over {
                        pose.position_m = DVec3::from_array(s.position_at(t));
                        pose.velocity_m_s = DVec3::from_array(s.velocity_m_s);
                    }
                    self.contact.poses[i] = pose;
                }
            }
        }
    }

    /// The distance and volume tools' contact at the current time (the CPU twin of
    /// `voxel_overlap.wgsl` and `contact_force.wgsl`): results per tool, and the reactions
    /// spread over the nodes in `contact.extra`, tool by tool.
    fn contact_eval(&mut self) {
        if self.model.contact_tools.is_empty() {
            return;
        }
        let c = &mut self.contact;
        for &n in &c.extra_touched {
            c.extra.set(n as usize, [0.0; 3]);
        }
        c.extra_touched.clear();
        let Some(grid) = self.model.grid else {
            return;
        };
        let field = CpuField {
            rest: &self.model.lattice.rest_m,
            disp: &self.disp,
            vel: &self.vel,
        };
        for (j, tool) in self.model.contact_tools.iter().enumerate() {
            let pose = c.poses[j];
            c.results[j] = ContactResult::default();
            match &tool.kind {
                ContactKind::Distance => {
                    let Some(hit) = c.proxies[j].update(&grid, &field, pose.position_m) else {
                        continue;
                    };
                    let f = hit.force_on_object_n(&field, pose.velocity_m_s, tool.lambda, tool.mu);
                    for k in 0..4 {
                        c.add_extra(hit.corners[k], hit.weights[k] * f);
                    }
                    c.results[j] = ContactResult {
                        force_on_object_n: f,
                        penetration: hit.depth_m,
                        point_m: Some(hit.surface_point_m),
                    };
                }
                ContactKind::Volume(vox) => {
                    let bounds = volume::world_bounds(tool.shape.half_extents_m(), &pose);
                    let sums = if volume::may_touch(&grid, bounds, c.max_disp_m) {
                        volume::voxel_pass(
                            &grid,
                            &field,
                            vox,
                            &pose,
                            c.max_disp_m,
                            &mut c.node_w,
                            &mut c.touched,
                        )
                    } else {
                        Default::default()
                    };
                    let hit = c.vstates[j].finalize(
                        &grid,
                        &field,
                        vox,
                        &pose,
                        &sums,
                        tool.lambda,
                        tool.mu,
                    );
                    let touched = std::mem::take(&mut c.touched);
                    for &n in &touched {
                        let w = std::mem::take(&mut c.node_w[n as usize]);
                        if let Some(h) = &hit {
                            c.add_extra(n as usize, w * h.per_voxel_n);
                        }
                    }
                    c.touched = touched;
                    c.touched.clear();
                    if let Some(h) = hit {
                        c.results[j] = ContactResult {
                            force_on_object_n: h.force_on_object_n,
                            penetration: h.volume_m3,
                            point_m: Some(h.centroid_m),
                        };
                    }
                }
            }
        }
    }

    /// Evaluates the distance and volume tools' contact at the current state, as every step
    /// does (for benchmarks of the contact alone; the state does not change, a distance
    /// tool's proxy keeps its face).
    pub fn evaluate_contact(&mut self) {
        self.tool_kinematics();
        self.contact_eval();
    }

    /// The latest contact results of the distance and volume tools, in their order.
    pub fn contact_results(&self) -> &[ContactResult] {
        &self.contact.results
    }

    /// The contact force each node receives from the distance and volume tools, N.
    pub fn contact_node_forces_n(&self) -> Vec<Vec3> {
        (0..self.model.lattice.node_count())
            .map(|i| {
                if self.contact.extra.x.is_empty() {
                    [0.0; 3]
                } else {
                    self.contact.extra.get(i)
                }
            })
            .collect()
    }

    /// Kernel 1 over every link plane; `advance` first brings the stored Voigt extensions
    /// from the previous step to the current one (see [`link_row`]).
    ///
    /// Plane `o` is processed as one contiguous run over every node `a` whose `a + delta`
    /// is a node index (long runs vectorise); the few slots in it that are not links
    /// (wrapping around a row or layer) are zeroed afterwards.
    fn links(&mut self, advance: bool) {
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
        let run = |(o, a0, out): (usize, usize, LinkOut)| {
            let len = out.ext.len();
            ctx.run(
                o,
                a0,
                advance,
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
                out.fx[j] = 0.0;
                out.fy[j] = 0.0;
                out.fz[j] = 0.0;
            }
        };
        if n * f < PAR_MIN {
            items.into_iter().for_each(run);
        } else {
            items.into_par_iter().for_each(run);
        }
    }

    /// Kernel 3 over every node, then the constrained nodes' kinematics for the new time.
    fn nodes(&mut self) {
        let n = self.model.lattice.node_count();
        let ctx = NodeCtx {
            model: &self.model,
            force: &self.force,
            stride: self.stride,
            pad: self.pad,
            mass: &self.mass_kg,
            tool_pos: &self.tool_pos_m,
            tool_vel: &self.tool_vel_m_s,
            extra: (!self.model.contact_tools.is_empty()).then_some(&self.contact.extra),
        };
        let d = &mut self.disp;
        let v = &mut self.vel;
        let chunks =
            d.x.chunks_mut(CHUNK)
                .zip(d.y.chunks_mut(CHUNK))
                .zip(d.z.chunks_mut(CHUNK))
                .zip(v.x.chunks_mut(CHUNK))
                .zip(v.y.chunks_mut(CHUNK))
                .zip(v.z.chunks_mut(CHUNK))
                .enumerate()
                .map(|(k, (((((ux, uy), uz), vx), vy), vz))| (k * CHUNK, [ux, uy, uz, vx, vy, vz]));
        let max_u2 = if n * self.model.lattice.slots_per_node().max(1) < PAR_MIN {
            chunks
                .map(|(i0, s)| nodes_chunk(&ctx, i0, s))
                .fold(0.0, f64::max)
        } else {
            chunks
                .collect::<Vec<_>>()
                .into_par_iter()
                .map(|(i0, s)| nodes_chunk(&ctx, i0, s))
                .reduce(|| 0.0, f64::max)
        };
        self.contact.max_disp_m = max_u2.sqrt();
    }

    /// One full step; with `sample`, the forces at the step's start are queued.
    fn step_once(&mut self, sample: bool) -> Result<()> {
        self.tool_kinematics();
        self.links(!self.ext_current);
        self.ext_current = false;
        self.contact_eval();
        if sample {
            self.sample_now()?;
        }
        if self.implicit.is_some() {
            self.implicit_nodes();
        } else {
            self.nodes();
        }
        self.step += 1;
        self.forces_current = false;
        self.constraint_kinematics();
        self.note_constraint_reach();
        Ok(())
    }

    /// Kernel 2 (sampled steps): tool forces summed over the surface nodes in ascending
    /// order, constraint reactions summed over their nodes, and health; the link planes
    /// must hold the forces at the current time.
    fn sample_now(&mut self) -> Result<()> {
        let lat = &self.model.lattice;
        let mut s = Sample {
            time_s: self.time_s(),
            step: self.step,
            ..Sample::default()
        };
        let mut plate_force = Vec::with_capacity(self.model.plates.len());
        for (ti, p) in self.model.plates.iter().enumerate() {
            let mut total = [0.0; 3];
            let mut deepest = 0.0f64;
            for &n in &lat.surface {
                let i = n as usize;
                let pos = add(lat.rest_m[i], self.disp.get(i));
                if let Some((f, depth)) = plane_penalty(
                    p.normal,
                    self.tool_pos_m[ti],
                    self.tool_vel_m_s[ti],
                    pos,
                    self.vel.get(i),
                    p.lambda,
                    p.mu,
                ) {
                    total = add(total, f);
                    deepest = deepest.max(depth);
                }
            }
            plate_force.push(([-total[0], -total[1], -total[2]], deepest));
        }
        for slot in &self.model.tool_slots {
            let (f, pen, point) = match *slot {
                ToolSlot::Plate(i) => (plate_force[i].0, plate_force[i].1, None),
                ToolSlot::Contact(i) => {
                    let r = &self.contact.results[i];
                    (
                        (-r.force_on_object_n).to_array(),
                        r.penetration,
                        r.point_m.map(|p| p.to_array()),
                    )
                }
            };
            s.tool_force_n.push(f);
            s.tool_penetration.push(pen);
            s.tool_point_m.push(point);
        }
        let ctx = NodeCtx {
            model: &self.model,
            force: &self.force,
            stride: self.stride,
            pad: self.pad,
            mass: &self.mass_kg,
            tool_pos: &self.tool_pos_m,
            tool_vel: &self.tool_vel_m_s,
            extra: (!self.model.contact_tools.is_empty()).then_some(&self.contact.extra),
        };
        for c in &self.model.constraints {
            let mut f = [0.0; 3];
            for &n in &c.nodes {
                let i = n as usize;
                f = add(f, ctx.node_force(i, self.disp.get(i), self.vel.get(i)));
            }
            s.constraint_force_n.push(f);
        }
        (s.max_displacement_m, s.max_speed_m_s) = self.health();
        self.limits.check(&s)?;
        self.latest = Some(s.clone());
        self.pending.push_back(s);
        Ok(())
    }

    /// Largest displacement (m) and speed (m/s) over the nodes; infinite if any is not
    /// finite.
    fn health(&self) -> (f64, f64) {
        let fin = |x: f64| if x.is_finite() { x } else { f64::INFINITY };
        let mut worst = (0.0f64, 0.0f64);
        for i in 0..self.mass_kg.len() {
            let (u, v) = (self.disp.get(i), self.vel.get(i));
            let u2 = u[0] * u[0] + u[1] * u[1] + u[2] * u[2];
            let v2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
            worst = (worst.0.max(fin(u2)), worst.1.max(fin(v2)));
        }
        (worst.0.sqrt(), worst.1.sqrt())
    }

    /// Checks that the state is finite and bounded.
    fn check(&self) -> Result<()> {
        let (d, v) = self.health();
        let probe = Sample {
            time_s: self.time_s(),
            step: self.step,
            max_displacement_m: d,
            max_speed_m_s: v,
            ..Sample::default()
        };
        self.limits.check(&probe)?;
        if self.ext.iter().any(|x| !x.is_finite()) {
            return Err(Error::Diverged {
                step: self.step,
                time_s: self.time_s(),
                what: "a link's internal state became non-finite".into(),
                dt_s: self.model.h_s,
            });
        }
        Ok(())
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
    /// Kernel 1 on the slots `(a0 .. a0 + out.len(), o)`.
    fn run(&self, o: usize, a0: usize, advance: bool, out: LinkOut) {
        let lat = &self.model.lattice;
        let len = out.ext.len();
        let b0 = (a0 as i64 + lat.offset_delta[o]) as usize;
        let args = RowArgs {
            c: self.model.coeffs,
            r: lat.offset_rest_vec_m[o],
            eps: 1e-12 * lat.offset_rest_len_m[o],
            ua: self.disp.run(a0, len),
            ub: self.disp.run(b0, len),
            va: self.vel.run(a0, len),
            vb: self.vel.run(b0, len),
        };
        link_row_dispatch(&args, out, advance);
    }
}

/// The nodes `a` with `0 <= a + delta < n`: `lo..hi`.
fn run_range(n: usize, delta: i64) -> (usize, usize) {
    let lo = (-delta).max(0) as usize;
    let hi = (n as i64 - delta.max(0)).max(lo as i64) as usize;
    (lo.min(hi), hi)
}

/// Inputs of one contiguous run of links along one offset.
struct RowArgs<'a> {
    c: LinkCoeffs,
    r: Vec3,
    eps: f64,
    ua: [&'a [f64]; 3],
    ub: [&'a [f64]; 3],
    va: [&'a [f64]; 3],
    vb: [&'a [f64]; 3],
}

/// Runs [`link_row`] with AVX2 where the processor has it (the arithmetic is the same
/// IEEE operations either way, so results do not depend on it).
fn link_row_dispatch(a: &RowArgs, out: LinkOut, advance: bool) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the processor supports AVX2, checked just above.
            unsafe {
                if advance {
                    link_row_avx2::<true>(a, out)
                } else {
                    link_row_avx2::<false>(a, out)
                }
            }
            return;
        }
    }
    if advance {
        link_row::<true>(a, out)
    } else {
        link_row::<false>(a, out)
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn link_row_avx2<const ADVANCE: bool>(a: &RowArgs, out: LinkOut) {
    link_row::<ADVANCE>(a, out)
}

/// Kernel 1 for a contiguous run: the link from `a` to `b`, its rest vector plus the
/// displacement difference, the length rate along it, the tension (equation 2 with
/// equation 3 eliminated) as a force on end `a`, and the exact Voigt update. A link
/// collapsed to (almost) zero length has no direction and carries no force.
#[inline(always)]
fn link_row<const ADVANCE: bool>(a: &RowArgs, out: LinkOut) {
    let n = out.ext.len();
    let (c, r, eps) = (a.c, a.r, a.eps);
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
        let dx = r[0] + (ubx[j] - uax[j]);
        let dy = r[1] + (uby[j] - uay[j]);
        let dz = r[2] + (ubz[j] - uaz[j]);
        let len = (dx * dx + dy * dy + dz * dz).sqrt();
        // Branch-free (so that it vectorises): 1 / len, or 0 for a collapsed link.
        let inv = ((len > eps) as u8 as f64) / len.max(eps);
        let ldot = ((vbx[j] - vax[j]) * dx + (vby[j] - vay[j]) * dy + (vbz[j] - vaz[j]) * dz) * inv;
        // The stored extension is the one at the previous step; advance it over that step
        // with the rate that actually happened (the velocities that moved the nodes to
        // their current positions), so that it tracks the geometry.
        let x = if ADVANCE {
            let x = c.x_keep * ext[j] + c.x_rate * ldot;
            ext[j] = x;
            x
        } else {
            ext[j]
        };
        let tension = c.t_rate * ldot + c.t_ext * x;
        let t = tension * inv;
        fx[j] = t * dx;
        fy[j] = t * dy;
        fz[j] = t * dz;
    }
}

/// What the node kernel reads.
struct NodeCtx<'a> {
    model: &'a Model,
    force: &'a Planes3,
    stride: usize,
    pad: usize,
    mass: &'a [f64],
    tool_pos: &'a [Vec3],
    tool_vel: &'a [Vec3],
    /// Reactions of the distance and volume tools per node, when the scene has any.
    extra: Option<&'a Planes3>,
}

impl NodeCtx<'_> {
    /// Contact force on a surface node at `pos` (m) moving at `vel` (m/s), N.
    fn contact(&self, pos: Vec3, vel: Vec3) -> Vec3 {
        let mut f = [0.0; 3];
        for (t, p) in self.model.plates.iter().enumerate() {
            if let Some((fp, _)) = plane_penalty(
                p.normal,
                self.tool_pos[t],
                self.tool_vel[t],
                pos,
                vel,
                p.lambda,
                p.mu,
            ) {
                f = add(f, fp);
            }
        }
        if let Some(fl) = &self.model.floor
            && let Some((fp, _)) =
                plane_penalty(fl.normal, fl.point, [0.0; 3], pos, vel, fl.lambda, fl.mu)
        {
            f = add(f, fp);
        }
        f
    }

    /// Total force on node `i` (N), in the kernel's order: per offset the forward link
    /// minus the backward one, then contact (surface nodes), then gravity.
    fn node_force(&self, i: usize, disp: Vec3, vel: Vec3) -> Vec3 {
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
        if lat.node_mask[i] & SURFACE_BIT != 0 && self.model.has_contact() {
            acc = add(acc, self.contact(add(lat.rest_m[i], disp), vel));
        }
        if let Some(extra) = self.extra {
            acc = add(acc, extra.get(i));
        }
        if let Some(g) = self.model.gravity {
            let m = self.mass[i];
            acc = add(acc, [m * g[0], m * g[1], m * g[2]]);
        }
        acc
    }
}

/// [`nodes_chunk_body`] with AVX2 where the processor has it (same IEEE operations);
/// returns the chunk's largest squared displacement, m^2.
fn nodes_chunk(ctx: &NodeCtx, i0: usize, s: [&mut [f64]; 6]) -> f64 {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the processor supports AVX2, checked just above.
            return unsafe { nodes_chunk_avx2(ctx, i0, s) };
        }
    }
    nodes_chunk_body(ctx, i0, s)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn nodes_chunk_avx2(ctx: &NodeCtx, i0: usize, s: [&mut [f64]; 6]) -> f64 {
    nodes_chunk_body(ctx, i0, s)
}

/// Kernel 3 on nodes `i0..i0 + len`: gather (vectorised over the chunk, plane by plane),
/// contact, gravity, symplectic Euler. Constrained nodes are integrated too and then
/// overwritten by their prescribed state. Returns the largest squared displacement, m^2.
#[inline(always)]
fn nodes_chunk_body(ctx: &NodeCtx, i0: usize, s: [&mut [f64]; 6]) -> f64 {
    let [ux, uy, uz, vx, vy, vz] = s;
    let n = ux.len();
    let lat = &ctx.model.lattice;
    let f = lat.slots_per_node();
    let (mut ax, mut ay, mut az) = ([0.0; CHUNK], [0.0; CHUNK], [0.0; CHUNK]);
    let (ax, ay, az) = (&mut ax[..n], &mut ay[..n], &mut az[..n]);
    for o in 0..f {
        let fw = o * ctx.stride + ctx.pad + i0;
        let bw = (fw as i64 - lat.offset_delta[o]) as usize;
        let [fx, fy, fz] = ctx.force.run(fw, n);
        let [bx, by, bz] = ctx.force.run(bw, n);
        for j in 0..n {
            ax[j] += fx[j] - bx[j];
            ay[j] += fy[j] - by[j];
            az[j] += fz[j] - bz[j];
        }
    }
    if ctx.model.has_contact() {
        for j in 0..n {
            let i = i0 + j;
            if lat.node_mask[i] & SURFACE_BIT != 0 {
                let c = ctx.contact(
                    add(lat.rest_m[i], [ux[j], uy[j], uz[j]]),
                    [vx[j], vy[j], vz[j]],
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
    // Only the volume tools' skip test needs it (see `volume::may_touch`).
    let mut max_u2 = 0.0f64;
    if ctx.extra.is_some() {
        for j in 0..n {
            max_u2 = max_u2.max(ux[j] * ux[j] + uy[j] * uy[j] + uz[j] * uz[j]);
        }
    }
    max_u2
}

#[inline]
fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// The deformed lattice as the contact code sees it.
struct CpuField<'a> {
    rest: &'a [Vec3],
    disp: &'a Planes3,
    vel: &'a Planes3,
}

impl NodeField for CpuField<'_> {
    #[inline]
    fn pos(&self, i: usize) -> DVec3 {
        DVec3::from_array(self.rest[i]) + DVec3::from_array(self.disp.get(i))
    }

    #[inline]
    fn vel(&self, i: usize) -> DVec3 {
        DVec3::from_array(self.vel.get(i))
    }
}

/// State of the distance and volume tools on the CPU.
#[derive(Debug, Clone)]
struct CpuContact {
    /// Pose of each contact tool at the current time.
    poses: Vec<ToolPose>,
    proxies: Vec<DistanceProxy>,
    vstates: Vec<VolumeState>,
    results: Vec<ContactResult>,
    /// Contact force on each node from these tools, N (dense; zero but where touched).
    extra: Planes3,
    extra_touched: Vec<u32>,
    /// Per node, the sum of the current volume tool's voxel weights.
    node_w: Vec<f64>,
    touched: Vec<u32>,
    /// Largest node displacement from rest, m (after the last step).
    max_disp_m: f64,
}

impl CpuContact {
    fn new(model: &Model) -> CpuContact {
        let nt = model.contact_tools.len();
        let n = if nt > 0 {
            model.lattice.node_count()
        } else {
            0
        };
        CpuContact {
            poses: model
                .contact_tools
                .iter()
                .map(|t| t.pose_at(0.0, model.h_s))
                .collect(),
            proxies: vec![DistanceProxy::default(); nt],
            vstates: vec![VolumeState::default(); nt],
            results: vec![ContactResult::default(); nt],
            extra: Planes3::zeros(n),
            extra_touched: Vec::new(),
            node_w: vec![0.0; n],
            touched: Vec::new(),
            max_disp_m: 0.0,
        }
    }

    fn add_extra(&mut self, n: usize, f: DVec3) {
        let old = self.extra.get(n);
        if old == [0.0; 3] {
            self.extra_touched.push(n as u32);
        }
        self.extra
            .set(n, [old[0] + f.x, old[1] + f.y, old[2] + f.z]);
    }
}

impl Stepper for CpuStepper {
    fn backend_name(&self) -> String {
        format!("cpu (f64, {} threads)", rayon::current_num_threads())
    }

    fn model(&self) -> &Model {
        &self.model
    }

    fn time_s(&self) -> f64 {
        self.step as f64 * self.model.h_s
    }

    fn step_count(&self) -> u64 {
        self.step
    }

    fn step_s(&self) -> f64 {
        self.model.h_s
    }

    fn advance(&mut self, steps: u64) -> Result<()> {
        for s in 0..steps {
            self.step_once(false)?;
            if (s + 1) % CHECK_EVERY == 0 || s + 1 == steps {
                self.check()?;
            }
        }
        Ok(())
    }

    fn advance_sampled(&mut self, steps: u64) -> Result<()> {
        if steps == 0 {
            if !self.forces_current {
                self.tool_kinematics();
                self.links(!self.ext_current);
                self.ext_current = true;
                self.contact_eval();
                self.forces_current = true;
            }
            return self.sample_now();
        }
        self.step_once(true)?;
        self.advance(steps - 1)?;
        if steps == 1 {
            self.check()?;
        }
        Ok(())
    }

    fn poll_samples(&mut self) -> Vec<Sample> {
        self.pending.drain(..).collect()
    }

    fn finish(&mut self) -> Result<()> {
        Ok(())
    }

    fn latest_sample(&mut self) -> Option<Sample> {
        self.latest.clone()
    }

    fn set_tool_state(&mut self, tool: usize, state: Option<ToolState>) {
        if let Some(slot) = self.tool_override.get_mut(tool) {
            *slot = state;
            self.forces_current = false;
        }
    }

    fn set_live_parameters(&mut self, p: &crate::stepper::LiveParams) -> Result<()> {
        p.apply(&mut self.model)
    }

    fn positions_m(&mut self) -> Vec<Vec3> {
        self.model
            .lattice
            .rest_m
            .iter()
            .enumerate()
            .map(|(i, r)| add(*r, self.disp.get(i)))
            .collect()
    }

    fn velocities_m_s(&mut self) -> Vec<Vec3> {
        (0..self.mass_kg.len()).map(|i| self.vel.get(i)).collect()
    }
}
