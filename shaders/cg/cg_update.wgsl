// Kernel (implicit integrator), one thread per node: X += alpha P, R -= alpha AP on free
// nodes, and partial sums of r.z (z = D^-1 r) and r.r.

fn cg_update_kernel(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) {
    if (cg_finished(lid)) {
        return;
    }
    let i = linear_id(wid, nwg, lid);
    var part = vec4<f32>(0.0);
    if (i < params.node_count && node_info[i].y == 0u) {
        let alpha = cg_scal[0].y;
        let x = cg_vec[sec_x() + i].xyz + alpha * cg_vec[sec_p() + i].xyz;
        let r = cg_vec[sec_r() + i].xyz - alpha * cg_vec[sec_ap() + i].xyz;
        cg_vec[sec_x() + i] = vec4<f32>(x, 0.0);
        cg_vec[sec_r() + i] = vec4<f32>(r, 0.0);
        let z = cg_vec[sec_di() + i].xyz * r;
        part = vec4<f32>(dot(r, z), dot(r, r), 0.0, 0.0);
    }
    write_partial(lid, wid, nwg, part);
}
