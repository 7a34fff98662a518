// Kernel: a whole batch of implicit steps in one dispatch of one workgroup, every
// conjugate-gradient iteration included, for lattices so small that dispatch latency sets
// a step's time (src/gpu/fused.rs decides). Per step, with a storage barrier after each
// phase: links and cells (unless a sampled batch's first step ran them), implicit_links,
// implicit_rhs, cg_matvec, cg_start, cg_begin, then per iteration cg_search, cg_alpha,
// cg_update and cg_beta until the solve has finished (the loop ends there, as the
// per-phase path's gated iterations do), and implicit_finish. Each phase runs the per-phase kernels' own functions over the
// workgroups they would have, in order, so the partial sums are the same ones, summed in
// the same order: the results are those of the per-phase kernels. Mirrors fused_implicit
// in src/cpu/kernels/fused_implicit.rs.

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32) {
    let groups = fused_groups();
    let sg = groups.x;
    let ng = groups.y;
    let cg = groups.z;
    let one = vec3<u32>(1u, 1u, 1u);
    let slots = vec3<u32>(sg, 1u, 1u);
    let all = vec3<u32>(ng, 1u, 1u);
    for (var j = 0u; j < step_info.fused_steps; j++) {
        si = fused_step(j);
        if (j > 0u || step_info.fused_links_done == 0u) {
            for (var g = 0u; g < sg; g++) {
                links_kernel(vec3<u32>(g, 0u, 0u), slots, lid);
            }
            for (var g = 0u; g < cg; g++) {
                cells_kernel(vec3<u32>(g, 0u, 0u), vec3<u32>(cg, 1u, 1u), lid);
            }
            storageBarrier();
        }
        for (var g = 0u; g < sg; g++) {
            implicit_links_kernel(vec3<u32>(g, 0u, 0u), slots, lid);
        }
        storageBarrier();
        for (var g = 0u; g < ng; g++) {
            implicit_rhs_kernel(vec3<u32>(g, 0u, 0u), all, lid);
        }
        storageBarrier();
        for (var g = 0u; g < ng; g++) {
            cg_matvec_kernel(vec3<u32>(g, 0u, 0u), all, lid);
        }
        storageBarrier();
        for (var g = 0u; g < ng; g++) {
            cg_start_kernel(vec3<u32>(g, 0u, 0u), all, lid);
        }
        storageBarrier();
        cg_begin_kernel(vec3<u32>(0u), one, lid);
        storageBarrier();
        for (var it = 0u; it < params.max_iterations; it++) {
            if (cg_finished(lid)) {
                break;
            }
            for (var g = 0u; g < ng; g++) {
                cg_search_kernel(vec3<u32>(g, 0u, 0u), all, lid);
            }
            storageBarrier();
            cg_alpha_kernel(vec3<u32>(0u), one, lid);
            storageBarrier();
            for (var g = 0u; g < ng; g++) {
                cg_update_kernel(vec3<u32>(g, 0u, 0u), all, lid);
            }
            storageBarrier();
            cg_beta_kernel(vec3<u32>(0u), one, lid);
            storageBarrier();
        }
        for (var g = 0u; g < ng; g++) {
            implicit_finish_kernel(vec3<u32>(g, 0u, 0u), all, lid);
        }
        storageBarrier();
    }
}
