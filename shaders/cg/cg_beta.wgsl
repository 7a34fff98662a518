// Kernel (implicit integrator), one workgroup: counts the iteration, ends the solve when
// r.r meets the goal, else beta = r.z (new) / r.z (old).

fn cg_beta_kernel(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) {
    if (cg_finished(lid)) {
        return;
    }
    let s = partials_sum(lid);
    if (lid == 0u) {
        let old = cg_scal[0];
        let done = s.y <= old.w;
        cg_scal[0] = vec4<f32>(s.x, old.y, s.x / old.x, old.w);
        let it = cg_scal[1];
        cg_scal[1] = vec4<f32>(s.y, select(0.0, 1.0, done), it.z + 1.0, it.w + 1.0);
    }
}
