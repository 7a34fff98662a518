//! The CPU reference stepper: f64, multi-threaded with rayon, deterministic.
//!
//! One step from `t_n` to `t_n + h` runs these kernels, each a function over independent
//! elements (the GPU shaders mirror them one for one):
//!
//! 1. [`CpuStepper::kinematics`]: constrained nodes and tools take their prescribed
//!    displacement at `t_n` and the chord velocity over the coming step.
//! 2. [`link_kernel`]: per link, the length rate `dl/dt` from the end velocities, the
//!    tension at `t_n` and the exact update of the Voigt extension (equation 3).
//! 3. [`CpuStepper::contact`]: per surface node, the plate and floor penalties.
//! 4. [`node_kernel`]: per free node, gather the incident links' forces (in ascending link
//!    order), add contact and gravity, then symplectic Euler:
//!    `v += h F / m; u += h v`.
//!
//! Every sum has a fixed order, so the result is bit-identical whatever the thread count.
//! Nodes store their displacement `u` from the rest position, as the f32 GPU path does.

use rayon::prelude::*;

use crate::contact::plane_penalty;
use crate::error::{Error, Result};
use crate::model::lattice::SURFACE_BIT;
use crate::model::{LinkCoeffs, Model};
use std::collections::VecDeque;

use crate::stepper::{HealthLimits, Sample, Stepper, ToolState};

type Vec3 = [f64; 3];

/// Elements per parallel work item.
const CHUNK: usize = 2048;
/// Kernels over fewer elements than this run on the calling thread: below it, rayon's
/// fork-join costs more than it saves (measured on the default scene's 5192 links).
const PAR_MIN: usize = 16384;
/// Steps between divergence checks inside [`Stepper::advance`].
const CHECK_EVERY: u64 = 16;

/// The CPU reference stepper.
#[derive(Debug, Clone)]
pub struct CpuStepper {
    model: Model,
    /// Displacement of each node from its rest position, m.
    disp_m: Vec<[f64; 3]>,
    /// Velocity of each node, m/s.
    vel_m_s: Vec<[f64; 3]>,
    /// Voigt extension `l_v - L` of each link slot at the current time, m.
    voigt_ext_m: Vec<f64>,
    /// Voigt extension after the step being computed, m (double buffer).
    voigt_ext_next_m: Vec<f64>,
    /// Force of each link slot on its end `a`, N (end `b` gets the opposite).
    link_force_n: Vec<[f64; 3]>,
    inv_mass_per_kg: Vec<f64>,
    tool_pos_m: Vec<[f64; 3]>,
    tool_vel_m_s: Vec<[f64; 3]>,
    tool_override: Vec<Option<ToolState>>,
    step: u64,
    forces_valid: bool,
    current: Sample,
    latest: Option<Sample>,
    pending: VecDeque<Sample>,
    limits: HealthLimits,
}

impl CpuStepper {
    /// A stepper at rest at t = 0.
    pub fn new(model: Model) -> CpuStepper {
        let n = model.lattice.node_count();
        let l = model.lattice.slot_count();
        let tools = model.plates.len();
        let extent = model
            .lattice
            .rest_m
            .last()
            .map(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt())
            .unwrap_or(0.0)
            .max(model.lattice.spacing_m.iter().cloned().fold(0.0, f64::max));
        let inv_mass_per_kg = model.lattice.mass_kg.iter().map(|m| 1.0 / m).collect();
        let mut s = CpuStepper {
            disp_m: vec![[0.0; 3]; n],
            vel_m_s: vec![[0.0; 3]; n],
            voigt_ext_m: vec![0.0; l],
            voigt_ext_next_m: vec![0.0; l],
            link_force_n: vec![[0.0; 3]; l],
            inv_mass_per_kg,
            tool_pos_m: vec![[0.0; 3]; tools],
            tool_vel_m_s: vec![[0.0; 3]; tools],
            tool_override: vec![None; tools],
            step: 0,
            forces_valid: false,
            current: Sample::default(),
            latest: None,
            pending: VecDeque::new(),
            limits: HealthLimits::new(extent, model.h_s),
            model,
        };
        s.kinematics();
        s
    }

    /// Node displacements from rest, m.
    pub fn displacements_m(&self) -> &[[f64; 3]] {
        &self.disp_m
    }

    /// Per-slot Voigt extensions `l_v - L`, m (slot `a * F + o`; empty slots are 0).
    pub fn voigt_extensions_m(&self) -> &[f64] {
        &self.voigt_ext_m
    }

    /// Sets the full state: displacements (m), velocities (m/s) and Voigt extensions (m,
    /// one per link slot, see [`crate::model::Lattice`]).
    /// Used for initial conditions (random velocities, a pre-stretched link).
    pub fn set_state(&mut self, disp_m: &[[f64; 3]], vel_m_s: &[[f64; 3]], voigt_ext_m: &[f64]) {
        self.disp_m.copy_from_slice(disp_m);
        self.vel_m_s.copy_from_slice(vel_m_s);
        self.voigt_ext_m.copy_from_slice(voigt_ext_m);
        self.forces_valid = false;
    }

    /// Kinetic energy plus the energy stored in the Voigt springs, J.
    pub fn mechanical_energy_j(&self) -> f64 {
        let ke: f64 = self
            .vel_m_s
            .iter()
            .zip(&self.model.lattice.mass_kg)
            .map(|(v, m)| 0.5 * m * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]))
            .sum();
        let pe: f64 = self
            .voigt_ext_m
            .iter()
            .map(|x| 0.5 * self.model.params.k * x * x)
            .sum();
        ke + pe
    }

    /// Total linear momentum, kg*m/s.
    pub fn momentum_kg_m_s(&self) -> [f64; 3] {
        let mut p = [0.0; 3];
        for (v, m) in self.vel_m_s.iter().zip(&self.model.lattice.mass_kg) {
            for a in 0..3 {
                p[a] += m * v[a];
            }
        }
        p
    }

    fn time_at(&self, step: u64) -> f64 {
        step as f64 * self.model.h_s
    }

    /// Kernel 1: prescribed displacements and velocities of constrained nodes and tools.
    fn kinematics(&mut self) {
        let t = self.time_s();
        let h = self.model.h_s;
        for c in &self.model.constraints {
            let d = c.track.at(t);
            let v = c.track.chord_velocity(t, h);
            for &n in &c.nodes {
                self.disp_m[n as usize] = d;
                self.vel_m_s[n as usize] = v;
            }
        }
        for (i, p) in self.model.plates.iter().enumerate() {
            match self.tool_override[i] {
                Some(s) => {
                    self.tool_pos_m[i] = s.position_m;
                    self.tool_vel_m_s[i] = s.velocity_m_s;
                }
                None => {
                    self.tool_pos_m[i] = p.track.at(t);
                    self.tool_vel_m_s[i] = p.track.chord_velocity(t, h);
                }
            }
        }
    }

    /// Kernel 3 (sample only): the force on each tool, summed over the surface nodes in
    /// ascending order, and its penetration measure. The nodes' own contact forces are
    /// computed inside the node kernel.
    fn tool_sample(&mut self) {
        let tools = self.model.plates.len();
        self.current.tool_force_n = vec![[0.0; 3]; tools];
        self.current.tool_penetration = vec![0.0; tools];
        let lat = &self.model.lattice;
        for (ti, p) in self.model.plates.iter().enumerate() {
            let mut total = [0.0; 3];
            let mut deepest = 0.0f64;
            for &n in &lat.surface {
                let i = n as usize;
                let pos = add(lat.rest_m[i], self.disp_m[i]);
                if let Some((f, depth)) = plane_penalty(
                    p.normal,
                    self.tool_pos_m[ti],
                    self.tool_vel_m_s[ti],
                    pos,
                    self.vel_m_s[i],
                    p.lambda,
                    p.mu,
                ) {
                    total = add(total, f);
                    deepest = deepest.max(depth);
                }
            }
            self.current.tool_force_n[ti] = [-total[0], -total[1], -total[2]];
            self.current.tool_penetration[ti] = deepest;
        }
    }

    /// Computes every force at the current time (kernels 1-3 and the reactions), once.
    fn compute_forces(&mut self) {
        if self.forces_valid {
            return;
        }
        self.kinematics();
        link_kernel(
            &self.model,
            &self.disp_m,
            &self.vel_m_s,
            &self.voigt_ext_m,
            &mut self.voigt_ext_next_m,
            &mut self.link_force_n,
        );
        self.tool_sample();
        let tools = ToolPoses {
            pos: &self.tool_pos_m,
            vel: &self.tool_vel_m_s,
        };
        self.current.constraint_force_n = self
            .model
            .constraints
            .iter()
            .map(|c| {
                let mut f = [0.0; 3];
                for &n in &c.nodes {
                    let i = n as usize;
                    let (u, v) = (self.disp_m[i], self.vel_m_s[i]);
                    f = add(
                        f,
                        node_force(&self.model, &self.link_force_n, &tools, u, v, i),
                    );
                }
                f
            })
            .collect();
        self.current.time_s = self.time_s();
        self.current.step = self.step;
        self.forces_valid = true;
    }

    /// One full step.
    fn step_once(&mut self) {
        self.compute_forces();
        let tools = ToolPoses {
            pos: &self.tool_pos_m,
            vel: &self.tool_vel_m_s,
        };
        node_kernel(
            &self.model,
            &self.link_force_n,
            &tools,
            &self.inv_mass_per_kg,
            &mut self.disp_m,
            &mut self.vel_m_s,
        );
        std::mem::swap(&mut self.voigt_ext_m, &mut self.voigt_ext_next_m);
        self.step += 1;
        self.forces_valid = false;
        // Constrained nodes are not integrated: put them where they belong at the new time.
        self.kinematics();
    }

    /// Largest displacement (m) and speed (m/s) over the nodes; infinite if any is not
    /// finite.
    fn health(&self) -> (f64, f64) {
        let mut worst = (0.0f64, 0.0f64);
        for (u, v) in self.disp_m.iter().zip(&self.vel_m_s) {
            let u2 = u[0] * u[0] + u[1] * u[1] + u[2] * u[2];
            let v2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
            let fin = |x: f64| if x.is_finite() { x } else { f64::INFINITY };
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
        if let Some(x) = self.voigt_ext_m.iter().position(|x| !x.is_finite()) {
            return Err(Error::Diverged {
                step: self.step,
                time_s: self.time_s(),
                what: format!("link slot {x} has a non-finite internal state"),
                dt_s: self.model.h_s,
            });
        }
        Ok(())
    }
}

/// Kernel 2, per link slot: tension at the current time and the exact Voigt update.
/// Runs over nodes in chunks; each node owns its `F` forward slots.
fn link_kernel(
    model: &Model,
    disp: &[Vec3],
    vel: &[Vec3],
    ext: &[f64],
    ext_next: &mut [f64],
    force: &mut [Vec3],
) {
    let lat = &model.lattice;
    let f = lat.slots_per_node();
    if f == 0 {
        return;
    }
    let p = model.coeffs;
    let body = |(first_node, (ext_next, force)): (usize, (&mut [f64], &mut [Vec3]))| {
        for j in 0..ext_next.len() / f {
            let a = first_node + j;
            let mask = lat.node_mask[a];
            for o in 0..f {
                let s = j * f + o;
                if mask & (1 << o) == 0 {
                    force[s] = [0.0; 3];
                    ext_next[s] = 0.0;
                    continue;
                }
                let b = (a as i64 + lat.offset_delta[o]) as usize;
                let (fa, x) = link_update(
                    &p,
                    lat.offset_rest_vec_m[o],
                    lat.offset_rest_len_m[o],
                    disp[a],
                    disp[b],
                    vel[a],
                    vel[b],
                    ext[a * f + o],
                );
                force[s] = fa;
                ext_next[s] = x;
            }
        }
    };
    let nodes = lat.node_count();
    if nodes * f < PAR_MIN {
        body((0, (ext_next, force)));
    } else {
        let chunk = CHUNK.div_ceil(f) * f;
        ext_next
            .par_chunks_mut(chunk)
            .zip(force.par_chunks_mut(chunk))
            .enumerate()
            .map(|(c, pair)| (c * (chunk / f), pair))
            .for_each(body);
    }
}

/// One link from `a` to `b`: returns the force on end `a` (N) and the next Voigt
/// extension (m). The link vector is the rest vector plus the displacement difference.
#[inline]
#[allow(clippy::too_many_arguments)]
fn link_update(
    p: &LinkCoeffs,
    rest_vec: Vec3,
    rest_len: f64,
    ua: Vec3,
    ub: Vec3,
    va: Vec3,
    vb: Vec3,
    x: f64,
) -> (Vec3, f64) {
    let d = [
        rest_vec[0] + (ub[0] - ua[0]),
        rest_vec[1] + (ub[1] - ua[1]),
        rest_vec[2] + (ub[2] - ua[2]),
    ];
    let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    // A link collapsed to (almost) zero length has no direction: it carries no force.
    let inv_len = if len > 1e-12 * rest_len {
        1.0 / len
    } else {
        0.0
    };
    let dir = [d[0] * inv_len, d[1] * inv_len, d[2] * inv_len];
    let ldot = (vb[0] - va[0]) * dir[0] + (vb[1] - va[1]) * dir[1] + (vb[2] - va[2]) * dir[2];
    let (tension, x_next) = p.step(x, ldot);
    (
        [tension * dir[0], tension * dir[1], tension * dir[2]],
        x_next,
    )
}

/// Tool poses at the current time, as the node kernel sees them.
struct ToolPoses<'a> {
    pos: &'a [Vec3],
    vel: &'a [Vec3],
}

/// Contact force on surface node `i` (N) from every plate and the floor.
#[inline]
fn contact_force(model: &Model, tools: &ToolPoses, pos: Vec3, vel: Vec3) -> Vec3 {
    let mut f = [0.0; 3];
    for (t, p) in model.plates.iter().enumerate() {
        if let Some((fp, _)) = plane_penalty(
            p.normal,
            tools.pos[t],
            tools.vel[t],
            pos,
            vel,
            p.lambda,
            p.mu,
        ) {
            f = add(f, fp);
        }
    }
    if let Some(fl) = &model.floor
        && let Some((fp, _)) =
            plane_penalty(fl.normal, fl.point, [0.0; 3], pos, vel, fl.lambda, fl.mu)
    {
        f = add(f, fp);
    }
    f
}

/// Total force on node `i` (N): its links (backward links by offset, then forward links
/// by offset), contact when it is a surface node, gravity.
#[inline]
fn node_force(
    model: &Model,
    link_force: &[Vec3],
    tools: &ToolPoses,
    disp: Vec3,
    vel: Vec3,
    i: usize,
) -> Vec3 {
    let lat = &model.lattice;
    let nf = lat.slots_per_node();
    let mask = lat.node_mask[i];
    let mut f = [0.0; 3];
    for o in 0..nf {
        if mask & (1 << (nf + o)) != 0 {
            let lf = link_force[(i as i64 - lat.offset_delta[o]) as usize * nf + o];
            f = [f[0] - lf[0], f[1] - lf[1], f[2] - lf[2]];
        }
    }
    for o in 0..nf {
        if mask & (1 << o) != 0 {
            f = add(f, link_force[i * nf + o]);
        }
    }
    if mask & SURFACE_BIT != 0 && model.has_contact() {
        f = add(
            f,
            contact_force(model, tools, add(lat.rest_m[i], disp), vel),
        );
    }
    if let Some(gr) = model.gravity {
        let m = lat.mass_kg[i];
        f = add(f, [m * gr[0], m * gr[1], m * gr[2]]);
    }
    f
}

/// Kernel 4, per free node: gather and symplectic Euler.
fn node_kernel(
    model: &Model,
    link_force: &[Vec3],
    tools: &ToolPoses,
    inv_mass: &[f64],
    disp: &mut [Vec3],
    vel: &mut [Vec3],
) {
    let h = model.h_s;
    let body = |(base, (disp, vel)): (usize, (&mut [Vec3], &mut [Vec3]))| {
        for j in 0..disp.len() {
            let i = base + j;
            if model.node_constraint[i] != 0 {
                continue;
            }
            let f = node_force(model, link_force, tools, disp[j], vel[j], i);
            let w = h * inv_mass[i];
            let v = &mut vel[j];
            *v = [v[0] + w * f[0], v[1] + w * f[1], v[2] + w * f[2]];
            let u = &mut disp[j];
            *u = [u[0] + h * v[0], u[1] + h * v[1], u[2] + h * v[2]];
        }
    };
    if disp.len() * model.lattice.slots_per_node().max(1) < PAR_MIN {
        body((0, (disp, vel)));
    } else {
        let chunk = (CHUNK / model.lattice.slots_per_node().max(1)).max(64);
        disp.par_chunks_mut(chunk)
            .zip(vel.par_chunks_mut(chunk))
            .enumerate()
            .map(|(c, pair)| (c * chunk, pair))
            .for_each(body);
    }
}

#[inline]
fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

impl Stepper for CpuStepper {
    fn backend_name(&self) -> String {
        format!("cpu (f64, {} threads)", rayon::current_num_threads())
    }

    fn model(&self) -> &Model {
        &self.model
    }

    fn time_s(&self) -> f64 {
        self.time_at(self.step)
    }

    fn step_count(&self) -> u64 {
        self.step
    }

    fn step_s(&self) -> f64 {
        self.model.h_s
    }

    fn advance(&mut self, steps: u64) -> Result<()> {
        for s in 0..steps {
            self.step_once();
            if (s + 1) % CHECK_EVERY == 0 || s + 1 == steps {
                self.check()?;
            }
        }
        Ok(())
    }

    fn advance_sampled(&mut self, steps: u64) -> Result<()> {
        self.compute_forces();
        let mut s = self.current.clone();
        (s.max_displacement_m, s.max_speed_m_s) = self.health();
        self.limits.check(&s)?;
        self.latest = Some(s.clone());
        self.pending.push_back(s);
        self.advance(steps)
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
            self.forces_valid = false;
        }
    }

    fn positions_m(&mut self) -> Vec<[f64; 3]> {
        self.model
            .lattice
            .rest_m
            .iter()
            .zip(&self.disp_m)
            .map(|(r, u)| add(*r, *u))
            .collect()
    }

    fn velocities_m_s(&mut self) -> Vec<[f64; 3]> {
        self.vel_m_s.clone()
    }
}
