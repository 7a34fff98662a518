// Kernel (implicit integrator, gated solve), one workgroup, dispatched indirectly as its
// iteration's last kernel: cg_beta, then the next iteration's indirect dispatch arguments
// into the buffer of the next iteration's parity (bound alone, so never the buffer this
// dispatch reads): live while the solve goes on, zero once it has converged or met a
// non-positive curvature, so that no later iteration of the step launches a workgroup.
// Counts the iterations launched (cg_scal[2]). Mirrors cg_gate in src/cpu/kernels/cg.rs.

@group(3) @binding(0) var<storage, read_write> cg_args_next: array<u32>;

fn cg_gate_kernel(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) {
    cg_beta_kernel(wid, nwg, lid);
    if (lid == 0u) {
        let k = u32(cg_scal[2].x) + 1u;
        cg_scal[2].x = f32(k);
        cg_scal[2].y += 1.0;
        let a = cg_args(cg_scal[1].y == 0.0);
        let base = 6u * (k / 2u);
        for (var w = 0u; w < 6u; w++) {
            cg_args_next[base + w] = a[w];
        }
    }
}
