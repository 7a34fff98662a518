// Kernel: a whole batch of explicit steps in one dispatch of one workgroup, for lattices
// so small that dispatch latency, not their work, sets a step's time (the host decides:
// src/gpu/fused.rs). Per step: the links and the volume term's cells, a storage barrier,
// the nodes, a storage barrier. Each phase runs the per-phase kernels' own functions over
// the workgroups those kernels would have, FUSED_LANES of them side by side, so every
// element is computed exactly as there. Scenes with distance or volume tools use the
// per-phase kernels. A sampled batch has run its first step's links, cells and samples
// already (`fused_links_done`). Mirrors fused in src/cpu/kernels/fused.rs.

const FUSED_WG: u32 = 256u;
const FUSED_LANES: u32 = FUSED_WG / WG;

@compute @workgroup_size(FUSED_WG)
fn main(@builtin(local_invocation_index) lid: u32) {
    let lane = lid / WG;
    let l = lid % WG;
    let groups = fused_groups();
    let sg = groups.x;
    let ng = groups.y;
    let cg = groups.z;
    for (var j = 0u; j < step_info.fused_steps; j++) {
        si = fused_step(j);
        if (j > 0u || step_info.fused_links_done == 0u) {
            for (var g = lane; g < sg; g += FUSED_LANES) {
                links_kernel(vec3<u32>(g, 0u, 0u), vec3<u32>(sg, 1u, 1u), l);
            }
            for (var g = lane; g < cg; g += FUSED_LANES) {
                cells_kernel(vec3<u32>(g, 0u, 0u), vec3<u32>(cg, 1u, 1u), l);
            }
            storageBarrier();
        }
        for (var g = lane; g < ng; g += FUSED_LANES) {
            nodes_kernel(vec3<u32>(g, 0u, 0u), vec3<u32>(ng, 1u, 1u), l);
        }
        storageBarrier();
    }
}
