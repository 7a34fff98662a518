//! The CPU stepper's life cycle: construction, state access, one step (the kernels of
//! [`super::kernels`] in the GPU's order), divergence checks and the [`Stepper`]
//! implementation.

use std::collections::VecDeque;

use glam::DVec3;

use super::kernels::contact_force::{DistanceProxy, VolumeState};
use super::kernels::links::run_range;
use super::{Bounds, CpuContact, CpuStepper, PAR_MIN, Planes3, Vec3, add};
use crate::contact::ContactResult;
use crate::error::{Error, Result};
use crate::kinematics;
use crate::model::{Model, ToolSlot};
use crate::schedule::{self, Folds, Phase, StepShape};
use crate::stepper::{HealthLimits, Sample, Stepper, ToolState};

/// Steps between divergence checks inside [`Stepper::advance`].
const CHECK_EVERY: u64 = 16;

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
                .then(|| super::kernels::implicit_common::Implicit::new(&model, stride, pad)),
            anchors: if model.has_friction() {
                vec![[0.0; 4]; n * model.plane_count()]
            } else {
                Vec::new()
            },
            cells: match (model.volume, model.grid) {
                (Some(_), Some(g)) => vec![[0.0; 4]; 8 * g.cells.iter().product::<u32>() as usize],
                _ => Vec::new(),
            },
            next: Default::default(),
            one_pass: true,
            one_pass_piece: None,
            implicit_advance: false,
            model,
        };
        s.constraint_kinematics();
        s
    }

    /// Index of slot `(a, o)` in the link planes.
    #[inline]
    pub(crate) fn slot(&self, a: usize, o: usize) -> usize {
        o * self.stride + self.pad + a
    }

    /// Node displacements from rest, m.
    pub fn displacements_m(&self) -> Vec<Vec3> {
        (0..self.model.lattice.node_count())
            .map(|i| self.disp.get(i))
            .collect()
    }

    /// Whether steps fold passes together (the default) or run the GPU's passes one by
    /// one: unsampled explicit steps run the link and node kernels in one pass
    /// (`links_nodes.rs`; the same results to the last bit, about a third of the bytes),
    /// and implicit steps without constraints advance the Voigt extensions inside the
    /// implicit link pass (`implicit_links.rs`; the same to rounding). For benchmarks and
    /// tests.
    pub fn set_one_pass(&mut self, on: bool) {
        self.one_pass = on;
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
    /// one per link slot in slot order `a * F + o`, or none to keep the current ones).
    /// Constrained nodes keep their prescribed state. Lengths that do not match the
    /// lattice, or a non-finite value, are an error and change nothing.
    pub fn set_state(
        &mut self,
        disp_m: &[Vec3],
        vel_m_s: &[Vec3],
        voigt_ext_m: &[f64],
    ) -> Result<()> {
        crate::stepper::check_state_lengths(&self.model, disp_m, vel_m_s, voigt_ext_m)?;
        let f = self.model.lattice.slots_per_node();
        for i in 0..self.model.lattice.node_count() {
            self.disp.set(i, disp_m[i]);
            self.vel.set(i, vel_m_s[i]);
            if !voigt_ext_m.is_empty() {
                for o in 0..f {
                    let s = self.slot(i, o);
                    self.ext[s] = voigt_ext_m[i * f + o];
                }
            }
        }
        // A new state touches down afresh: no friction anchors.
        self.anchors.iter_mut().for_each(|a| *a = [0.0; 4]);
        self.contact
            .proxies
            .iter_mut()
            .for_each(|p| p.anchor = Default::default());
        self.contact
            .vstates
            .iter_mut()
            .for_each(|v| v.anchor = Default::default());
        self.constraint_kinematics();
        self.forces_current = false;
        self.ext_current = true;
        self.contact.object_bounds = Bounds::of(
            (0..self.model.lattice.node_count())
                .map(|i| add(self.model.lattice.rest_m[i], self.disp.get(i))),
        );
        Ok(())
    }

    /// Constrained nodes' prescribed positions count towards the object's box (the node
    /// kernel integrated them before they were overwritten): each constraint's box at rest
    /// moved by its displacement.
    pub(crate) fn note_constraint_bounds(&mut self) {
        if self.model.contact_tools.is_empty() {
            return;
        }
        let t = self.time_s();
        for c in 0..self.model.constraints.len() {
            let d = kinematics::constraint_position(&self.model, c, t);
            let r = self.contact.constraint_rest[c];
            if r == Bounds::EMPTY {
                continue;
            }
            let b = &mut self.contact.object_bounds;
            b.add(add(r.lo, d));
            b.add(add(r.hi, d));
        }
    }

    /// Kinetic energy plus the energy stored in the Voigt springs (each `w k x^2 / 2`, `w`
    /// its cell weight) and in the cells' volume term (each `bulk V0 (J - 1)^2 / 2`), J.
    pub fn mechanical_energy_j(&self) -> f64 {
        let ke: f64 = (0..self.mass_kg.len())
            .map(|i| {
                let v = self.vel.get(i);
                0.5 * self.mass_kg[i] * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
            })
            .sum();
        let lat = &self.model.lattice;
        let pe: f64 = (0..lat.slots_per_node())
            .flat_map(|o| (0..lat.node_count()).map(move |a| (a, o)))
            .map(|(a, o)| {
                let x = self.ext[self.slot(a, o)];
                0.5 * self.model.link_weight(a, o) * self.model.params.k * x * x
            })
            .sum();
        let ve = match (self.model.volume, self.model.grid) {
            (Some(vt), Some(grid)) => {
                crate::model::volume::cell_volumes_m3(&grid, &self.displacements_m())
                    .iter()
                    .map(|v| {
                        let dj = v / vt.rest_volume_m3 - 1.0;
                        0.5 * vt.bulk_pa * vt.rest_volume_m3 * dj * dj
                    })
                    .sum()
            }
            _ => 0.0,
        };
        ke + pe + ve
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
    pub(crate) fn constraint_kinematics(&mut self) {
        let t = self.time_s();
        let h = self.model.h_s;
        for (ci, c) in self.model.constraints.iter().enumerate() {
            let (d, v) = kinematics::constraint_state(&self.model, ci, t, t - h);
            for &n in &c.nodes {
                self.disp.set(n as usize, d);
                self.vel.set(n as usize, v);
            }
        }
    }

    /// Tools take their pose at the current time (or the externally set one).
    pub(crate) fn tool_kinematics(&mut self) {
        let t = self.time_s();
        for (k, slot) in self.model.tool_slots.iter().enumerate() {
            let live = self.tool_override[k];
            match *slot {
                ToolSlot::Plate(i) => {
                    (self.tool_pos_m[i], self.tool_vel_m_s[i]) =
                        kinematics::plate_state(&self.model, live, i, t);
                }
                ToolSlot::Contact(i) => {
                    self.contact.poses[i] = kinematics::contact_pose(&self.model, live, i, t);
                    if self.implicit.is_some() {
                        let h = self.model.h_s;
                        self.contact.next_vel[i] =
                            kinematics::contact_pose(&self.model, live, i, t + h).velocity_m_s;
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
        self.contact_force();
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

    /// One full step; with `sample`, the forces at the step's start are queued.
    pub(crate) fn step_once(&mut self, sample: bool) -> Result<()> {
        self.run_schedule(sample, true)
    }

    /// A step of the [`schedule`] (with `commit` off, a sample at the current time alone),
    /// folding what [`CpuStepper::set_one_pass`] allows.
    fn run_schedule(&mut self, sample: bool, commit: bool) -> Result<()> {
        let shape = StepShape {
            implicit: self.implicit.is_some(),
            sample,
            commit,
            advance_links: !self.ext_current,
            constraints: !self.model.constraints.is_empty(),
        };
        let folds = if self.one_pass {
            Folds::ALL
        } else {
            Folds::NONE
        };
        // A sample without a step reuses forces already evaluated at this time.
        let evaluate = commit || !self.forces_current;
        for &phase in schedule::step(shape, folds).phases() {
            match phase {
                Phase::ToolPoses if evaluate => self.tool_kinematics(),
                Phase::Links { advance } if evaluate => self.links(advance),
                Phase::Cells if evaluate => self.cells(),
                Phase::Contact if evaluate => self.contact_force(),
                Phase::ToolPoses | Phase::Links { .. } | Phase::Cells | Phase::Contact => {}
                Phase::Sample => self.reduce()?,
                Phase::LinksNodes => self.links_nodes(),
                Phase::Nodes => self.nodes(),
                Phase::Implicit { advance_voigt } => {
                    self.implicit_advance = advance_voigt;
                    self.implicit_nodes();
                }
                // The CPU's contact keeps nothing to release: the forces evaluated stand
                // for this time until the state or a tool changes.
                Phase::ReleaseContact => self.forces_current = true,
                Phase::EndOfStep => {
                    self.step += 1;
                    self.forces_current = false;
                    self.constraint_kinematics();
                    self.note_constraint_bounds();
                }
            }
        }
        // A step leaves the extensions of its start stored (they move on at the next);
        // a sample alone stores them brought up to date.
        if evaluate {
            self.ext_current = !commit;
        }
        Ok(())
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

impl CpuContact {
    pub(crate) fn new(model: &Model) -> CpuContact {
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
            next_vel: vec![DVec3::ZERO; nt],
            proxies: vec![DistanceProxy::default(); nt],
            vstates: vec![VolumeState::default(); nt],
            results: vec![ContactResult::default(); nt],
            extra: Planes3::zeros(n),
            extra_touched: Vec::new(),
            node_w: vec![0.0; n],
            terms: Vec::new(),
            touched: Vec::new(),
            object_bounds: Bounds::of(model.lattice.rest_m.iter().copied()),
            constraint_rest: model
                .constraints
                .iter()
                .map(|c| Bounds::of(c.nodes.iter().map(|&i| model.lattice.rest_m[i as usize])))
                .collect(),
        }
    }

    pub(crate) fn add_extra(&mut self, n: usize, f: DVec3) {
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
        let it = &self.model.integrator;
        let solve = if it.is_implicit() && it.solve_precision == crate::model::SolvePrecision::F32 {
            "f32 solve, "
        } else {
            ""
        };
        format!("cpu (f64, {solve}{} threads)", rayon::current_num_threads())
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
        let lat = &self.model.lattice;
        let parallel = lat.node_count() * lat.slots_per_node().max(1) >= PAR_MIN;
        let mut body = || {
            let mut done = 0;
            while done < steps {
                let run = CHECK_EVERY.min(steps - done);
                self.fused(run)?;
                done += run;
                self.check()?;
            }
            Ok(())
        };
        if parallel && rayon::current_thread_index().is_none() {
            // On a thread of rayon's pool, so that each kernel's parallel loop forks
            // there instead of waking the pool and waiting for it (a kernel's loop is tens
            // of microseconds here; the hand-over costs some of them each time). The
            // results do not depend on the thread.
            rayon::scope(|_| body())
        } else {
            body()
        }
    }

    fn advance_sampled(&mut self, steps: u64) -> Result<()> {
        if steps == 0 {
            return self.run_schedule(true, false);
        }
        self.step_once(true)?;
        self.advance(steps - 1)?;
        if steps == 1 {
            self.check()?;
        }
        Ok(())
    }

    fn poll_samples(&mut self) -> Result<Vec<Sample>> {
        Ok(self.pending.drain(..).collect())
    }

    fn finish(&mut self) -> Result<()> {
        Ok(())
    }

    fn latest_sample(&mut self) -> Result<Option<Sample>> {
        Ok(self.latest.clone())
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

    fn positions_m(&mut self) -> Result<Vec<Vec3>> {
        Ok(self
            .model
            .lattice
            .rest_m
            .iter()
            .enumerate()
            .map(|(i, r)| add(*r, self.disp.get(i)))
            .collect())
    }

    fn velocities_m_s(&mut self) -> Result<Vec<Vec3>> {
        Ok((0..self.mass_kg.len()).map(|i| self.vel.get(i)).collect())
    }

    fn displacements_m(&mut self) -> Result<Vec<Vec3>> {
        Ok(CpuStepper::displacements_m(self))
    }

    fn solve_stats(&self) -> Option<crate::cpu::SolveStats> {
        CpuStepper::solve_stats(self)
    }
}
