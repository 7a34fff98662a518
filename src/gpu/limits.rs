//! The adapter's limits against a scene: what fits is checked before anything is
//! allocated, and a refusal names the limit and the largest lattice that fits.

use super::GpuContext;
use super::layout::{CACC_HEADER, MAX_CONTACT_TOOLS, MAX_OFFSETS, MAX_PLATES, WORKGROUP};
use crate::error::{Error, Result};
use crate::model::{ContactKind, Model};

/// Workgroup counts `(x, y)` covering `threads` within the per-dimension limit.
pub fn groups_2d(threads: u64, max_dim: u32) -> Option<(u32, u32)> {
    let groups = threads.div_ceil(WORKGROUP as u64);
    if groups == 0 {
        return Some((0, 0));
    }
    let x = groups.min(max_dim as u64);
    let y = groups.div_ceil(x);
    (y <= max_dim as u64).then_some((x as u32, y as u32))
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

pub fn check_model(ctx: &GpuContext, model: &Model) -> Result<()> {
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
        let bytes = (n * lat.slots_per_node() as u64 + 8 * n) * 16;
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
pub fn contact_acc_words(model: &Model) -> u64 {
    let nvol = model
        .contact_tools
        .iter()
        .filter(|t| matches!(t.kind, ContactKind::Volume(_)))
        .count() as u64;
    let h = CACC_HEADER as u64;
    h + h * model.contact_tools.len() as u64 + 2 * model.lattice.node_count() as u64 * nvol
}
