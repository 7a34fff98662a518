// Kernel (implicit integrator), one workgroup: the step length alpha = r.z / p.Ap; a
// non-positive or non-finite curvature ends the solve with the current iterate.

fn cg_alpha_kernel(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) {
    if (cg_finished(lid)) {
        return;
    }
    let s = partials_sum(lid);
    if (lid == 0u) {
        let pap = s.x;
        if (!(pap > 0.0 && pap <= 3.0e38)) {
            cg_scal[1].y = 1.0;
        } else {
            cg_scal[0].y = cg_scal[0].x / pap;
        }
    }
}
