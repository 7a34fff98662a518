//! The GPU implementation of [`Stepper`]: a scene's [`GpuState`] driven by the shared
//! [`GpuPipelines`].
//!
//! One submission encodes a batch of steps (one output sample's worth) into one command
//! buffer; nothing is read back per step. A sampled batch runs, at its first step, the
//! `links` kernel, then `sample_nodes`, `health` and `reduce` (which see the state at the
//! sample time), then `nodes`; the small sample buffer is copied into the readback ring
//! ([`super::readback`]), mapped asynchronously. [`Stepper::poll_samples`] takes the
//! finished ones without waiting; [`Stepper::finish`] waits.

use std::collections::VecDeque;
use std::sync::Arc;

use super::GpuContext;
use super::buffer::GpuBuffer;
use super::layout::GpuStepInfo;
use super::limits::check_model;
use super::pipelines::GpuPipelines;
use super::readback::read_buffer;
use super::state::{GpuState, v4};
use crate::error::{Error, Result};
use crate::kinematics;
use crate::model::{Model, ToolSlot};
use crate::stepper::{HealthLimits, Sample, Stepper, ToolState};

/// Conjugate-gradient iterations over a run ([`GpuStepper::solver_iterations`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SolverIterations {
    /// Iterations that updated the solution.
    pub used: u64,
    /// Iterations the gated solve launched (zero when it is not gated).
    pub launched: u64,
}

/// Steps per submission at most; longer advances are split.
pub const MAX_BATCH: usize = 512;
/// Bytes of GPU state per node: displacement and inverse mass (16), velocity (16), neighbour
/// mask and constraint slot (8).
pub const GPU_BYTES_PER_NODE: u64 = 40;
/// Bytes of GPU state per link slot: force on end a (16), Voigt extension (4).
pub const GPU_BYTES_PER_SLOT: u64 = 20;
/// Dispatches per submission the implicit integrator aims at most (its batches are cut
/// to fit).
const IMPLICIT_DISPATCHES_PER_BATCH: usize = 16384;

pub struct GpuStepper {
    ctx: Arc<GpuContext>,
    pipelines: Arc<GpuPipelines>,
    state: GpuState,
    model: Model,
    step: u64,
    tool_override: Vec<Option<ToolState>>,
    finished: VecDeque<Sample>,
    latest: Option<Sample>,
    failed: Option<Error>,
    limits: HealthLimits,
    kin_host: Vec<[f32; 4]>,
    /// The stored Voigt extensions are already the current time's (see `StepInfo`).
    ext_current: bool,
    /// Steps per submission at most.
    batch: usize,
    /// The same for the per-phase kernels (the fused ones may take fewer).
    per_phase_batch: usize,
    /// The first step slot's info as last written (the fused kernels read the batch's
    /// step count there).
    slot0: GpuStepInfo,
}

impl std::fmt::Debug for GpuStepper {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "GpuStepper({:?}, step {})", self.ctx, self.step)
    }
}

impl GpuStepper {
    /// Builds pipelines and state for `model` on `ctx`'s device, refusing (before any
    /// allocation) a lattice that does not fit the adapter's limits.
    pub fn new(ctx: Arc<GpuContext>, model: Model) -> Result<GpuStepper> {
        check_model(&ctx, &model)?;
        let pipelines = ctx.pipelines()?;
        GpuStepper::with_pipelines(ctx, pipelines, model, None)
    }

    /// As [`GpuStepper::new`], reusing pipelines built for the same device. `max_groups`
    /// lowers the workgroups per dispatch dimension below the adapter's limit (a test hook
    /// for the wrapped 2D dispatch that very large lattices use).
    pub fn with_pipelines(
        ctx: Arc<GpuContext>,
        pipelines: Arc<GpuPipelines>,
        model: Model,
        max_groups: Option<u32>,
    ) -> Result<GpuStepper> {
        check_model(&ctx, &model)?;
        if model.integrator.is_implicit() && pipelines.implicit.is_none() {
            return Err(Error::Gpu(format!(
                "the adapter {} binds {} storage buffers per shader stage; the implicit \
                 integrator needs {} (use integrator = \"symplectic\" or the CPU backend)",
                ctx.info.name,
                ctx.limits.max_storage_buffers_per_shader_stage,
                pipelines.implicit_storage_buffers
            )));
        }
        let batch = if model.integrator.is_implicit() {
            let per_step = 4 * model.integrator.max_iterations as usize + 12;
            (IMPLICIT_DISPATCHES_PER_BATCH / per_step).clamp(1, MAX_BATCH)
        } else {
            MAX_BATCH
        };
        let max_dim = max_groups
            .unwrap_or(u32::MAX)
            .clamp(1, ctx.limits.max_compute_workgroups_per_dimension);
        let state = GpuState::new(&ctx, &pipelines.layouts, &model, max_dim)?;
        ctx.take_error()?;
        let extent = model.lattice.extent_m();
        let tools = model.tool_count();
        let mut s = GpuStepper {
            limits: HealthLimits::new(extent, model.h_s),
            ctx,
            pipelines,
            state,
            model,
            step: 0,
            tool_override: vec![None; tools],
            finished: VecDeque::new(),
            latest: None,
            failed: None,
            kin_host: Vec::new(),
            ext_current: true,
            batch,
            per_phase_batch: batch,
            slot0: GpuStepInfo {
                commit: 1,
                ..GpuStepInfo::default()
            },
        };
        s.write_initial_kinematics();
        s.set_fused(super::fused::FusedMode::from_env()?)?;
        Ok(s)
    }

    /// The adapter in use.
    pub fn context(&self) -> &GpuContext {
        &self.ctx
    }

    /// GPU memory held by this scene, bytes.
    pub fn memory_bytes(&self) -> u64 {
        self.state.memory_bytes()
    }

    /// Sets the full state (f64 in, stored as f32): displacements (m), velocities (m/s)
    /// and Voigt extensions (m, one per link slot). Waits for queued work first.
    pub fn set_state(
        &mut self,
        disp_m: &[[f64; 3]],
        vel_m_s: &[[f64; 3]],
        voigt_ext_m: &[f64],
    ) -> Result<()> {
        crate::stepper::check_state_lengths(&self.model, disp_m, vel_m_s, voigt_ext_m)?;
        self.finish()?;
        let d: Vec<[f32; 4]> = disp_m
            .iter()
            .zip(&self.model.lattice.mass_kg)
            .map(|(u, m)| [u[0] as f32, u[1] as f32, u[2] as f32, (1.0 / m) as f32])
            .collect();
        let v: Vec<[f32; 4]> = vel_m_s
            .iter()
            .map(|v| [v[0] as f32, v[1] as f32, v[2] as f32, 0.0])
            .collect();
        let x: Vec<f32> = voigt_ext_m.iter().map(|&x| x as f32).collect();
        let q = &self.ctx.queue;
        self.state.disp.write(q, 0, &d);
        self.state.vel.write(q, 0, &v);
        if !x.is_empty() {
            self.state.link_ext.write(q, 0, &x);
        }
        // A new state touches down afresh: no friction anchors.
        if self.model.has_friction() {
            let zero = vec![[0.0f32; 4]; self.state.anchor.len()];
            self.state.anchor.write(q, 0, &zero);
        }
        // The implicit solve's start comes from the previous steps: none for a new state.
        if let Some(cg) = &self.state.cg {
            let n = self.model.lattice.node_count();
            let base = n * self.model.lattice.slots_per_node();
            cg.vectors.write(q, base, &vec![[0.0f32; 4]; n]);
            cg.vectors.write(q, base + 5 * n, &vec![[0.0f32; 4]; n]);
        }
        for (j, t) in self.model.contact_tools.iter().enumerate() {
            if t.friction.is_some() {
                let held = super::layout::COUT_STRIDE * j + 6;
                self.state.cout.write(q, held, &[[0.0f32; 4]; 3]);
            }
        }
        if self.state.cacc.len() >= 6 {
            let words = super::state::object_box_words(&self.model.lattice.rest_m, disp_m);
            self.state.cacc.write(q, 0, &words);
        }
        self.ext_current = true;
        self.write_initial_kinematics();
        Ok(())
    }

    /// Per-slot Voigt extensions, m (blocking readback).
    pub fn voigt_extensions_m(&mut self) -> Result<Vec<f64>> {
        let raw = read_buffer(
            &self.ctx,
            self.state.link_ext.raw(),
            self.model.lattice.slot_count() * 4,
        )?;
        Ok(raw
            .chunks_exact(4)
            .take(self.model.lattice.slot_count())
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64)
            .collect())
    }

    /// Puts constrained nodes at their prescribed state for the current time.
    fn write_initial_kinematics(&mut self) {
        let t = self.time_s();
        let h = self.model.h_s;
        let q = &self.ctx.queue;
        for (ci, c) in self.model.constraints.iter().enumerate() {
            let (d, v) = kinematics::constraint_state(&self.model, ci, t, t - h);
            for &n in &c.nodes {
                let m = self.model.lattice.mass_kg[n as usize];
                self.state.disp.write(
                    q,
                    n as usize,
                    &[[d[0] as f32, d[1] as f32, d[2] as f32, (1.0 / m) as f32]],
                );
                self.state.vel.write(q, n as usize, &[v4(v)]);
            }
        }
    }

    /// Fills the host kinematics for `steps` steps from the current one into slot 0..,
    /// or (for `steps == 0`) the reserved sample slot, and uploads them (layout:
    /// [`super::state::kin_stride`]).
    fn upload_kinematics(&mut self, steps: usize) {
        let stride = self.state.kin_stride;
        let h = self.model.h_s;
        let m = &self.model;
        let runs = steps.max(1);
        self.kin_host.clear();
        self.kin_host.reserve(runs * stride);
        for j in 0..runs {
            let t = (self.step + j as u64) as f64 * h;
            for (k, slot) in m.tool_slots.iter().enumerate() {
                if let ToolSlot::Plate(i) = *slot {
                    let (pos, vel) = kinematics::plate_state(m, self.tool_override[k], i, t);
                    self.kin_host.push(v4(pos));
                    self.kin_host.push(v4(vel));
                }
            }
            for c in 0..m.constraints.len() {
                let (d, v) = kinematics::constraint_state(m, c, t + h, t);
                self.kin_host.push(v4(d));
                self.kin_host.push(v4(v));
            }
            for (k, slot) in m.tool_slots.iter().enumerate() {
                if let ToolSlot::Contact(i) = *slot {
                    let pose = kinematics::contact_pose(m, self.tool_override[k], i, t);
                    let q = pose.rotation;
                    self.kin_host.push(v4(pose.position_m.to_array()));
                    self.kin_host.push(v4(pose.velocity_m_s.to_array()));
                    self.kin_host
                        .push([q.x as f32, q.y as f32, q.z as f32, q.w as f32]);
                }
            }
            if m.integrator.is_implicit() {
                for (k, slot) in m.tool_slots.iter().enumerate() {
                    if let ToolSlot::Plate(i) = *slot {
                        let next = kinematics::plate_position(m, self.tool_override[k], i, t + h);
                        self.kin_host.push(v4(next));
                    }
                }
                // Each contact tool's velocity over the step (the chord to its end).
                for (k, slot) in m.tool_slots.iter().enumerate() {
                    if let ToolSlot::Contact(i) = *slot {
                        let next = kinematics::contact_pose(m, self.tool_override[k], i, t + h);
                        self.kin_host.push(v4(next.velocity_m_s.to_array()));
                    }
                }
            }
            while self.kin_host.len() < (j + 1) * stride {
                self.kin_host.push([0.0; 4]);
            }
        }
        let first = if steps == 0 { MAX_BATCH * stride } else { 0 };
        self.state.kin.write(&self.ctx.queue, first, &self.kin_host);
    }

    /// Submits one batch of at most [`MAX_BATCH`] steps (fewer for the implicit
    /// integrator, whose steps are many dispatches each).
    fn submit(&mut self, steps: usize, sample: bool) -> Result<()> {
        if sample && !self.state.ring.has_free() {
            // Every staging buffer is in flight: wait for the oldest.
            self.collect(true)?;
        }
        self.upload_kinematics(steps);
        if self.ext_current {
            self.mark_ext_current(1);
        }
        if self.state.fused && steps > 0 {
            self.write_slot0(GpuStepInfo {
                fused_steps: steps as u32,
                fused_links_done: sample as u32,
                ..self.slot0
            });
        }
        let mut encoder = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("step batch"),
            });
        self.pipelines
            .encode(&self.state, &mut encoder, steps, sample);
        let staging = if sample {
            let k = self
                .state
                .ring
                .record_copy(&mut encoder, self.state.sample_out.raw())
                .ok_or_else(|| Error::Gpu("no staging buffer came back".into()))?;
            Some(k)
        } else {
            None
        };
        self.ctx.queue.submit([encoder.finish()]);
        if let Some(k) = staging {
            self.state.ring.map(k, self.step);
        }
        self.step += steps as u64;
        if self.ext_current && steps > 0 {
            // The first step advanced nothing and stored the current state; from now on
            // the stored extensions are the previous step's again.
            self.mark_ext_current(0);
            self.ext_current = false;
        }
        self.ctx.take_error()
    }

    /// Sets `ext_current` in the first step slot and the no-step sample slot (queued
    /// before the next submission).
    fn mark_ext_current(&mut self, value: u32) {
        self.write_slot0(GpuStepInfo {
            ext_current: value,
            ..self.slot0
        });
        let info = GpuStepInfo {
            kin_base: (MAX_BATCH * self.state.kin_stride) as u32,
            step: MAX_BATCH as u32,
            commit: 0,
            ext_current: value,
            ..GpuStepInfo::default()
        };
        let at = MAX_BATCH as u64 * self.state.step_stride;
        self.ctx
            .queue
            .write_buffer(&self.state.step_info, at, bytemuck::bytes_of(&info));
    }

    /// Queues `info` into the first step slot unless it is there already.
    fn write_slot0(&mut self, info: GpuStepInfo) {
        if bytemuck::bytes_of(&info) != bytemuck::bytes_of(&self.slot0) {
            self.ctx
                .queue
                .write_buffer(&self.state.step_info, 0, bytemuck::bytes_of(&info));
            self.slot0 = info;
        }
    }

    /// Whether this scene's batches run as one dispatch of a fused kernel
    /// ([`super::fused`]).
    pub fn fused(&self) -> bool {
        self.state.fused
    }

    /// Chooses the fused or per-phase kernels as `mode` asks (the stepper starts with
    /// `RHEOTOUCH_GPU_FUSED`'s choice); waits for queued work first. `On` is refused for a
    /// scene the fused kernels do not take.
    pub fn set_fused(&mut self, mode: super::fused::FusedMode) -> Result<()> {
        let fused = super::fused::choose(
            mode,
            &self.model,
            self.ctx.info.device_type,
            &self.ctx.limits,
        )?;
        if fused {
            self.pipelines
                .fused_kernel(&self.ctx, self.model.integrator.is_implicit())?;
        }
        self.finish()?;
        self.state.fused = fused;
        self.batch = if fused {
            super::fused::fused_batch(&self.model, self.ctx.info.device_type, self.per_phase_batch)
        } else {
            self.per_phase_batch
        };
        Ok(())
    }

    /// Whether the implicit solve is gated: each iteration dispatched indirectly with the
    /// workgroups the iteration before it set, none once the solve has finished
    /// (`shaders/cg/cg_gate.wgsl`). Off on adapters without indirect execution, where
    /// every iteration up to `max_iterations` is dispatched and exits at once.
    pub fn gated(&self) -> bool {
        self.state.gated && self.state.cg.as_ref().is_some_and(|c| c.gated.is_some())
    }

    /// Gates the implicit solve or dispatches every iteration (the comparison path);
    /// waits for queued work first. Gating is refused where the adapter cannot run it.
    pub fn set_gated(&mut self, on: bool) -> Result<()> {
        if on && self.state.cg.as_ref().is_none_or(|c| c.gated.is_none()) {
            return Err(Error::Gpu(format!(
                "the adapter {} cannot gate the implicit solve (it needs indirect execution \
                 and an implicit scene)",
                self.ctx.info.name
            )));
        }
        self.finish()?;
        self.state.gated = on;
        Ok(())
    }

    /// The conjugate-gradient iterations of the implicit solve over all steps so far:
    /// those that updated the solution, and (gated) those launched, the first of which
    /// ended the solve where it met a non-positive curvature. Waits for queued work and
    /// reads the solver's scalars back (exact to 2^24 iterations): for tests and benches,
    /// not a hot loop. `None` for an explicit scene.
    pub fn solver_iterations(&mut self) -> Result<Option<SolverIterations>> {
        self.finish()?;
        let Some(cg) = &self.state.cg else {
            return Ok(None);
        };
        let bytes = super::readback::read_buffer(&self.ctx, cg.scalars.raw(), 3 * 16)?;
        let v: &[[f32; 4]] = bytemuck::cast_slice(&bytes);
        Ok(Some(SolverIterations {
            used: v[1][3] as u64,
            launched: v[2][1] as u64,
        }))
    }

    /// Compute dispatches recorded so far (every kernel launch, those that exit at once
    /// included).
    pub fn dispatches(&self) -> u64 {
        self.state.dispatches.get()
    }

    /// Moves finished samples from the ring to `finished`; with `block`, waits for at
    /// least the oldest one.
    fn collect(&mut self, block: bool) -> Result<()> {
        let mut got = Vec::new();
        let model = &self.model;
        let r = self
            .state
            .ring
            .collect(&self.ctx, block, |step, v| got.push(decode(model, v, step)));
        for s in got {
            if self.failed.is_some() {
                continue;
            }
            match self.limits.check(&s) {
                Ok(()) => {
                    self.latest = Some(s.clone());
                    self.finished.push_back(s);
                }
                Err(e) => self.failed = Some(e),
            }
        }
        r
    }

    fn fail_check(&mut self) -> Result<()> {
        match self.failed.take() {
            Some(e) => {
                let again = clone_diverged(&e);
                self.failed = again;
                Err(e)
            }
            None => Ok(()),
        }
    }

    /// Blocking read of a per-node `vec4` buffer's xyz.
    fn read_vec4(&self, buf: &GpuBuffer<[f32; 4]>) -> Result<Vec<[f64; 3]>> {
        let n = self.model.lattice.node_count();
        let raw = read_buffer(&self.ctx, buf.raw(), n * 16)?;
        Ok(raw
            .chunks_exact(16)
            .take(n)
            .map(|b| {
                let v: [f32; 4] = bytemuck::pod_read_unaligned(b);
                [v[0] as f64, v[1] as f64, v[2] as f64]
            })
            .collect())
    }
}

/// Diverged errors stay pending for later calls; other errors are reported once.
fn clone_diverged(e: &Error) -> Option<Error> {
    match e {
        Error::Diverged {
            step,
            time_s,
            what,
            dt_s,
        } => Some(Error::Diverged {
            step: *step,
            time_s: *time_s,
            what: what.clone(),
            dt_s: *dt_s,
        }),
        _ => None,
    }
}

impl Stepper for GpuStepper {
    fn backend_name(&self) -> String {
        format!("gpu (f32, {})", self.ctx.describe())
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
        self.fail_check()?;
        let mut left = steps as usize;
        while left > 0 {
            let n = left.min(self.batch);
            self.submit(n, false)?;
            left -= n;
        }
        self.collect(false)?;
        self.fail_check()
    }

    fn advance_sampled(&mut self, steps: u64) -> Result<()> {
        self.fail_check()?;
        let first = (steps as usize).min(self.batch);
        self.submit(first, true)?;
        let rest = steps - first as u64;
        if rest > 0 {
            self.advance(rest)?;
        }
        self.collect(false)?;
        self.fail_check()
    }

    fn poll_samples(&mut self) -> Result<Vec<Sample>> {
        // Samples that came back before an error are still handed out; the error waits
        // for the next call.
        if let Err(e) = self.collect(false) {
            if self.finished.is_empty() {
                return Err(e);
            }
            self.failed.get_or_insert(e);
        }
        if self.finished.is_empty() {
            self.fail_check()?;
        }
        Ok(self.finished.drain(..).collect())
    }

    fn finish(&mut self) -> Result<()> {
        while self.state.ring.is_busy() {
            self.collect(true)?;
        }
        self.ctx.take_error()?;
        self.fail_check()
    }

    fn latest_sample(&mut self) -> Result<Option<Sample>> {
        self.collect(false)?;
        Ok(self.latest.clone())
    }

    fn set_tool_state(&mut self, tool: usize, state: Option<ToolState>) {
        if let Some(slot) = self.tool_override.get_mut(tool) {
            *slot = state;
        }
    }

    fn positions_m(&mut self) -> Result<Vec<[f64; 3]>> {
        let disp = self.read_vec4(&self.state.disp)?;
        Ok(self
            .model
            .lattice
            .rest_m
            .iter()
            .zip(disp)
            .map(|(r, u)| [r[0] + u[0], r[1] + u[1], r[2] + u[2]])
            .collect())
    }

    fn set_live_parameters(&mut self, p: &crate::stepper::LiveParams) -> Result<()> {
        p.apply(&mut self.model)?;
        let m = &self.model;
        let st = &mut self.state;
        st.params_host.link = super::state::link_coeffs(m);
        st.params_host.h_damping_kg = super::state::h_damping_kg(m);
        match m.tool_slots[p.tool] {
            ToolSlot::Plate(i) => {
                st.params_host.plates[i].normal_lambda[3] = p.lambda as f32;
                st.params_host.plates[i].mu = p.mu as f32;
            }
            ToolSlot::Contact(i) => {
                st.ctools_host[i].coeffs[0] = p.lambda as f32;
                st.ctools_host[i].coeffs[1] = p.mu as f32;
                st.ctools
                    .write(&self.ctx.queue, i, &st.ctools_host[i..i + 1]);
            }
        }
        st.params.write(&self.ctx.queue, 0, &[st.params_host]);
        self.ctx.take_error()
    }

    fn velocities_m_s(&mut self) -> Result<Vec<[f64; 3]>> {
        self.read_vec4(&self.state.vel)
    }

    fn gpu(&self) -> Option<&dyn super::GpuResident> {
        Some(self)
    }
}

/// A sample from the sample buffer's values (see `reduce.wgsl` for the slots).
fn decode(model: &Model, v: &[f32], step: u64) -> Sample {
    let np = model.plates.len();
    let nct = model.contact_tools.len();
    let nc = model.constraints.len();
    let at = |slot: usize, c: usize| v[slot * 4 + c] as f64;
    let big = |x: f64| if x >= 3.0e38 { f64::INFINITY } else { x };
    let parts = super::layout::CONTACT_PARTS as usize;
    let cbase = np + parts * nct;
    let health = cbase + nc;
    let mut s = Sample {
        time_s: step as f64 * model.h_s,
        step,
        constraint_force_n: (0..nc)
            .map(|c| [at(cbase + c, 0), at(cbase + c, 1), at(cbase + c, 2)])
            .collect(),
        max_displacement_m: big(at(health, 0)).sqrt(),
        max_speed_m_s: big(at(health, 1)).sqrt(),
        ..Sample::default()
    };
    for slot in &model.tool_slots {
        let (k, point, torque) = match *slot {
            ToolSlot::Plate(i) => (i, None, [0.0; 3]),
            ToolSlot::Contact(i) => {
                let k = np + parts * i;
                let p = (at(k + 1, 3) > 0.0).then(|| [at(k + 1, 0), at(k + 1, 1), at(k + 1, 2)]);
                (k, p, [at(k + 2, 0), at(k + 2, 1), at(k + 2, 2)])
            }
        };
        s.tool_force_n.push([-at(k, 0), -at(k, 1), -at(k, 2)]);
        s.tool_penetration.push(at(k, 3));
        s.tool_point_m.push(point);
        s.tool_torque_n_m.push(torque);
    }
    s
}

impl super::GpuResident for GpuStepper {
    fn displacement_buffer(&self) -> (Arc<GpuContext>, wgpu::Buffer) {
        (self.ctx.clone(), self.state.disp.raw().clone())
    }
}
