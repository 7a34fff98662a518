//! The compute pipelines: stateless, built once per device, shared by every scene on it
//! (`Arc<GpuPipelines>`). One [`ComputeKernel`] per WGSL kernel owns its pipeline and its
//! dispatch; the bind-group layouts come from the shaders by naga reflection
//! ([`super::bindings`]).

use std::sync::OnceLock;

use super::GpuContext;
use super::bindings::{self, BindGroupSpec, Layouts};
use super::shaders::{self, Kernel};
use super::state::{Dispatch, GpuState};
use crate::error::{Error, Result};
use crate::schedule::{self, Folds, Phase, StepShape};

/// One compute kernel: its pipeline and what it is dispatched over.
#[derive(Debug)]
pub struct ComputeKernel {
    /// The kernel's name (its file stem in `shaders/`).
    pub name: &'static str,
    pipeline: wgpu::ComputePipeline,
    over: Dispatch,
}

impl ComputeKernel {
    fn build(
        d: &wgpu::Device,
        k: &Kernel,
        layout: &wgpu::PipelineLayout,
        over: Dispatch,
    ) -> ComputeKernel {
        let module = d.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(k.name),
            source: wgpu::ShaderSource::Wgsl(k.module_source().into()),
        });
        let pipeline = d.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(k.name),
            layout: Some(layout),
            module: &module,
            entry_point: Some("main"),
            compilation_options: Default::default(),
            cache: None,
        });
        ComputeKernel {
            name: k.name,
            pipeline,
            over,
        }
    }

    /// Records this kernel over its threads for `state` (nothing when there are none)
    /// and counts the dispatch in `state`.
    pub fn dispatch(&self, state: &GpuState, pass: &mut wgpu::ComputePass<'_>) {
        let (x, y) = state.groups(self.over);
        if x > 0 {
            pass.set_pipeline(&self.pipeline);
            pass.dispatch_workgroups(x, y, 1);
            state.dispatches.set(state.dispatches.get() + 1);
        }
    }
}

impl ComputeKernel {
    /// Records this kernel dispatched with the workgroup counts at `offset` bytes in
    /// `args` (written on the GPU) and counts the dispatch in `state`.
    pub fn dispatch_indirect(
        &self,
        state: &GpuState,
        pass: &mut wgpu::ComputePass<'_>,
        args: &wgpu::Buffer,
        offset: u64,
    ) {
        pass.set_pipeline(&self.pipeline);
        pass.dispatch_workgroups_indirect(args, offset);
        state.dispatches.set(state.dispatches.get() + 1);
    }
}

/// The uniform bound at a dynamic offset (one [`super::layout::GpuStepInfo`] per step).
const DYNAMIC: &[&str] = &["step_info"];

/// The compute pipelines and bind group layouts; independent of any scene.
#[derive(Debug)]
pub struct GpuPipelines {
    pub(super) links: ComputeKernel,
    pub(super) cells: ComputeKernel,
    pub(super) nodes: ComputeKernel,
    pub(super) sample_nodes: ComputeKernel,
    pub(super) health: ComputeKernel,
    pub(super) reduce: ComputeKernel,
    pub(super) voxel_overlap: ComputeKernel,
    pub(super) contact_force: ComputeKernel,
    /// The fused kernels ([`super::fused`]), compiled on first use (a scene that never
    /// runs fused does not pay for them): explicit, then implicit.
    fused: [OnceLock<ComputeKernel>; 2],
    /// What the fused kernels are built with.
    device: wgpu::Device,
    lattice_pl: wgpu::PipelineLayout,
    implicit_pl: Option<wgpu::PipelineLayout>,
    pub(super) layouts: Layouts,
    /// The implicit integrator's kernels (`None` on an adapter that cannot bind their
    /// storage buffers).
    pub(super) implicit: Option<ImplicitPipelines>,
    /// Storage buffers per shader stage the implicit kernels bind.
    pub(super) implicit_storage_buffers: u32,
}

/// The implicit integrator's pipelines (`shaders/implicit_*.wgsl`, `shaders/cg/`).
#[derive(Debug)]
pub struct ImplicitPipelines {
    pub(super) links: ComputeKernel,
    pub(super) rhs: ComputeKernel,
    pub(super) matvec: ComputeKernel,
    pub(super) start: ComputeKernel,
    pub(super) begin: ComputeKernel,
    pub(super) alpha: ComputeKernel,
    pub(super) update: ComputeKernel,
    pub(super) beta: ComputeKernel,
    pub(super) search: ComputeKernel,
    pub(super) finish: ComputeKernel,
    /// The gated solve's kernels (`None` on an adapter without indirect execution, or
    /// that cannot bind their buffers: every iteration is then dispatched).
    pub(super) gated: Option<GatedPipelines>,
}

/// The gated solve ([`shaders::CG_OPEN`], [`shaders::CG_GATE`]): each iteration's kernels
/// dispatched indirectly with the workgroup counts the iteration before it wrote, zero
/// once the solve has finished.
#[derive(Debug)]
pub struct GatedPipelines {
    pub(super) open: ComputeKernel,
    pub(super) gate: ComputeKernel,
    /// Group 3 of `cg_open` (both parities' argument buffers) and of `cg_gate` (one).
    pub(super) open_layout: (BindGroupSpec, wgpu::BindGroupLayout),
    pub(super) gate_layout: (BindGroupSpec, wgpu::BindGroupLayout),
}

/// The bindings every kernel of `kernels` declares, merged by group (naga reflection of
/// the WGSL; no GPU needed).
pub fn reflect_kernels(kernels: &[Kernel]) -> Result<bindings::GroupSpecs> {
    let mut all = Vec::with_capacity(kernels.len());
    for k in kernels {
        let src = k.module_source();
        let module = naga::front::wgsl::parse_str(&src)
            .map_err(|e| Error::Gpu(format!("{}: {}", k.name, e.emit_to_string(&src))))?;
        all.push(bindings::reflect(&module));
    }
    bindings::merge(all).map_err(Error::Gpu)
}

/// The lattice kernels (groups 0 and 1; the implicit ones add group 2; the gated solve's
/// two, each with a group 3 of its own, are not among them).
pub fn lattice_kernels() -> Vec<Kernel> {
    shaders::ALL
        .iter()
        .copied()
        .filter(|k| k.uses_common && !is_gate(k))
        .collect()
}

/// Whether `k` is one of the gated solve's kernels (group 3 bound).
fn is_gate(k: &Kernel) -> bool {
    [shaders::CG_OPEN.name, shaders::CG_GATE.name].contains(&k.name)
}

impl GpuPipelines {
    /// Compiles every kernel for `ctx`'s device.
    pub fn new(ctx: &GpuContext) -> Result<GpuPipelines> {
        let d = &ctx.device;
        let lattice_specs = reflect_kernels(&lattice_kernels())?;
        let reduce_specs = reflect_kernels(&[shaders::REDUCE])?;
        let group = |specs: &bindings::GroupSpecs, g: u32| {
            specs
                .get(&g)
                .cloned()
                .ok_or_else(|| Error::Gpu(format!("the kernels declare no @group({g}) bindings")))
        };
        let (lat0, lat1, lat2) = (
            group(&lattice_specs, 0)?,
            group(&lattice_specs, 1)?,
            group(&lattice_specs, 2)?,
        );
        let red0 = group(&reduce_specs, 0)?;
        let need = lat0.storage_count() + lat1.storage_count();
        let implicit_need = need + lat2.storage_count();
        let have = ctx.limits.max_storage_buffers_per_shader_stage;
        if have < need {
            return Err(Error::Gpu(format!(
                "the adapter {} binds {have} storage buffers per shader stage; the kernels need {need}",
                ctx.info.name
            )));
        }
        let make = |label: &str, spec: BindGroupSpec| {
            let layout = d.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(label),
                entries: &spec.layout_entries(DYNAMIC),
            });
            (spec, layout)
        };
        let lattice = make("lattice state layout", lat0);
        let step = make("per-step kinematics and sample layout", lat1);
        let reduce = make("sample reduction layout", red0);
        let implicit_layout = (have >= implicit_need).then(|| make("implicit solver layout", lat2));
        let lattice_pl = d.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("lattice kernels"),
            bind_group_layouts: &[Some(&lattice.1), Some(&step.1)],
            immediate_size: 0,
        });
        let reduce_pl = d.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("reduce kernel"),
            bind_group_layouts: &[Some(&reduce.1)],
            immediate_size: 0,
        });
        let build =
            |k: &Kernel, pl: &wgpu::PipelineLayout, over| ComputeKernel::build(d, k, pl, over);
        let implicit_pl = implicit_layout.as_ref().map(|(_, il)| {
            d.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("implicit integrator kernels"),
                bind_group_layouts: &[Some(&lattice.1), Some(&step.1), Some(il)],
                immediate_size: 0,
            })
        });
        let implicit = implicit_pl.as_ref().map(|pl| ImplicitPipelines {
            links: build(&shaders::IMPLICIT_LINKS, pl, Dispatch::Slots),
            rhs: build(&shaders::IMPLICIT_RHS, pl, Dispatch::Nodes),
            matvec: build(&shaders::CG_MATVEC, pl, Dispatch::Nodes),
            start: build(&shaders::CG_START, pl, Dispatch::Nodes),
            begin: build(&shaders::CG_BEGIN, pl, Dispatch::One),
            alpha: build(&shaders::CG_ALPHA, pl, Dispatch::One),
            update: build(&shaders::CG_UPDATE, pl, Dispatch::Nodes),
            beta: build(&shaders::CG_BETA, pl, Dispatch::One),
            search: build(&shaders::CG_SEARCH, pl, Dispatch::Nodes),
            finish: build(&shaders::IMPLICIT_FINISH, pl, Dispatch::Nodes),
            gated: None,
        });
        let mut implicit = implicit;
        if let (Some(ip), Some(il)) = (implicit.as_mut(), implicit_layout.as_ref()) {
            ip.gated = build_gated(ctx, [&lattice.1, &step.1, &il.1], have - implicit_need)?;
        }
        let gated_layouts = implicit
            .as_ref()
            .and_then(|ip| ip.gated.as_ref())
            .map(|g| [g.open_layout.clone(), g.gate_layout.clone()]);
        let p = GpuPipelines {
            implicit,
            links: build(&shaders::LINKS, &lattice_pl, Dispatch::Slots),
            cells: build(&shaders::CELLS, &lattice_pl, Dispatch::Cells),
            nodes: build(&shaders::NODES, &lattice_pl, Dispatch::Nodes),
            sample_nodes: build(&shaders::SAMPLE_NODES, &lattice_pl, Dispatch::Entries),
            health: build(&shaders::HEALTH, &lattice_pl, Dispatch::Nodes),
            reduce: build(&shaders::REDUCE, &reduce_pl, Dispatch::OutSlots),
            voxel_overlap: build(&shaders::VOXEL_OVERLAP, &lattice_pl, Dispatch::Voxels),
            contact_force: build(&shaders::CONTACT_FORCE, &lattice_pl, Dispatch::ContactTools),
            fused: [OnceLock::new(), OnceLock::new()],
            device: d.clone(),
            lattice_pl,
            implicit_pl,
            layouts: Layouts {
                lattice,
                step,
                reduce,
                implicit: implicit_layout,
                gated: gated_layouts,
            },
            implicit_storage_buffers: implicit_need,
        };
        ctx.take_error()?;
        Ok(p)
    }

    /// The fused kernel of the explicit or implicit integrator, compiled on the first call
    /// (an error from the device names it).
    pub(super) fn fused_kernel(&self, ctx: &GpuContext, implicit: bool) -> Result<&ComputeKernel> {
        let layout = if implicit {
            self.implicit_pl.as_ref().ok_or_else(|| {
                Error::Gpu("the adapter cannot bind the implicit integrator's buffers".into())
            })?
        } else {
            &self.lattice_pl
        };
        let cell = &self.fused[implicit as usize];
        if let Some(k) = cell.get() {
            return Ok(k);
        }
        let k = if implicit {
            &shaders::FUSED_IMPLICIT
        } else {
            &shaders::FUSED
        };
        let built = ComputeKernel::build(&self.device, k, layout, Dispatch::One);
        ctx.take_error()
            .map_err(|e| Error::Gpu(format!("building the {} kernel: {e}", k.name)))?;
        Ok(cell.get_or_init(|| built))
    }

    /// Encodes `steps` steps starting at batch-local kinematics slot 0; when `sample` is
    /// set, the forces at the first step's start are reduced into the sample buffer (with
    /// `steps == 0`, using the reserved no-commit step slot).
    pub(super) fn encode(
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
        // The stepper builds the fused kernel when it chooses it (`fused_kernel`).
        let fused = self.fused[state.cg.is_some() as usize].get();
        if let (true, true, Some(k)) = (state.fused, steps > 0, fused) {
            self.encode_fused(k, state, &mut pass, sample);
            return;
        }
        let runs = steps.max(sample as usize);
        let implicit = self.implicit.is_some() && state.cg.is_some();
        for j in 0..runs {
            let slot = if steps == 0 { super::MAX_BATCH } else { j };
            let shape = StepShape {
                implicit,
                sample: sample && j == 0,
                commit: steps > 0,
                // The link kernel reads whether to move the extensions on from the step's
                // info (`ext_current`), written by the host.
                advance_links: true,
                constraints: state.has_constraints,
            };
            for &phase in schedule::step(shape, Folds::NONE).phases() {
                self.encode_phase(phase, state, &mut pass, slot);
            }
        }
    }

    /// Records one phase of the step in batch-local kinematics slot `slot`.
    fn encode_phase(
        &self,
        phase: Phase,
        state: &GpuState,
        pass: &mut wgpu::ComputePass<'_>,
        slot: usize,
    ) {
        match phase {
            Phase::ToolPoses => {
                let offset = (slot as u64 * state.step_stride) as u32;
                pass.set_bind_group(1, &state.step_bg, &[offset]);
            }
            Phase::Links { .. } => self.links.dispatch(state, pass),
            // Nothing in a scene without a volume term.
            Phase::Cells => self.cells.dispatch(state, pass),
            Phase::Contact => {
                self.voxel_overlap.dispatch(state, pass);
                self.contact_force.dispatch(state, pass);
            }
            Phase::Sample => {
                self.sample_nodes.dispatch(state, pass);
                self.health.dispatch(state, pass);
                pass.set_bind_group(0, &state.reduce_bg, &[]);
                self.reduce.dispatch(state, pass);
                pass.set_bind_group(0, &state.lattice_bg, &[]);
            }
            Phase::LinksNodes => {
                self.links.dispatch(state, pass);
                self.nodes.dispatch(state, pass);
            }
            Phase::Nodes => self.nodes.dispatch(state, pass),
            Phase::Implicit { .. } => {
                if let (Some(ip), Some(cg)) = (&self.implicit, &state.cg) {
                    pass.set_bind_group(2, &cg.bind_group, &[]);
                    match (&ip.gated, &cg.gated, state.gated) {
                        (Some(gp), Some(ga), true) => ip.encode_gated(gp, ga, state, cg, pass),
                        _ => ip.encode_step(state, cg.max_iterations, pass),
                    }
                }
            }
            // In the no-commit slot the node kernel only clears the volume tools' node sums.
            Phase::ReleaseContact => {
                if state.groups(Dispatch::Voxels).0 > 0 {
                    self.nodes.dispatch(state, pass);
                }
            }
            // The kernels of the update put constrained nodes at their state for the
            // step's end; the host counts the steps.
            Phase::EndOfStep => {}
        }
    }

    /// A batch in one dispatch of a fused kernel (a scene without contact tools; the
    /// batch's step count and `fused_links_done` are in slot 0's step info). A sampled
    /// batch runs its first step's links and cells and the sample's kernels first.
    fn encode_fused(
        &self,
        fused: &ComputeKernel,
        state: &GpuState,
        pass: &mut wgpu::ComputePass<'_>,
        sample: bool,
    ) {
        pass.set_bind_group(1, &state.step_bg, &[0]);
        if sample {
            // The first step's phases up to its sample, per phase; the fused kernel runs
            // the rest of the batch, each step in the order of an unsampled step's schedule.
            let shape = StepShape {
                implicit: state.cg.is_some(),
                sample: true,
                commit: true,
                advance_links: true,
                constraints: state.has_constraints,
            };
            for &phase in schedule::step(shape, Folds::NONE).phases() {
                self.encode_phase(phase, state, pass, 0);
                if phase == Phase::Sample {
                    break;
                }
            }
        }
        if let Some(cg) = &state.cg {
            pass.set_bind_group(2, &cg.bind_group, &[]);
        }
        fused.dispatch(state, pass);
    }
}

/// The gated solve's pipelines on `ctx`, when its adapter has indirect execution and
/// `spare` storage buffers per stage beyond the implicit kernels' (they need two).
fn build_gated(
    ctx: &GpuContext,
    groups: [&wgpu::BindGroupLayout; 3],
    spare: u32,
) -> Result<Option<GatedPipelines>> {
    let indirect = ctx
        .adapter
        .get_downlevel_capabilities()
        .flags
        .contains(wgpu::DownlevelFlags::INDIRECT_EXECUTION);
    if !indirect || spare < 2 {
        return Ok(None);
    }
    let d = &ctx.device;
    let group3 = |k: &Kernel| -> Result<(BindGroupSpec, wgpu::BindGroupLayout)> {
        let spec = reflect_kernels(&[*k])?
            .get(&3)
            .cloned()
            .ok_or_else(|| Error::Gpu(format!("{} declares no @group(3) bindings", k.name)))?;
        let layout = d.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some(k.name),
            entries: &spec.layout_entries(DYNAMIC),
        });
        Ok((spec, layout))
    };
    let open_layout = group3(&shaders::CG_OPEN)?;
    let gate_layout = group3(&shaders::CG_GATE)?;
    let pl = |g3: &wgpu::BindGroupLayout| {
        d.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("gated solve kernels"),
            bind_group_layouts: &[Some(groups[0]), Some(groups[1]), Some(groups[2]), Some(g3)],
            immediate_size: 0,
        })
    };
    Ok(Some(GatedPipelines {
        open: ComputeKernel::build(d, &shaders::CG_OPEN, &pl(&open_layout.1), Dispatch::One),
        gate: ComputeKernel::build(d, &shaders::CG_GATE, &pl(&gate_layout.1), Dispatch::One),
        open_layout,
        gate_layout,
    }))
}

impl ImplicitPipelines {
    /// The implicit integrator's part of one step (after the links, contact and sample
    /// kernels): predicted forces, the conjugate-gradient solve (every iteration is
    /// dispatched; those after convergence exit at once) and the update.
    fn encode_step(&self, state: &GpuState, max_iterations: u32, pass: &mut wgpu::ComputePass<'_>) {
        self.links.dispatch(state, pass);
        for k in [&self.rhs, &self.matvec, &self.start, &self.begin] {
            k.dispatch(state, pass);
        }
        for _ in 0..max_iterations {
            for k in [&self.search, &self.alpha, &self.update, &self.beta] {
                k.dispatch(state, pass);
            }
        }
        self.finish.dispatch(state, pass);
    }

    /// The same step with the solve gated: every iteration's kernels dispatched
    /// indirectly from the arguments `cg_open` (for the first) or the iteration before
    /// (its `cg_gate`) wrote, so that after convergence no workgroup is launched. Each
    /// iteration is search (direction and product), alpha, update and gate (with beta).
    fn encode_gated(
        &self,
        gp: &GatedPipelines,
        args: &super::state::GatedArgs,
        state: &GpuState,
        cg: &super::state::CgState,
        pass: &mut wgpu::ComputePass<'_>,
    ) {
        self.links.dispatch(state, pass);
        for k in [&self.rhs, &self.matvec, &self.start] {
            k.dispatch(state, pass);
        }
        pass.set_bind_group(3, &args.open_bg, &[]);
        gp.open.dispatch(state, pass);
        for k in 0..cg.max_iterations as usize {
            let src = args.buffers[k % 2].raw();
            let nodes = (k / 2 * 6 * 4) as u64;
            let one = nodes + 12;
            self.search.dispatch_indirect(state, pass, src, nodes);
            self.alpha.dispatch_indirect(state, pass, src, one);
            self.update.dispatch_indirect(state, pass, src, nodes);
            pass.set_bind_group(3, &args.gate_bg[(k + 1) % 2], &[]);
            gp.gate.dispatch_indirect(state, pass, src, one);
        }
        self.finish.dispatch(state, pass);
    }
}
