// Kernel (implicit integrator, gated solve), one workgroup, dispatched directly: cg_begin,
// then the indirect dispatch arguments of every iteration of the step: the first
// iteration's live (its node kernels' workgroups, then one workgroup for its scalar
// kernels) unless the starting guess already meets the goal, every later one's zero
// until the iteration before it writes them (cg_gate). Iteration k's six words are at
// 6 (k / 2) in the buffer of its parity, so that no kernel writes the buffer its own
// dispatch reads. Mirrors cg_open in src/cpu/kernels/cg.rs.

@group(3) @binding(0) var<storage, read_write> cg_args_even: array<u32>;
@group(3) @binding(1) var<storage, read_write> cg_args_odd: array<u32>;

fn cg_open_kernel(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) {
    cg_begin_kernel(wid, nwg, lid);
    let words = arrayLength(&cg_args_even);
    for (var e = lid; e < words; e += WG) {
        // The first iteration's words are thread 0's.
        if (e >= 6u) {
            cg_args_even[e] = 0u;
        }
        cg_args_odd[e] = 0u;
    }
    if (lid == 0u) {
        let live = cg_scal[1].y == 0.0;
        let a = cg_args(live);
        for (var w = 0u; w < 6u; w++) {
            cg_args_even[w] = a[w];
        }
        cg_scal[2].x = 0.0;
    }
}

