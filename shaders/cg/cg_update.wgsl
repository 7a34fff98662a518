// Kernel (implicit integrator), one thread per node: X += alpha P, R -= alpha AP and
// Z = D^-1 R on free nodes (P the iteration's search direction, in the section of its
// parity), and partial sums of r.z and r.r.

fn cg_update_kernel(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) {
    if (cg_finished(lid)) {
        return;
    }
    let i = linear_id(wid, nwg, lid);
    var part = vec4<f32>(0.0);
    if (i < params.node_count && node_info[i].y == 0u) {
        let alpha = cg_scal[0].y;
        let p = cg_vec[sec_search(u32(cg_scal[1].z)) + i].xyz;
        let x = cg_vec[sec_x() + i].xyz + alpha * p;
        let r = cg_vec[sec_r() + i].xyz - alpha * cg_vec[sec_ap() + i].xyz;
        cg_vec[sec_x() + i] = vec4<f32>(x, 0.0);
        cg_vec[sec_r() + i] = vec4<f32>(r, 0.0);
        let z = cg_vec[sec_di() + i].xyz * r;
        cg_vec[sec_z() + i] = vec4<f32>(z, 0.0);
        part = vec4<f32>(dot(r, z), dot(r, r), 0.0, 0.0);
    }
    write_partial(lid, wid, nwg, part);
}
