// Kernel (implicit integrator), one workgroup: the starting r.z, the goal (tolerance^2
// times the larger of |b|^2 and |r0|^2) and whether the guess already meets it.

fn cg_begin_kernel(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) {
    let s = partials_sum(lid);
    if (lid == 0u) {
        let goal = params.tolerance_sq * max(s.z, s.y);
        cg_scal[0] = vec4<f32>(s.x, 0.0, 0.0, goal);
        cg_scal[1] = vec4<f32>(s.y, select(0.0, 1.0, s.y <= goal), 0.0, cg_scal[1].w);
    }
}
