// Kernel (implicit integrator), one thread per node: the next search direction
// P = D^-1 R + beta P on free nodes (constrained nodes keep zero).

fn cg_direction_kernel(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) {
    let i = linear_id(wid, nwg, lid);
    if (i >= params.node_count || cg_scal[1].y != 0.0 || node_info[i].y != 0u) {
        return;
    }
    let z = cg_vec[sec_di() + i].xyz * cg_vec[sec_r() + i].xyz;
    let p = z + cg_scal[0].z * cg_vec[sec_p() + i].xyz;
    cg_vec[sec_p() + i] = vec4<f32>(p, 0.0);
}
