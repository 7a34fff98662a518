//! The implicit integrator's GPU buffers: the solver's vectors and scalars, and the gated
//! solve's indirect dispatch arguments.

use wgpu::BufferUsages as U;

use super::GpuContext;
use super::bindings::BindGroupSpec;
use super::buffer::GpuBuffer;
use super::state::bind_group;
use crate::error::Result;
use crate::model::Model;

/// The implicit integrator's buffers.
#[derive(Debug)]
pub struct CgState {
    /// Per link slot the system's link data, then per node the solver's vectors.
    pub(super) vectors: GpuBuffer<[f32; 4]>,
    /// The solve's scalars and per-workgroup partial sums.
    pub(super) scalars: GpuBuffer<[f32; 4]>,
    pub(super) bind_group: wgpu::BindGroup,
    pub(super) max_iterations: u32,
    /// The gated solve's argument buffers (when the adapter runs it).
    pub(super) gated: Option<GatedArgs>,
}

/// The gated solve's indirect dispatch arguments: per iteration six words (the node
/// kernels' workgroups, then the scalar kernels'), the even iterations' in one buffer and
/// the odd ones' in the other, so that the kernel writing the next iteration's never
/// binds the buffer its own dispatch reads.
#[derive(Debug)]
pub struct GatedArgs {
    pub(super) buffers: [GpuBuffer<u32>; 2],
    /// `cg_open`'s group 3: both buffers.
    pub(super) open_bg: wgpu::BindGroup,
    /// `cg_gate`'s group 3 writing the even (0) or the odd (1) iterations' buffer.
    pub(super) gate_bg: [wgpu::BindGroup; 2],
}

impl CgState {
    pub(super) fn new(
        ctx: &GpuContext,
        layout: &(BindGroupSpec, wgpu::BindGroupLayout),
        gated: Option<&[(BindGroupSpec, wgpu::BindGroupLayout); 2]>,
        model: &Model,
        node_groups: (u32, u32),
    ) -> Result<CgState> {
        let d = &ctx.device;
        let partials = node_groups.0 as usize * node_groups.1.max(1) as usize;
        let lat = &model.lattice;
        let (n, f) = (lat.node_count(), lat.slots_per_node());
        let vectors = GpuBuffer::zeroed(
            d,
            "implicit solver: link data and node vectors",
            n * f + 8 * n,
            // COPY_DST: set_state clears the warm start.
            U::STORAGE | U::COPY_DST,
        );
        let scalars = GpuBuffer::zeroed(
            d,
            "implicit solver: scalars and partial sums",
            3 + partials,
            // COPY_DST: the node kernels' workgroups; COPY_SRC: the iteration counts.
            U::STORAGE | U::COPY_DST | U::COPY_SRC,
        );
        let (gx, gy) = (node_groups.0 as f32, node_groups.1.max(1) as f32);
        scalars.write(&ctx.queue, 2, &[[0.0, 0.0, gx, gy]]);
        let max_iterations = model.integrator.max_iterations;
        let gated = match gated {
            Some([open, gate]) => {
                let words = 6 * (max_iterations as usize / 2 + 1);
                let buf = |parity: &str| {
                    GpuBuffer::<u32>::zeroed(
                        d,
                        &format!("implicit solver: the {parity} iterations' dispatch arguments"),
                        words,
                        U::STORAGE | U::INDIRECT,
                    )
                };
                let buffers = [buf("even"), buf("odd")];
                let open_bg = bind_group(
                    d,
                    "cg_open arguments",
                    open,
                    vec![
                        ("cg_args_even", buffers[0].raw().as_entire_binding()),
                        ("cg_args_odd", buffers[1].raw().as_entire_binding()),
                    ],
                )?;
                let gate = |b: &GpuBuffer<u32>| {
                    bind_group(
                        d,
                        "cg_gate arguments",
                        gate,
                        vec![("cg_args_next", b.raw().as_entire_binding())],
                    )
                };
                let gate_bg = [gate(&buffers[0])?, gate(&buffers[1])?];
                Some(GatedArgs {
                    buffers,
                    open_bg,
                    gate_bg,
                })
            }
            None => None,
        };
        let bind_group = bind_group(
            d,
            "implicit solver",
            layout,
            vec![
                ("cg_vec", vectors.raw().as_entire_binding()),
                ("cg_scal", scalars.raw().as_entire_binding()),
            ],
        )?;
        Ok(CgState {
            vectors,
            scalars,
            bind_group,
            max_iterations,
            gated,
        })
    }
}
