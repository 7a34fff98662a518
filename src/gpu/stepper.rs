//! The GPU stepper: pipelines (stateless, built once per device), state (one scene's
//! buffers and bind groups) and the [`Stepper`] implementation.
//!
//! One submission encodes a batch of steps (one output sample's worth) into one command
//! buffer; nothing is read back per step. A sampled batch runs, at its first step, the
//! `links` kernel, then `sample_nodes`, `health` and `reduce` (which see the state at the
//! sample time), then `nodes`; the small sample buffer is copied into a ring of staging
//! buffers that are mapped asynchronously. [`Stepper::poll_samples`] takes the finished
//! ones without waiting; [`Stepper::finish`] waits.

use std::collections::VecDeque;
use std::num::NonZeroU64;
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, Ordering};

use wgpu::BufferUsages as U;

use super::GpuContext;
use super::buffer::GpuBuffer;
use super::layout::{
    CACC_HEADER, GpuContactTool, GpuParams, GpuPlate, GpuRange, GpuStepInfo, MAX_CONTACT_TOOLS,
    MAX_OFFSETS, MAX_PLATES, WORKGROUP,
};
use super::shaders;
use crate::error::{Error, Result};
use crate::model::{ContactKind, Model, ToolSlot};
use crate::stepper::{HealthLimits, Sample, Stepper, ToolState};

/// Steps per submission at most; longer advances are split.
pub const MAX_BATCH: usize = 512;
/// Staging buffers in the readback ring.
pub const RING: usize = 8;
/// Bytes of GPU state per node: displacement and inverse mass (16), velocity (16), neighbour
/// mask and constraint slot (8).
pub const GPU_BYTES_PER_NODE: u64 = 40;
/// Bytes of GPU state per link slot: force on end a (16), Voigt extension (4).
pub const GPU_BYTES_PER_SLOT: u64 = 20;

/// The compute pipelines and bind group layouts; independent of any scene.
#[derive(Debug)]
pub struct GpuPipelines {
    links: wgpu::ComputePipeline,
    nodes: wgpu::ComputePipeline,
    sample_nodes: wgpu::ComputePipeline,
    health: wgpu::ComputePipeline,
    reduce: wgpu::ComputePipeline,
    voxel_overlap: wgpu::ComputePipeline,
    contact_force: wgpu::ComputePipeline,
    lattice_layout: wgpu::BindGroupLayout,
    step_layout: wgpu::BindGroupLayout,
    reduce_layout: wgpu::BindGroupLayout,
    /// The implicit integrator's kernels (`None` on an adapter that cannot bind their
    /// storage buffers).
    implicit: Option<ImplicitPipelines>,
}

/// The implicit integrator's pipelines and its solver bind group layout.
#[derive(Debug)]
struct ImplicitPipelines {
    links: wgpu::ComputePipeline,
    rhs: wgpu::ComputePipeline,
    matvec: wgpu::ComputePipeline,
    start: wgpu::ComputePipeline,
    begin: wgpu::ComputePipeline,
    alpha: wgpu::ComputePipeline,
    update: wgpu::ComputePipeline,
    beta: wgpu::ComputePipeline,
    direction: wgpu::ComputePipeline,
    finish: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
}

/// Storage buffers per shader stage the implicit integrator's kernels bind.
const IMPLICIT_STORAGE_BUFFERS: u32 = 14;
/// Dispatches per submission the implicit integrator aims at most (its batches are cut
/// to fit).
const IMPLICIT_DISPATCHES_PER_BATCH: usize = 16384;

fn storage(binding: u32, read_only: bool) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Storage { read_only },
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

fn uniform(binding: u32, dynamic: bool) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Uniform,
            has_dynamic_offset: dynamic,
            min_binding_size: None,
        },
        count: None,
    }
}

impl GpuPipelines {
    /// Compiles every kernel for `ctx`'s device.
    pub fn new(ctx: &GpuContext) -> Result<GpuPipelines> {
        let d = &ctx.device;
        let need = 12;
        if ctx.limits.max_storage_buffers_per_shader_stage < need {
            return Err(Error::Gpu(format!(
                "the adapter {} binds {} storage buffers per shader stage; the kernels need {need}",
                ctx.info.name, ctx.limits.max_storage_buffers_per_shader_stage
            )));
        }
        let lattice_layout = d.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("lattice state layout"),
            entries: &[
                uniform(0, false),
                storage(1, false),
                storage(2, false),
                storage(3, false),
                storage(4, false),
                storage(5, true),
            ],
        });
        let step_layout = d.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("per-step kinematics and sample layout"),
            entries: &[
                storage(0, true),
                uniform(1, true),
                storage(2, true),
                storage(3, false),
                storage(4, true),
                storage(5, true),
                storage(6, false),
                storage(7, false),
            ],
        });
        let reduce_layout = d.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("sample reduction layout"),
            entries: &[storage(0, true), storage(1, true), storage(2, false)],
        });
        let lattice_pl = d.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("lattice kernels"),
            bind_group_layouts: &[Some(&lattice_layout), Some(&step_layout)],
            immediate_size: 0,
        });
        let reduce_pl = d.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("reduce kernel"),
            bind_group_layouts: &[Some(&reduce_layout)],
            immediate_size: 0,
        });
        let build = |k: &shaders::Kernel, layout: &wgpu::PipelineLayout| {
            let module = d.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(k.name),
                source: wgpu::ShaderSource::Wgsl(k.module_source().into()),
            });
            d.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(k.name),
                layout: Some(layout),
                module: &module,
                entry_point: Some("main"),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        let implicit = (ctx.limits.max_storage_buffers_per_shader_stage
            >= IMPLICIT_STORAGE_BUFFERS)
            .then(|| {
                let layout = d.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                    label: Some("implicit solver layout"),
                    entries: &[storage(0, false), storage(1, false)],
                });
                let pl = d.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                    label: Some("implicit integrator kernels"),
                    bind_group_layouts: &[Some(&lattice_layout), Some(&step_layout), Some(&layout)],
                    immediate_size: 0,
                });
                ImplicitPipelines {
                    links: build(&shaders::IMPLICIT_LINKS, &pl),
                    rhs: build(&shaders::IMPLICIT_RHS, &pl),
                    matvec: build(&shaders::CG_MATVEC, &pl),
                    start: build(&shaders::CG_START, &pl),
                    begin: build(&shaders::CG_BEGIN, &pl),
                    alpha: build(&shaders::CG_ALPHA, &pl),
                    update: build(&shaders::CG_UPDATE, &pl),
                    beta: build(&shaders::CG_BETA, &pl),
                    direction: build(&shaders::CG_DIRECTION, &pl),
                    finish: build(&shaders::IMPLICIT_FINISH, &pl),
                    layout,
                }
            });
        let p = GpuPipelines {
            implicit,
            links: build(&shaders::LINKS, &lattice_pl),
            nodes: build(&shaders::NODES, &lattice_pl),
            sample_nodes: build(&shaders::SAMPLE_NODES, &lattice_pl),
            health: build(&shaders::HEALTH, &lattice_pl),
            reduce: build(&shaders::REDUCE, &reduce_pl),
            voxel_overlap: build(&shaders::VOXEL_OVERLAP, &lattice_pl),
            contact_force: build(&shaders::CONTACT_FORCE, &lattice_pl),
            lattice_layout,
            step_layout,
            reduce_layout,
        };
        ctx.take_error()?;
        Ok(p)
    }

    /// Encodes `steps` steps starting at batch-local kinematics slot 0; when `sample` is
    /// set, the forces at the first step's start are reduced into the sample buffer (with
    /// `steps == 0`, using the reserved no-commit step slot).
    fn encode(
        &self,
        state: &GpuState,
        encoder: &mut wgpu::CommandEncoder,
        steps: usize,
        sample: bool,
    ) {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(if sample {
                "sampled step batch"
            } else {
                "step batch"
            }),
            timestamp_writes: None,
        });
        pass.set_bind_group(0, &state.lattice_bg, &[]);
        let runs = steps.max(sample as usize);
        for j in 0..runs {
            let slot = if steps == 0 { MAX_BATCH } else { j };
            let offset = (slot as u64 * state.step_stride) as u32;
            pass.set_bind_group(1, &state.step_bg, &[offset]);
            if state.slot_groups.0 > 0 {
                pass.set_pipeline(&self.links);
                pass.dispatch_workgroups(state.slot_groups.0, state.slot_groups.1, 1);
            }
            if state.voxel_groups.0 > 0 {
                pass.set_pipeline(&self.voxel_overlap);
                pass.dispatch_workgroups(state.voxel_groups.0, state.voxel_groups.1, 1);
            }
            if state.contact_tools > 0 {
                pass.set_pipeline(&self.contact_force);
                pass.dispatch_workgroups(1, 1, 1);
            }
            if sample && j == 0 {
                if state.entry_groups.0 > 0 {
                    pass.set_pipeline(&self.sample_nodes);
                    pass.dispatch_workgroups(state.entry_groups.0, state.entry_groups.1, 1);
                }
                pass.set_pipeline(&self.health);
                pass.dispatch_workgroups(state.node_groups.0, state.node_groups.1, 1);
                pass.set_pipeline(&self.reduce);
                pass.set_bind_group(0, &state.reduce_bg, &[]);
                pass.dispatch_workgroups(state.out_slots as u32, 1, 1);
                pass.set_bind_group(0, &state.lattice_bg, &[]);
            }
            if let (Some(ip), Some(cg), true) = (&self.implicit, &state.cg, steps > 0) {
                Self::encode_implicit(ip, cg, state, &mut pass);
                continue;
            }
            // Without a step, the node kernel only clears the volume tools' node sums.
            if steps > 0 || state.voxel_groups.0 > 0 {
                pass.set_pipeline(&self.nodes);
                pass.dispatch_workgroups(state.node_groups.0, state.node_groups.1, 1);
            }
        }
    }

    /// The implicit integrator's part of one step (after the links, contact and sample
    /// kernels): predicted forces, the conjugate-gradient solve (every iteration is
    /// encoded; those after convergence exit at once) and the update.
    fn encode_implicit(
        ip: &ImplicitPipelines,
        cg: &CgState,
        state: &GpuState,
        pass: &mut wgpu::ComputePass<'_>,
    ) {
        let (nx, ny) = state.node_groups;
        pass.set_bind_group(2, &cg.bind_group, &[]);
        if state.slot_groups.0 > 0 {
            pass.set_pipeline(&ip.links);
            pass.dispatch_workgroups(state.slot_groups.0, state.slot_groups.1, 1);
        }
        for p in [&ip.rhs, &ip.matvec, &ip.start] {
            pass.set_pipeline(p);
            pass.dispatch_workgroups(nx, ny, 1);
        }
        pass.set_pipeline(&ip.begin);
        pass.dispatch_workgroups(1, 1, 1);
        for _ in 0..cg.max_iterations {
            pass.set_pipeline(&ip.matvec);
            pass.dispatch_workgroups(nx, ny, 1);
            pass.set_pipeline(&ip.alpha);
            pass.dispatch_workgroups(1, 1, 1);
            pass.set_pipeline(&ip.update);
            pass.dispatch_workgroups(nx, ny, 1);
            pass.set_pipeline(&ip.beta);
            pass.dispatch_workgroups(1, 1, 1);
            pass.set_pipeline(&ip.direction);
            pass.dispatch_workgroups(nx, ny, 1);
        }
        pass.set_pipeline(&ip.finish);
        pass.dispatch_workgroups(nx, ny, 1);
    }
}

/// The implicit integrator's buffers.
#[derive(Debug)]
struct CgState {
    /// Per link slot the system's link data, then per node the solver's vectors.
    vectors: GpuBuffer<[f32; 4]>,
    /// The solve's scalars and per-workgroup partial sums.
    scalars: GpuBuffer<[f32; 4]>,
    bind_group: wgpu::BindGroup,
    max_iterations: u32,
}

/// Workgroup counts `(x, y)` covering `threads` within the per-dimension limit.
fn groups_2d(threads: u64, max_dim: u32) -> Option<(u32, u32)> {
    let groups = threads.div_ceil(WORKGROUP as u64);
    if groups == 0 {
        return Some((0, 0));
    }
    let x = groups.min(max_dim as u64);
    let y = groups.div_ceil(x);
    (y <= max_dim as u64).then_some((x as u32, y as u32))
}

/// One staging buffer of the readback ring.
#[derive(Debug)]
struct Staging {
    buffer: wgpu::Buffer,
    /// 0 pending, 1 mapped, 2 failed.
    status: Arc<AtomicU8>,
    step: u64,
}

/// One scene's GPU buffers and bind groups.
#[derive(Debug)]
pub struct GpuState {
    params: GpuBuffer<GpuParams>,
    disp: GpuBuffer<[f32; 4]>,
    vel: GpuBuffer<[f32; 4]>,
    link_force: GpuBuffer<[f32; 4]>,
    link_ext: GpuBuffer<f32>,
    node_info: GpuBuffer<[u32; 2]>,
    kin: GpuBuffer<[f32; 4]>,
    step_info: wgpu::Buffer,
    entries: GpuBuffer<[u32; 2]>,
    contrib: GpuBuffer<[f32; 4]>,
    ranges: GpuBuffer<GpuRange>,
    sample_out: GpuBuffer<[f32; 4]>,
    ctools: GpuBuffer<GpuContactTool>,
    tool_voxels: GpuBuffer<[u32; 4]>,
    cacc: GpuBuffer<u32>,
    cout: GpuBuffer<[f32; 4]>,
    lattice_bg: wgpu::BindGroup,
    step_bg: wgpu::BindGroup,
    reduce_bg: wgpu::BindGroup,
    ring: Vec<Staging>,
    step_stride: u64,
    kin_stride: usize,
    slot_groups: (u32, u32),
    node_groups: (u32, u32),
    entry_groups: (u32, u32),
    voxel_groups: (u32, u32),
    contact_tools: usize,
    out_slots: usize,
    /// The implicit integrator's buffers, when the scene uses it.
    cg: Option<CgState>,
    /// Host copies of the constants and the contact tool table (for live edits).
    params_host: GpuParams,
    ctools_host: Vec<GpuContactTool>,
}

impl GpuState {
    /// GPU memory this state holds, bytes.
    pub fn memory_bytes(&self) -> u64 {
        [
            self.params.size_bytes(),
            self.disp.size_bytes(),
            self.vel.size_bytes(),
            self.link_force.size_bytes(),
            self.link_ext.size_bytes(),
            self.node_info.size_bytes(),
            self.kin.size_bytes(),
            self.step_info.size(),
            self.entries.size_bytes(),
            self.contrib.size_bytes(),
            self.ranges.size_bytes(),
            self.sample_out.size_bytes(),
            self.ctools.size_bytes(),
            self.tool_voxels.size_bytes(),
            self.cacc.size_bytes(),
            self.cout.size_bytes(),
        ]
        .iter()
        .sum::<u64>()
            + self.ring.iter().map(|s| s.buffer.size()).sum::<u64>()
            + self
                .cg
                .as_ref()
                .map_or(0, |c| c.vectors.size_bytes() + c.scalars.size_bytes())
    }
}

/// Checks a lattice of `nodes` points with `slots_per_node` link slots and `plates` tools
/// against the adapter's limits, before anything is allocated. The refusal names the limit
/// and the largest lattice that fits.
pub fn check_fits(ctx: &GpuContext, nodes: u64, slots_per_node: u64, plates: usize) -> Result<()> {
    let lim = &ctx.limits;
    let f = slots_per_node.max(1);
    let slots = nodes.saturating_mul(f);
    let binding = lim.max_storage_buffer_binding_size.min(lim.max_buffer_size);
    let max_dim = lim.max_compute_workgroups_per_dimension as u64;
    let max_threads = max_dim * max_dim * WORKGROUP as u64;
    let max_slots = (binding / 16).min(max_threads);
    let max_nodes = (max_slots / f).min(u32::MAX as u64);
    let cube = ((max_nodes as f64).cbrt().floor() as u64).saturating_sub(1);
    let refuse = |what: String| {
        Err(Error::TooLargeForGpu {
            adapter: ctx.info.name.clone(),
            what,
            max_nodes,
            max_cube_divisions: cube,
        })
    };
    if slots.saturating_mul(16) > binding {
        return refuse(format!(
            "its {slots} link slots need a {} MiB buffer, over the adapter's largest storage \
             binding of {} MiB",
            slots.saturating_mul(16) / 1048576,
            binding / 1048576
        ));
    }
    if groups_2d(slots, lim.max_compute_workgroups_per_dimension).is_none()
        || nodes > u32::MAX as u64
    {
        return refuse(format!(
            "its {slots} link slots need more workgroups than the adapter can dispatch"
        ));
    }
    if plates > MAX_PLATES {
        return Err(Error::invalid(
            "tool",
            format!("the GPU backend takes at most {MAX_PLATES} tools, the scene has {plates}"),
        ));
    }
    Ok(())
}

/// [`check_fits`] for a scene, without building its model.
pub fn check_scene(ctx: &GpuContext, scene: &crate::Scene) -> Result<()> {
    let o = &scene.object;
    let (nodes, _, slots) = crate::model::lattice::counts(o.divisions, o.neighbours);
    let per = slots.checked_div(nodes).unwrap_or(0);
    check_fits(ctx, nodes, per, scene.tools.len())
}

fn check_model(ctx: &GpuContext, model: &Model) -> Result<()> {
    let nc = model.contact_tools.len();
    if nc > MAX_CONTACT_TOOLS {
        return Err(Error::invalid(
            "tool",
            format!(
                "the GPU backend takes at most {MAX_CONTACT_TOOLS} distance and volume tools, \
                 the scene has {nc}"
            ),
        ));
    }
    let binding = ctx
        .limits
        .max_storage_buffer_binding_size
        .min(ctx.limits.max_buffer_size);
    let acc = contact_acc_words(model) * 4;
    if acc > binding {
        return Err(Error::TooLargeForGpu {
            adapter: ctx.info.name.clone(),
            what: format!(
                "the volume tools' per-node sums need a {} MiB buffer, over the adapter's \
                 largest storage binding of {} MiB",
                acc / 1048576,
                binding / 1048576
            ),
            max_nodes: binding / 8 / (model.contact_tools.len() as u64).max(1),
            max_cube_divisions: 0,
        });
    }
    let lat = &model.lattice;
    debug_assert!(lat.slots_per_node() <= MAX_OFFSETS);
    if model.integrator.is_implicit() {
        let n = lat.node_count() as u64;
        let bytes = (n * lat.slots_per_node() as u64 + 5 * n) * 16;
        if bytes > binding {
            return Err(Error::TooLargeForGpu {
                adapter: ctx.info.name.clone(),
                what: format!(
                    "the implicit solver's vectors need a {} MiB buffer, over the adapter's \
                     largest storage binding of {} MiB",
                    bytes / 1048576,
                    binding / 1048576
                ),
                max_nodes: binding / 16 / (lat.slots_per_node() as u64 + 5),
                max_cube_divisions: 0,
            });
        }
    }
    check_fits(
        ctx,
        lat.node_count() as u64,
        lat.slots_per_node() as u64,
        model.plates.len(),
    )
}

/// Words of the contact accumulator buffer: the largest displacement, a header per contact
/// tool, then two per node per volume tool.
fn contact_acc_words(model: &Model) -> u64 {
    let nvol = model
        .contact_tools
        .iter()
        .filter(|t| matches!(t.kind, ContactKind::Volume(_)))
        .count() as u64;
    let h = CACC_HEADER as u64;
    h + h * model.contact_tools.len() as u64 + 2 * model.lattice.node_count() as u64 * nvol
}

/// The GPU implementation of [`Stepper`].
pub struct GpuStepper {
    ctx: Arc<GpuContext>,
    pipelines: Arc<GpuPipelines>,
    state: GpuState,
    model: Model,
    step: u64,
    tool_override: Vec<Option<ToolState>>,
    in_flight: VecDeque<usize>,
    free: Vec<usize>,
    finished: VecDeque<Sample>,
    latest: Option<Sample>,
    failed: Option<Error>,
    limits: HealthLimits,
    kin_host: Vec<[f32; 4]>,
    /// The stored Voigt extensions are already the current time's (see `StepInfo`).
    ext_current: bool,
    /// Steps per submission at most.
    batch: usize,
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
        let pipelines = Arc::new(GpuPipelines::new(&ctx)?);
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
                 integrator needs {IMPLICIT_STORAGE_BUFFERS} (use integrator = \"symplectic\" \
                 or the CPU backend)",
                ctx.info.name, ctx.limits.max_storage_buffers_per_shader_stage
            )));
        }
        let batch = if model.integrator.is_implicit() {
            let per_step = 5 * model.integrator.max_iterations as usize + 12;
            (IMPLICIT_DISPATCHES_PER_BATCH / per_step).clamp(1, MAX_BATCH)
        } else {
            MAX_BATCH
        };
        let max_dim = max_groups
            .unwrap_or(u32::MAX)
            .clamp(1, ctx.limits.max_compute_workgroups_per_dimension);
        let state = build_state(&ctx, &pipelines, &model, max_dim).ok_or_else(|| {
            Error::Gpu(format!(
                "the dispatch limit {max_dim} is too small for this lattice"
            ))
        })?;
        ctx.take_error()?;
        let extent = model.lattice.extent_m();
        let tools = model.tool_count();
        let mut s = GpuStepper {
            limits: HealthLimits::new(extent, model.h_s),
            free: (0..RING).rev().collect(),
            ctx,
            pipelines,
            state,
            model,
            step: 0,
            tool_override: vec![None; tools],
            in_flight: VecDeque::new(),
            finished: VecDeque::new(),
            latest: None,
            failed: None,
            kin_host: Vec::new(),
            ext_current: true,
            batch,
        };
        s.write_initial_kinematics();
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
        let reach = disp_m
            .iter()
            .map(|u| (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt())
            .fold(0.0, f64::max) as f32;
        self.state.cacc.write(q, 0, &[reach.to_bits()]);
        self.ext_current = true;
        self.write_initial_kinematics();
        Ok(())
    }

    /// Per-slot Voigt extensions, m (blocking readback).
    pub fn voigt_extensions_m(&mut self) -> Vec<f64> {
        self.read_back(
            self.state.link_ext.raw(),
            self.model.lattice.slot_count() * 4,
        )
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64)
        .collect()
    }

    /// Puts constrained nodes at their prescribed state for the current time.
    fn write_initial_kinematics(&mut self) {
        let t = self.time_s();
        let h = self.model.h_s;
        let q = &self.ctx.queue;
        for c in &self.model.constraints {
            let d = c.track.at(t);
            let v = c.track.chord_velocity(t - h, h);
            for &n in &c.nodes {
                let m = self.model.lattice.mass_kg[n as usize];
                self.state.disp.write(
                    q,
                    n as usize,
                    &[[d[0] as f32, d[1] as f32, d[2] as f32, (1.0 / m) as f32]],
                );
                self.state.vel.write(
                    q,
                    n as usize,
                    &[[v[0] as f32, v[1] as f32, v[2] as f32, 0.0]],
                );
            }
        }
    }

    /// Fills the host kinematics for `steps` steps from the current one into slot 0..,
    /// or (for `steps == 0`) the reserved sample slot, and uploads them.
    fn upload_kinematics(&mut self, steps: usize) {
        let stride = self.state.kin_stride;
        let h = self.model.h_s;
        let runs = steps.max(1);
        self.kin_host.clear();
        self.kin_host.reserve(runs * stride);
        for j in 0..runs {
            let t = (self.step + j as u64) as f64 * h;
            for (k, slot) in self.model.tool_slots.iter().enumerate() {
                if let ToolSlot::Plate(i) = *slot {
                    let p = &self.model.plates[i];
                    let (pos, vel) = match self.tool_override[k] {
                        Some(s) => (s.position_at(t), s.velocity_m_s),
                        None => (p.track.at(t), p.track.chord_velocity(t - h, h)),
                    };
                    self.kin_host.push(v4(pos));
                    self.kin_host.push(v4(vel));
                }
            }
            for c in &self.model.constraints {
                self.kin_host.push(v4(c.track.at(t + h)));
                self.kin_host.push(v4(c.track.chord_velocity(t, h)));
            }
            for (k, slot) in self.model.tool_slots.iter().enumerate() {
                if let ToolSlot::Contact(i) = *slot {
                    let mut pose = self.model.contact_tools[i].pose_at(t, h);
                    if let Some(s) = self.tool_override[k] {
                        pose.position_m = glam::DVec3::from_array(s.position_at(t));
                        pose.velocity_m_s = glam::DVec3::from_array(s.velocity_m_s);
                    }
                    let q = pose.rotation;
                    self.kin_host.push(v4(pose.position_m.to_array()));
                    self.kin_host.push(v4(pose.velocity_m_s.to_array()));
                    self.kin_host
                        .push([q.x as f32, q.y as f32, q.z as f32, q.w as f32]);
                }
            }
            if self.model.integrator.is_implicit() {
                for (k, slot) in self.model.tool_slots.iter().enumerate() {
                    if let ToolSlot::Plate(i) = *slot {
                        let next = match self.tool_override[k] {
                            Some(s) => s.position_at(t + h),
                            None => self.model.plates[i].track.at(t + h),
                        };
                        self.kin_host.push(v4(next));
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
        let staging = if sample {
            Some(self.take_staging()?)
        } else {
            None
        };
        self.upload_kinematics(steps);
        if self.ext_current {
            self.mark_ext_current(1);
        }
        let mut encoder = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("step batch"),
            });
        self.pipelines
            .encode(&self.state, &mut encoder, steps, sample);
        if let Some(k) = staging {
            let size = self.state.sample_out.size_bytes();
            encoder.copy_buffer_to_buffer(
                self.state.sample_out.raw(),
                0,
                &self.state.ring[k].buffer,
                0,
                size,
            );
        }
        self.ctx.queue.submit([encoder.finish()]);
        if let Some(k) = staging {
            let s = &mut self.state.ring[k];
            s.step = self.step;
            s.status.store(0, Ordering::Release);
            let flag = s.status.clone();
            s.buffer.map_async(wgpu::MapMode::Read, .., move |r| {
                flag.store(if r.is_ok() { 1 } else { 2 }, Ordering::Release);
            });
            self.in_flight.push_back(k);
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
    fn mark_ext_current(&self, value: u32) {
        let stride = self.state.kin_stride;
        for slot in [0, MAX_BATCH] {
            let info = GpuStepInfo {
                kin_base: (slot * stride) as u32,
                step: slot as u32,
                commit: (slot < MAX_BATCH) as u32,
                ext_current: value,
            };
            let at = slot as u64 * self.state.step_stride;
            self.ctx
                .queue
                .write_buffer(&self.state.step_info, at, bytemuck::bytes_of(&info));
        }
    }

    /// A free staging buffer, waiting for the oldest in flight when all are busy.
    fn take_staging(&mut self) -> Result<usize> {
        if let Some(k) = self.free.pop() {
            return Ok(k);
        }
        self.collect(true)?;
        self.free
            .pop()
            .ok_or_else(|| Error::Gpu("no staging buffer came back".into()))
    }

    /// Moves finished samples from the ring to `finished`; with `block`, waits for at
    /// least the oldest one.
    fn collect(&mut self, block: bool) -> Result<()> {
        let poll = if block {
            wgpu::PollType::wait_indefinitely()
        } else {
            wgpu::PollType::Poll
        };
        self.ctx
            .device
            .poll(poll)
            .map_err(|e| Error::Gpu(e.to_string()))?;
        while let Some(&k) = self.in_flight.front() {
            match self.state.ring[k].status.load(Ordering::Acquire) {
                0 => break,
                2 => return Err(Error::Gpu("mapping a sample buffer failed".into())),
                _ => {}
            }
            self.in_flight.pop_front();
            let values: Vec<f32> = {
                let view = self.state.ring[k]
                    .buffer
                    .get_mapped_range(..)
                    .map_err(|e| Error::Gpu(format!("reading a sample: {e}")))?;
                bytemuck::cast_slice::<u8, f32>(&view).to_vec()
            };
            self.state.ring[k].buffer.unmap();
            self.free.push(k);
            let s = self.decode(&values, self.state.ring[k].step);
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
        self.ctx.take_error()
    }

    fn decode(&self, v: &[f32], step: u64) -> Sample {
        let np = self.model.plates.len();
        let nct = self.model.contact_tools.len();
        let nc = self.model.constraints.len();
        let at = |slot: usize, c: usize| v[slot * 4 + c] as f64;
        let big = |x: f64| if x >= 3.0e38 { f64::INFINITY } else { x };
        let cbase = np + 2 * nct;
        let health = cbase + nc;
        let mut s = Sample {
            time_s: step as f64 * self.model.h_s,
            step,
            constraint_force_n: (0..nc)
                .map(|c| [at(cbase + c, 0), at(cbase + c, 1), at(cbase + c, 2)])
                .collect(),
            max_displacement_m: big(at(health, 0)).sqrt(),
            max_speed_m_s: big(at(health, 1)).sqrt(),
            ..Sample::default()
        };
        for slot in &self.model.tool_slots {
            let (k, point) = match *slot {
                ToolSlot::Plate(i) => (i, None),
                ToolSlot::Contact(i) => {
                    let k = np + 2 * i;
                    let p =
                        (at(k + 1, 3) > 0.0).then(|| [at(k + 1, 0), at(k + 1, 1), at(k + 1, 2)]);
                    (k, p)
                }
            };
            s.tool_force_n.push([-at(k, 0), -at(k, 1), -at(k, 2)]);
            s.tool_penetration.push(at(k, 3));
            s.tool_point_m.push(point);
        }
        s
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

    /// Blocking copy of `bytes` bytes of a state buffer.
    fn read_back(&self, src: &wgpu::Buffer, bytes: usize) -> Vec<u8> {
        let bytes = (bytes.max(4) as u64).div_ceil(4) * 4;
        let dst = self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("state readback"),
            size: bytes,
            usage: U::MAP_READ | U::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("state readback"),
            });
        enc.copy_buffer_to_buffer(src, 0, &dst, 0, bytes);
        self.ctx.queue.submit([enc.finish()]);
        dst.map_async(wgpu::MapMode::Read, .., |_| {});
        let _ = self.ctx.device.poll(wgpu::PollType::wait_indefinitely());
        let out = match dst.get_mapped_range(..) {
            Ok(view) => view.to_vec(),
            Err(_) => vec![0u8; bytes as usize],
        };
        dst.unmap();
        out
    }

    fn read_vec4(&self, buf: &GpuBuffer<[f32; 4]>) -> Vec<[f64; 3]> {
        let n = self.model.lattice.node_count();
        let raw = self.read_back(buf.raw(), n * 16);
        bytemuck::cast_slice::<u8, [f32; 4]>(&raw)
            .iter()
            .take(n)
            .map(|v| [v[0] as f64, v[1] as f64, v[2] as f64])
            .collect()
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

/// Bind group entries binding `buffers[i]` whole at binding `i`.
fn whole_buffers<'a>(buffers: &[&'a wgpu::Buffer]) -> Vec<wgpu::BindGroupEntry<'a>> {
    buffers
        .iter()
        .enumerate()
        .map(|(i, b)| wgpu::BindGroupEntry {
            binding: i as u32,
            resource: b.as_entire_binding(),
        })
        .collect()
}

fn v4(v: [f64; 3]) -> [f32; 4] {
    [v[0] as f32, v[1] as f32, v[2] as f32, 0.0]
}

fn build_state(
    ctx: &GpuContext,
    pipes: &GpuPipelines,
    model: &Model,
    max_dim: u32,
) -> Option<GpuState> {
    let d = &ctx.device;
    let lat = &model.lattice;
    let n = lat.node_count();
    let f = lat.slots_per_node();
    let nt = model.plates.len();
    let nc = model.constraints.len();

    // Sample entries: per plate its surface nodes, then per constraint its nodes.
    let mut entries: Vec<[u32; 2]> = Vec::new();
    let mut ranges: Vec<GpuRange> = Vec::new();
    for t in 0..nt {
        let start = entries.len() as u32;
        entries.extend(lat.surface.iter().map(|&i| [i, t as u32]));
        ranges.push(GpuRange {
            start,
            end: entries.len() as u32,
            mode: 0,
            pad: 0,
        });
    }
    // Per distance or volume tool: its result (force and penetration), then its point.
    const CONTACT_CODE: u32 = 0x4000_0000;
    for j in 0..model.contact_tools.len() {
        for part in 0..2u32 {
            let start = entries.len() as u32;
            entries.push([0, CONTACT_CODE + 2 * j as u32 + part]);
            ranges.push(GpuRange {
                start,
                end: start + 1,
                mode: 0,
                pad: 0,
            });
        }
    }
    for (c, con) in model.constraints.iter().enumerate() {
        let start = entries.len() as u32;
        entries.extend(con.nodes.iter().map(|&i| [i, (nt + c) as u32]));
        ranges.push(GpuRange {
            start,
            end: entries.len() as u32,
            mode: 0,
            pad: 0,
        });
    }
    let node_groups = groups_2d(n as u64, max_dim)?;
    let health_partials = node_groups.0 as usize * node_groups.1.max(1) as usize;
    ranges.push(GpuRange {
        start: entries.len() as u32,
        end: (entries.len() + health_partials) as u32,
        mode: 1,
        pad: 0,
    });
    let out_slots = ranges.len();
    let ncontact = model.contact_tools.len();
    let implicit = model.integrator.is_implicit();
    let plates_next = 2 * (nt + nc) + 3 * ncontact;
    let kin_stride = (plates_next + if implicit { nt } else { 0 }).max(1);

    // Contact tools: their table, voxels (all tools together) and accumulator layout.
    let mut ctools = Vec::with_capacity(ncontact);
    let mut voxel_recs: Vec<[u32; 4]> = Vec::new();
    let mut acc_next = CACC_HEADER + CACC_HEADER * ncontact as u32;
    for (j, t) in model.contact_tools.iter().enumerate() {
        let half = t.shape.half_extents_m();
        let mut g = GpuContactTool {
            half: [half.x as f32, half.y as f32, half.z as f32, 0.0],
            coeffs: [t.lambda as f32, t.mu as f32, 0.0, 0.0],
            ..Default::default()
        };
        if let ContactKind::Volume(vox) = &t.kind {
            g.info = [1, voxel_recs.len() as u32, vox.voxels.len() as u32, 0];
            g.dims = [vox.dims[0], vox.dims[1], vox.dims[2], acc_next];
            g.coeffs[2] = vox.voxel_m as f32;
            g.coeffs[3] = vox.voxel_volume_m3() as f32;
            acc_next += 2 * n as u32;
            voxel_recs.extend(vox.voxels.iter().map(|v| {
                let b = v.boundary.map(|c| (c + 1) as u32);
                [
                    v.idx[0],
                    v.idx[1],
                    v.idx[2],
                    b[0] | (b[1] << 2) | (b[2] << 4) | ((j as u32) << 8),
                ]
            }));
        }
        ctools.push(g);
    }
    let has_volume = voxel_recs.is_empty() as u32 ^ 1;

    let mut params = GpuParams {
        points: [lat.points[0], lat.points[1], lat.points[2], n as u32],
        counts: [f as u32, nt as u32, nc as u32, kin_stride as u32],
        flags: [
            model.gravity.is_some() as u32,
            model.floor.is_some() as u32,
            entries.len() as u32,
            entries.len() as u32,
        ],
        spacing_h: [
            lat.spacing_m[0] as f32,
            lat.spacing_m[1] as f32,
            lat.spacing_m[2] as f32,
            model.h_s as f32,
        ],
        coeffs: [
            model.coeffs.t_rate as f32,
            model.coeffs.t_ext as f32,
            model.coeffs.x_rate as f32,
            model.coeffs.x_keep as f32,
        ],
        gravity: v4(model.gravity.unwrap_or([0.0; 3])),
        floor_point: [0.0; 4],
        floor_normal: [0.0; 4],
        contact: [
            ncontact as u32,
            has_volume,
            (2 * (nt + nc)) as u32,
            voxel_recs.len() as u32,
        ],
        implicit: [
            implicit as u32,
            model.integrator.max_iterations,
            health_partials as u32,
            plates_next as u32,
        ],
        implicit_f: [
            (model.integrator.tolerance * model.integrator.tolerance) as f32,
            (model.h_s * model.coeffs.implicit_damping_n_s_per_m()) as f32,
            (model.h_s * model.h_s) as f32,
            0.0,
        ],
        offsets: [[0; 4]; MAX_OFFSETS],
        offset_rest: [[0.0; 4]; MAX_OFFSETS],
        plates: [GpuPlate::default(); MAX_PLATES],
    };
    if let Some(fl) = &model.floor {
        params.floor_point = [
            fl.point[0] as f32,
            fl.point[1] as f32,
            fl.point[2] as f32,
            fl.lambda as f32,
        ];
        params.floor_normal = [
            fl.normal[0] as f32,
            fl.normal[1] as f32,
            fl.normal[2] as f32,
            fl.mu as f32,
        ];
    }
    for o in 0..f {
        let dd = lat.offsets[o];
        params.offsets[o] = [
            dd[0] as i32,
            dd[1] as i32,
            dd[2] as i32,
            lat.offset_delta[o] as i32,
        ];
        let r = lat.offset_rest_vec_m[o];
        params.offset_rest[o] = [
            r[0] as f32,
            r[1] as f32,
            r[2] as f32,
            lat.offset_rest_len_m[o] as f32,
        ];
    }
    for (t, p) in model.plates.iter().enumerate() {
        params.plates[t] = GpuPlate {
            normal_lambda: [
                p.normal[0] as f32,
                p.normal[1] as f32,
                p.normal[2] as f32,
                p.lambda as f32,
            ],
            mu: [p.mu as f32, 0.0, 0.0, 0.0],
        };
    }

    let disp_init: Vec<[f32; 4]> = lat
        .mass_kg
        .iter()
        .map(|m| [0.0, 0.0, 0.0, (1.0 / m) as f32])
        .collect();
    let info: Vec<[u32; 2]> = lat
        .node_mask
        .iter()
        .zip(&model.node_constraint)
        .map(|(&m, &c)| [m, c])
        .collect();

    let state_usage = U::STORAGE | U::COPY_DST | U::COPY_SRC;
    let params_buf =
        GpuBuffer::from_slice(d, "scene constants", &[params], U::UNIFORM | U::COPY_DST);
    let disp = GpuBuffer::from_slice(
        d,
        "node displacement and inverse mass",
        &disp_init,
        state_usage,
    );
    let vel = GpuBuffer::zeroed(d, "node velocity", n, state_usage);
    let link_force = GpuBuffer::zeroed(d, "link force on end a", n * f, U::STORAGE);
    let link_ext = GpuBuffer::zeroed(d, "link Voigt extension", n * f, state_usage);
    let node_info =
        GpuBuffer::from_slice(d, "node neighbour mask and constraint", &info, U::STORAGE);
    let kin = GpuBuffer::zeroed(
        d,
        "per-step tool and constraint kinematics",
        (MAX_BATCH + 1) * kin_stride,
        U::STORAGE | U::COPY_DST,
    );
    let align = ctx.limits.min_uniform_buffer_offset_alignment.max(16) as u64;
    let mut step_bytes = vec![0u8; ((MAX_BATCH + 1) as u64 * align) as usize];
    for j in 0..=MAX_BATCH {
        let info = GpuStepInfo {
            kin_base: (j * kin_stride) as u32,
            step: j as u32,
            // Link state advances except in the reserved no-step sample slot.
            commit: (j < MAX_BATCH) as u32,
            ext_current: 0,
        };
        let at = (j as u64 * align) as usize;
        step_bytes[at..at + 16].copy_from_slice(bytemuck::bytes_of(&info));
    }
    let step_info = wgpu::util::DeviceExt::create_buffer_init(
        d,
        &wgpu::util::BufferInitDescriptor {
            label: Some("per-step info"),
            contents: &step_bytes,
            usage: U::UNIFORM | U::COPY_DST,
        },
    );
    let entries_buf = GpuBuffer::from_slice(d, "sample entries", &entries, U::STORAGE);
    let contrib = GpuBuffer::zeroed(
        d,
        "sample contributions",
        entries.len() + health_partials,
        U::STORAGE,
    );
    let ranges_buf = GpuBuffer::from_slice(d, "sample slot ranges", &ranges, U::STORAGE);
    let ctools_buf = GpuBuffer::from_slice(d, "contact tools", &ctools, U::STORAGE | U::COPY_DST);
    let voxels_buf = GpuBuffer::from_slice(d, "contact tool voxels", &voxel_recs, U::STORAGE);
    let cacc = GpuBuffer::zeroed(
        d,
        "contact sums (overlap, proxy faces, per-node weights)",
        acc_next as usize,
        U::STORAGE | U::COPY_DST,
    );
    let cout = GpuBuffer::zeroed(
        d,
        "contact results per tool",
        6 * ncontact,
        U::STORAGE | U::COPY_DST,
    );
    let sample_out = GpuBuffer::zeroed(d, "sample forces", out_slots, U::STORAGE | U::COPY_SRC);
    let ring = (0..RING)
        .map(|k| Staging {
            buffer: d.create_buffer(&wgpu::BufferDescriptor {
                label: Some(&format!("sample staging {k}")),
                size: sample_out.size_bytes(),
                usage: U::MAP_READ | U::COPY_DST,
                mapped_at_creation: false,
            }),
            status: Arc::new(AtomicU8::new(0)),
            step: 0,
        })
        .collect();

    let lattice_bg = d.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("lattice state"),
        layout: &pipes.lattice_layout,
        entries: &whole_buffers(&[
            params_buf.raw(),
            disp.raw(),
            vel.raw(),
            link_force.raw(),
            link_ext.raw(),
            node_info.raw(),
        ]),
    });
    let mut step_entries = whole_buffers(&[
        kin.raw(),
        &step_info,
        entries_buf.raw(),
        contrib.raw(),
        ctools_buf.raw(),
        voxels_buf.raw(),
        cacc.raw(),
        cout.raw(),
    ]);
    // The per-step info is bound 16 bytes at a time, at a dynamic offset.
    step_entries[1].resource = wgpu::BindingResource::Buffer(wgpu::BufferBinding {
        buffer: &step_info,
        offset: 0,
        size: NonZeroU64::new(16),
    });
    let step_bg = d.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("per-step kinematics and sample"),
        layout: &pipes.step_layout,
        entries: &step_entries,
    });
    let reduce_bg = d.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("sample reduction"),
        layout: &pipes.reduce_layout,
        entries: &whole_buffers(&[ranges_buf.raw(), contrib.raw(), sample_out.raw()]),
    });
    let cg = match (&pipes.implicit, implicit) {
        (Some(ip), true) => {
            let vectors = GpuBuffer::zeroed(
                d,
                "implicit solver: link data and node vectors",
                n * f + 5 * n,
                U::STORAGE,
            );
            let scalars = GpuBuffer::zeroed(
                d,
                "implicit solver: scalars and partial sums",
                2 + health_partials,
                U::STORAGE,
            );
            let bind_group = d.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("implicit solver"),
                layout: &ip.layout,
                entries: &whole_buffers(&[vectors.raw(), scalars.raw()]),
            });
            Some(CgState {
                vectors,
                scalars,
                bind_group,
                max_iterations: model.integrator.max_iterations,
            })
        }
        _ => None,
    };
    Some(GpuState {
        params_host: params,
        ctools_host: ctools.clone(),
        cg,
        slot_groups: groups_2d((n * f) as u64, max_dim)?,
        node_groups,
        entry_groups: groups_2d(entries.len() as u64, max_dim)?,
        voxel_groups: groups_2d(voxel_recs.len() as u64, max_dim)?,
        contact_tools: ncontact,
        ctools: ctools_buf,
        tool_voxels: voxels_buf,
        cacc,
        cout,
        params: params_buf,
        disp,
        vel,
        link_force,
        link_ext,
        node_info,
        kin,
        step_info,
        entries: entries_buf,
        contrib,
        ranges: ranges_buf,
        sample_out,
        lattice_bg,
        step_bg,
        reduce_bg,
        ring,
        step_stride: align,
        kin_stride,
        out_slots,
    })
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

    fn poll_samples(&mut self) -> Vec<Sample> {
        let _ = self.collect(false);
        self.finished.drain(..).collect()
    }

    fn finish(&mut self) -> Result<()> {
        while !self.in_flight.is_empty() {
            self.collect(true)?;
        }
        self.ctx.take_error()?;
        self.fail_check()
    }

    fn latest_sample(&mut self) -> Option<Sample> {
        let _ = self.collect(false);
        self.latest.clone()
    }

    fn set_tool_state(&mut self, tool: usize, state: Option<ToolState>) {
        if let Some(slot) = self.tool_override.get_mut(tool) {
            *slot = state;
        }
    }

    fn positions_m(&mut self) -> Vec<[f64; 3]> {
        let disp = self.read_vec4(&self.state.disp);
        self.model
            .lattice
            .rest_m
            .iter()
            .zip(disp)
            .map(|(r, u)| [r[0] + u[0], r[1] + u[1], r[2] + u[2]])
            .collect()
    }

    fn set_live_parameters(&mut self, p: &crate::stepper::LiveParams) -> Result<()> {
        p.apply(&mut self.model)?;
        let m = &self.model;
        let st = &mut self.state;
        st.params_host.coeffs = [
            m.coeffs.t_rate as f32,
            m.coeffs.t_ext as f32,
            m.coeffs.x_rate as f32,
            m.coeffs.x_keep as f32,
        ];
        st.params_host.implicit_f[1] = (m.h_s * m.coeffs.implicit_damping_n_s_per_m()) as f32;
        match m.tool_slots[p.tool] {
            ToolSlot::Plate(i) => {
                st.params_host.plates[i].normal_lambda[3] = p.lambda as f32;
                st.params_host.plates[i].mu[0] = p.mu as f32;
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

    fn gpu_displacements(&self) -> Option<(Arc<GpuContext>, wgpu::Buffer)> {
        Some((self.ctx.clone(), self.state.disp.raw().clone()))
    }

    fn velocities_m_s(&mut self) -> Vec<[f64; 3]> {
        self.read_vec4(&self.state.vel)
    }
}
