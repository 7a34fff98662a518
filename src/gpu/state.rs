//! One scene's GPU buffers and bind groups ([`GpuState`]), built one bind group at a time:
//! the sample plan (which entries reduce into which output slot), the contact tables, the
//! scene constants, then the lattice group (0), the per-step group (1), the reduction's
//! group and, for the implicit integrator, the solver's group (2). Each group is bound by
//! the WGSL variables' names against the layout naga read from the shaders.

use std::num::NonZeroU64;

use wgpu::BufferUsages as U;

use super::GpuContext;
use super::MAX_BATCH;
use super::bindings::{BindGroupSpec, Layouts};
use super::buffer::GpuBuffer;
pub use super::cg_state::{CgState, GatedArgs};
use super::layout::{
    CACC_HEADER, COUT_STRIDE, GpuContactTool, GpuLinkCoeffs, GpuParams, GpuPlate, GpuRange,
    GpuStepInfo,
};
use super::layout::{CONTACT_PARTS, MAX_OFFSETS, MAX_PLATES, friction_coefficient};
use super::limits::groups_2d;
use super::readback::ReadbackRing;
use crate::error::{Error, Result};
use crate::model::{ContactKind, Model};

/// Staging buffers in the readback ring.
pub const RING: usize = 8;

/// What a kernel runs over (each thread one element).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dispatch {
    /// Every link slot.
    Slots,
    /// Every node.
    Nodes,
    /// Every sample entry.
    Entries,
    /// Every volume-tool voxel.
    Voxels,
    /// Every cell, when the scene has a volume term (else nothing).
    Cells,
    /// One workgroup, when the scene has distance or volume tools.
    ContactTools,
    /// One workgroup per output slot of the sample.
    OutSlots,
    /// One workgroup.
    One,
}

/// One scene's GPU buffers and bind groups.
#[derive(Debug)]
pub struct GpuState {
    pub(super) params: GpuBuffer<GpuParams>,
    pub(super) disp: GpuBuffer<[f32; 4]>,
    pub(super) vel: GpuBuffer<[f32; 4]>,
    pub(super) link_force: GpuBuffer<[f32; 4]>,
    pub(super) link_ext: GpuBuffer<f32>,
    pub(super) node_info: GpuBuffer<[u32; 2]>,
    /// The volume term's per-corner `(dV/dx_k, p)` (one dummy element without it).
    pub(super) cell_corner: GpuBuffer<[f32; 4]>,
    /// Friction anchors per node per plane (one dummy element without friction).
    pub(super) anchor: GpuBuffer<[f32; 4]>,
    pub(super) kin: GpuBuffer<[f32; 4]>,
    pub(super) step_info: wgpu::Buffer,
    pub(super) entries: GpuBuffer<[u32; 2]>,
    pub(super) contrib: GpuBuffer<[f32; 4]>,
    pub(super) ranges: GpuBuffer<GpuRange>,
    pub(super) sample_out: GpuBuffer<[f32; 4]>,
    pub(super) ctools: GpuBuffer<GpuContactTool>,
    pub(super) tool_voxels: GpuBuffer<[u32; 4]>,
    pub(super) cacc: GpuBuffer<u32>,
    pub(super) cout: GpuBuffer<[f32; 4]>,
    pub(super) lattice_bg: wgpu::BindGroup,
    pub(super) step_bg: wgpu::BindGroup,
    pub(super) reduce_bg: wgpu::BindGroup,
    pub(super) ring: ReadbackRing,
    /// Bytes between consecutive steps' [`GpuStepInfo`] (the uniform offset alignment).
    pub(super) step_stride: u64,
    /// `vec4`s of kinematics per step.
    pub(super) kin_stride: usize,
    slot_groups: (u32, u32),
    node_groups: (u32, u32),
    entry_groups: (u32, u32),
    voxel_groups: (u32, u32),
    cell_groups: (u32, u32),
    contact_tools: usize,
    out_slots: usize,
    /// The implicit integrator's buffers, when the scene uses it.
    pub(super) cg: Option<CgState>,
    /// Batches run as one dispatch of a fused kernel ([`super::fused`]; the stepper
    /// decides).
    pub(super) fused: bool,
    /// The implicit solve is gated where the adapter runs it (off: every iteration is
    /// dispatched and exits at once after convergence, as on adapters without indirect
    /// execution).
    pub(super) gated: bool,
    /// Whether the scene has constraints (their reactions read the step's link forces).
    pub(super) has_constraints: bool,
    /// Dispatches recorded for this state so far.
    pub(super) dispatches: std::cell::Cell<u64>,
    /// Host copies of the constants and the contact tool table (for live edits).
    pub(super) params_host: GpuParams,
    pub(super) ctools_host: Vec<GpuContactTool>,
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
            self.cell_corner.size_bytes(),
            self.anchor.size_bytes(),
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
            + self.ring.memory_bytes()
            + self.cg.as_ref().map_or(0, |c| {
                c.vectors.size_bytes()
                    + c.scalars.size_bytes()
                    + c.gated.as_ref().map_or(0, |g| {
                        g.buffers.iter().map(GpuBuffer::size_bytes).sum::<u64>()
                    })
            })
    }

    /// Workgroups `(x, y)` for a kernel over `over`.
    pub fn groups(&self, over: Dispatch) -> (u32, u32) {
        match over {
            Dispatch::Slots => self.slot_groups,
            Dispatch::Nodes => self.node_groups,
            Dispatch::Entries => self.entry_groups,
            Dispatch::Voxels => self.voxel_groups,
            Dispatch::Cells => self.cell_groups,
            Dispatch::ContactTools => {
                if self.contact_tools > 0 {
                    (1, 1)
                } else {
                    (0, 0)
                }
            }
            Dispatch::OutSlots => (self.out_slots as u32, 1),
            Dispatch::One => (1, 1),
        }
    }

    /// Builds every buffer and bind group of `model`, with at most `max_dim` workgroups
    /// per dispatch dimension.
    pub fn new(
        ctx: &GpuContext,
        layouts: &Layouts,
        model: &Model,
        max_dim: u32,
    ) -> Result<GpuState> {
        let too_small = || {
            Error::Gpu(format!(
                "the dispatch limit {max_dim} is too small for this lattice"
            ))
        };
        let d = &ctx.device;
        let lat = &model.lattice;
        let n = lat.node_count();
        let f = lat.slots_per_node();
        let plan = SamplePlan::new(model, max_dim).ok_or_else(too_small)?;
        let tables = ContactTables::new(model);
        let kin_stride = kin_stride(model);
        let params = scene_params(model, &plan, &tables, kin_stride);

        // Group 0: constants and lattice state.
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
        let cell_count = match (model.volume, model.grid) {
            (Some(_), Some(g)) => g.cells.iter().map(|&c| c as usize).product::<usize>(),
            _ => 0,
        };
        let cell_corner = GpuBuffer::zeroed(
            d,
            "volume term per cell corner",
            (8 * cell_count).max(1),
            U::STORAGE,
        );
        let anchor = GpuBuffer::zeroed(
            d,
            "friction anchors per node and plane",
            if model.has_friction() {
                n * model.plane_count()
            } else {
                1
            },
            state_usage,
        );
        let lattice_bg = bind_group(
            d,
            "lattice state",
            &layouts.lattice,
            vec![
                ("params", params_buf.raw().as_entire_binding()),
                ("disp", disp.raw().as_entire_binding()),
                ("vel", vel.raw().as_entire_binding()),
                ("link_force", link_force.raw().as_entire_binding()),
                ("link_ext", link_ext.raw().as_entire_binding()),
                ("node_info", node_info.raw().as_entire_binding()),
                ("cell_corner", cell_corner.raw().as_entire_binding()),
                ("anchor", anchor.raw().as_entire_binding()),
            ],
        )?;

        // Group 1: per-step kinematics, sample entries, contact.
        let kin = GpuBuffer::zeroed(
            d,
            "per-step tool and constraint kinematics",
            (MAX_BATCH + 1) * kin_stride,
            U::STORAGE | U::COPY_DST,
        );
        let align = ctx.limits.min_uniform_buffer_offset_alignment.max(16) as u64;
        let step_info = step_info_buffer(d, kin_stride, align);
        let entries_buf = GpuBuffer::from_slice(d, "sample entries", &plan.entries, U::STORAGE);
        let contrib = GpuBuffer::zeroed(
            d,
            "sample contributions",
            plan.entries.len() + plan.health_partials,
            U::STORAGE,
        );
        let ctools_buf =
            GpuBuffer::from_slice(d, "contact tools", &tables.tools, U::STORAGE | U::COPY_DST);
        let voxels_buf =
            GpuBuffer::from_slice(d, "contact tool voxels", &tables.voxels, U::STORAGE);
        // Words 0-5 start as the box of the rest positions (see `object_box_words`).
        let mut acc = vec![0u32; tables.acc_words];
        if acc.len() >= 6 {
            let zero = vec![[0.0; 3]; lat.node_count()];
            acc[..6].copy_from_slice(&object_box_words(&lat.rest_m, &zero));
        }
        let cacc = GpuBuffer::from_slice(
            d,
            "contact sums (overlap, proxy faces, per-node weights)",
            &acc,
            U::STORAGE | U::COPY_DST,
        );
        let cout = GpuBuffer::zeroed(
            d,
            "contact results per tool",
            COUT_STRIDE * tables.tools.len(),
            U::STORAGE | U::COPY_DST,
        );
        let step_bg = bind_group(
            d,
            "per-step kinematics and sample",
            &layouts.step,
            vec![
                ("kin", kin.raw().as_entire_binding()),
                (
                    // Bound one GpuStepInfo at a time, at a dynamic offset.
                    "step_info",
                    wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer: &step_info,
                        offset: 0,
                        size: NonZeroU64::new(std::mem::size_of::<GpuStepInfo>() as u64),
                    }),
                ),
                ("entries", entries_buf.raw().as_entire_binding()),
                ("contrib", contrib.raw().as_entire_binding()),
                ("ctools", ctools_buf.raw().as_entire_binding()),
                ("tool_voxels", voxels_buf.raw().as_entire_binding()),
                ("cacc", cacc.raw().as_entire_binding()),
                ("cout", cout.raw().as_entire_binding()),
            ],
        )?;

        // The reduction's group: ranges, contributions, the sample.
        let ranges_buf = GpuBuffer::from_slice(d, "sample slot ranges", &plan.ranges, U::STORAGE);
        let sample_out = GpuBuffer::zeroed(
            d,
            "sample forces",
            plan.out_slots(),
            U::STORAGE | U::COPY_SRC,
        );
        let reduce_bg = bind_group(
            d,
            "sample reduction",
            &layouts.reduce,
            vec![
                ("ranges", ranges_buf.raw().as_entire_binding()),
                ("contrib", contrib.raw().as_entire_binding()),
                ("sample_out", sample_out.raw().as_entire_binding()),
            ],
        )?;
        let ring = ReadbackRing::new(d, sample_out.size_bytes(), RING);
        let cg = match &layouts.implicit {
            Some(layout) if model.integrator.is_implicit() => Some(CgState::new(
                ctx,
                layout,
                layouts.gated.as_ref(),
                model,
                plan.node_groups,
            )?),
            _ => None,
        };
        Ok(GpuState {
            params_host: params,
            ctools_host: tables.tools.clone(),
            cg,
            gated: true,
            fused: false,
            has_constraints: !model.constraints.is_empty(),
            dispatches: std::cell::Cell::new(0),
            slot_groups: groups_2d((n * f) as u64, max_dim).ok_or_else(too_small)?,
            node_groups: plan.node_groups,
            entry_groups: groups_2d(plan.entries.len() as u64, max_dim).ok_or_else(too_small)?,
            voxel_groups: groups_2d(tables.voxels.len() as u64, max_dim).ok_or_else(too_small)?,
            cell_groups: groups_2d(cell_count as u64, max_dim).ok_or_else(too_small)?,
            contact_tools: tables.tools.len(),
            out_slots: plan.out_slots(),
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
            cell_corner,
            anchor,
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
        })
    }
}

/// A bind group for `layout`, binding `resources` by their WGSL names.
pub(super) fn bind_group(
    d: &wgpu::Device,
    label: &str,
    layout: &(BindGroupSpec, wgpu::BindGroupLayout),
    resources: Vec<(&str, wgpu::BindingResource<'_>)>,
) -> Result<wgpu::BindGroup> {
    let entries = layout.0.entries(resources)?;
    Ok(d.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some(label),
        layout: &layout.1,
        entries: &entries,
    }))
}

/// `vec4`s of kinematics per step: per plate position and velocity, per constraint
/// displacement and velocity, per contact tool position, velocity and rotation, then (for
/// the implicit integrator) per plate its position at the step's end and per contact
/// tool its velocity over the step.
pub fn kin_stride(model: &Model) -> usize {
    let (nt, nc) = (model.plates.len(), model.constraints.len());
    let plates_next = 2 * (nt + nc) + 3 * model.contact_tools.len();
    (plates_next
        + if model.integrator.is_implicit() {
            nt + model.contact_tools.len()
        } else {
            0
        })
    .max(1)
}

/// Which contributions reduce into which slot of the sample.
struct SamplePlan {
    /// Per entry `[node, output slot]` (or a contact-tool code).
    entries: Vec<[u32; 2]>,
    /// Per output slot its range of contributions and how they combine.
    ranges: Vec<GpuRange>,
    /// Workgroups of the per-node kernels (one health partial each).
    node_groups: (u32, u32),
    health_partials: usize,
}

impl SamplePlan {
    /// Per plate its surface nodes, per distance or volume tool its result, point and torque, per
    /// constraint its nodes, then the health partials.
    fn new(model: &Model, max_dim: u32) -> Option<SamplePlan> {
        let lat = &model.lattice;
        let nt = model.plates.len();
        let mut entries: Vec<[u32; 2]> = Vec::new();
        let mut ranges: Vec<GpuRange> = Vec::new();
        // One output slot summing the entries `new`.
        let mut push = |new: &mut dyn Iterator<Item = [u32; 2]>| {
            let start = entries.len() as u32;
            entries.extend(new);
            ranges.push(GpuRange {
                start,
                end: entries.len() as u32,
                mode: 0,
                pad: 0,
            });
        };
        for t in 0..nt {
            push(&mut lat.surface.iter().map(|&i| [i, t as u32]));
        }
        // Per distance or volume tool: its result (force and penetration), its point, its
        // torque.
        const CONTACT_CODE: u32 = 0x4000_0000;
        for j in 0..model.contact_tools.len() {
            for part in 0..CONTACT_PARTS {
                push(&mut std::iter::once([
                    0,
                    CONTACT_CODE + CONTACT_PARTS * j as u32 + part,
                ]));
            }
        }
        for (c, con) in model.constraints.iter().enumerate() {
            push(&mut con.nodes.iter().map(|&i| [i, (nt + c) as u32]));
        }
        let node_groups = groups_2d(lat.node_count() as u64, max_dim)?;
        let health_partials = node_groups.0 as usize * node_groups.1.max(1) as usize;
        ranges.push(GpuRange {
            start: entries.len() as u32,
            end: (entries.len() + health_partials) as u32,
            mode: 1,
            pad: 0,
        });
        Some(SamplePlan {
            entries,
            ranges,
            node_groups,
            health_partials,
        })
    }

    fn out_slots(&self) -> usize {
        self.ranges.len()
    }
}

/// The distance and volume tools' table, their voxels (all tools together) and the size
/// of the contact accumulator.
struct ContactTables {
    tools: Vec<GpuContactTool>,
    voxels: Vec<[u32; 4]>,
    acc_words: usize,
}

impl ContactTables {
    fn new(model: &Model) -> ContactTables {
        let n = model.lattice.node_count();
        let ncontact = model.contact_tools.len();
        let mut tools = Vec::with_capacity(ncontact);
        let mut voxels: Vec<[u32; 4]> = Vec::new();
        let mut acc_next = CACC_HEADER + CACC_HEADER * ncontact as u32;
        for (j, t) in model.contact_tools.iter().enumerate() {
            let half = t.shape.half_extents_m();
            let mut g = GpuContactTool {
                half: [half.x as f32, half.y as f32, half.z as f32, 0.0],
                coeffs: [t.lambda as f32, t.mu as f32, 0.0, 0.0],
                info: [0, 0, 0, friction_coefficient(t.friction).to_bits()],
                ..Default::default()
            };
            if let ContactKind::Volume(vox) = &t.kind {
                g.info[..3].copy_from_slice(&[1, voxels.len() as u32, vox.voxels.len() as u32]);
                g.dims = [vox.dims[0], vox.dims[1], vox.dims[2], acc_next];
                g.coeffs[2] = vox.voxel_m as f32;
                g.coeffs[3] = vox.voxel_volume_m3() as f32;
                acc_next += 2 * n as u32;
                voxels.extend(vox.voxels.iter().map(|v| {
                    let b = v.boundary.map(|c| (c + 1) as u32);
                    [
                        v.idx[0],
                        v.idx[1],
                        v.idx[2],
                        b[0] | (b[1] << 2) | (b[2] << 4) | ((j as u32) << 8),
                    ]
                }));
            }
            tools.push(g);
        }
        ContactTables {
            tools,
            voxels,
            acc_words: acc_next as usize,
        }
    }
}

/// The scene's constants (`Params` in `common.wgsl`).
/// The model's link law over one step, as the kernels read it.
pub(super) fn link_coeffs(model: &Model) -> GpuLinkCoeffs {
    GpuLinkCoeffs {
        t_rate: model.coeffs.t_rate as f32,
        t_ext: model.coeffs.t_ext as f32,
        x_rate: model.coeffs.x_rate as f32,
        x_loss: model.coeffs.x_loss as f32,
    }
}

/// h times the links' backward-Euler damping, kg.
pub(super) fn h_damping_kg(model: &Model) -> f32 {
    (model.h_s * model.coeffs.implicit_damping_n_s_per_m()) as f32
}

fn scene_params(
    model: &Model,
    plan: &SamplePlan,
    tables: &ContactTables,
    kin_stride: usize,
) -> GpuParams {
    let lat = &model.lattice;
    let n = lat.node_count();
    let f = lat.slots_per_node();
    let nt = model.plates.len();
    let nc = model.constraints.len();
    let ncontact = tables.tools.len();
    let has_volume = tables.voxels.is_empty() as u32 ^ 1;
    let plates_next = 2 * (nt + nc) + 3 * ncontact;
    let ne = plan.entries.len() as u32;
    let floor = model.floor.as_ref();
    let f3 = |v: [f64; 3]| [v[0] as f32, v[1] as f32, v[2] as f32];
    let (h, volume) = (model.h_s, model.volume);
    let mut params = GpuParams {
        points: lat.points,
        node_count: n as u32,
        spacing_m: f3(lat.spacing_m),
        h_s: h as f32,
        gravity_m_s2: f3(model.gravity.unwrap_or([0.0; 3])),
        floor_friction: super::layout::friction_coefficient(floor.and_then(|f| f.friction)),
        floor_point_m: floor.map_or([0.0; 3], |fl| f3(fl.point)),
        floor_lambda_n_m: floor.map_or(0.0, |fl| fl.lambda as f32),
        floor_normal: floor.map_or([0.0; 3], |fl| f3(fl.normal)),
        floor_mu_n_s_m: floor.map_or(0.0, |fl| fl.mu as f32),
        link: link_coeffs(model),
        slots_per_node: f as u32,
        plate_count: nt as u32,
        constraint_count: nc as u32,
        kin_stride: kin_stride as u32,
        gravity_on: model.gravity.is_some() as u32,
        floor_on: model.floor.is_some() as u32,
        sample_entries: ne,
        health_base: ne,
        contact_tools: ncontact as u32,
        any_volume_tool: has_volume,
        contact_kin_base: (2 * (nt + nc)) as u32,
        tool_voxels: tables.voxels.len() as u32,
        implicit_on: model.integrator.is_implicit() as u32,
        max_iterations: model.integrator.max_iterations,
        node_groups: plan.health_partials as u32,
        plates_end_kin_base: plates_next as u32,
        tolerance_sq: (model.integrator.tolerance * model.integrator.tolerance) as f32,
        h_damping_kg: h_damping_kg(model),
        h_sq_s2: (h * h) as f32,
        floor_share_bits: floor.map_or(0, |fl| fl.share_bits),
        volume_on: volume.is_some() as u32,
        friction_on: model.has_friction() as u32,
        anchor_planes: model.plane_count() as u32,
        pad0: 0,
        bulk_pa: volume.map_or(0.0, |v| v.bulk_pa as f32),
        bulk_viscosity_pa_s: volume.map_or(0.0, |v| v.bulk_viscosity_pa_s as f32),
        cell_rest_volume_m3: volume.map_or(0.0, |v| v.rest_volume_m3 as f32),
        volume_coeff_kg_m4: volume.map_or(0.0, |v| {
            (h * (v.bulk_viscosity_pa_s + h * v.bulk_pa) / v.rest_volume_m3) as f32
        }),
        offsets: [[0; 4]; MAX_OFFSETS],
        offset_rest: [[0.0; 4]; MAX_OFFSETS],
        offset_bits: [[0; 4]; MAX_OFFSETS],
        plates: [GpuPlate::default(); MAX_PLATES],
    };
    for o in 0..f {
        let dd = lat.offsets[o];
        params.offsets[o] = [
            dd[0] as i32,
            dd[1] as i32,
            dd[2] as i32,
            lat.offset_delta[o] as i32,
        ];
        params.offset_bits[o] = [model.offset_share_bits[o], 0, 0, 0];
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
            mu: p.mu as f32,
            share_bits: p.share_bits,
            friction: super::layout::friction_coefficient(p.friction),
            pad: 0,
        };
    }
    params
}

/// One [`GpuStepInfo`] per batch step (and the reserved no-step sample slot), `align`
/// bytes apart.
fn step_info_buffer(d: &wgpu::Device, kin_stride: usize, align: u64) -> wgpu::Buffer {
    let mut step_bytes = vec![0u8; ((MAX_BATCH + 1) as u64 * align) as usize];
    for j in 0..=MAX_BATCH {
        let info = GpuStepInfo {
            kin_base: (j * kin_stride) as u32,
            step: j as u32,
            // Link state advances except in the reserved no-step sample slot.
            commit: (j < MAX_BATCH) as u32,
            ext_current: 0,
            ..GpuStepInfo::default()
        };
        let at = (j as u64 * align) as usize;
        step_bytes[at..at + std::mem::size_of::<GpuStepInfo>()]
            .copy_from_slice(bytemuck::bytes_of(&info));
    }
    wgpu::util::DeviceExt::create_buffer_init(
        d,
        &wgpu::util::BufferInitDescriptor {
            label: Some("per-step info"),
            contents: &step_bytes,
            usage: U::UNIFORM | U::COPY_DST,
        },
    )
}

/// `[x, y, z, 0]` in f32.
pub fn v4(v: [f64; 3]) -> [f32; 4] {
    [v[0] as f32, v[1] as f32, v[2] as f32, 0.0]
}

/// The first six words of the contact accumulator for nodes at `rest_m + disp_m` (m): the
/// box holding them, as `ordered_bits` of the largest x, y, z and the largest -x, -y, -z
/// (`note_bounds` in `contact_common.wgsl` keeps it from step to step).
pub(super) fn object_box_words(rest_m: &[[f64; 3]], disp_m: &[[f64; 3]]) -> [u32; 6] {
    use crate::cpu::kernels::contact_common::ordered_bits;
    let mut hi = [f32::NEG_INFINITY; 3];
    let mut lo = [f32::INFINITY; 3];
    for (r, u) in rest_m.iter().zip(disp_m) {
        for a in 0..3 {
            let p = (r[a] + u[a]) as f32;
            hi[a] = hi[a].max(p);
            lo[a] = lo[a].min(p);
        }
    }
    [
        ordered_bits(hi[0]),
        ordered_bits(hi[1]),
        ordered_bits(hi[2]),
        ordered_bits(-lo[0]),
        ordered_bits(-lo[1]),
        ordered_bits(-lo[2]),
    ]
}
