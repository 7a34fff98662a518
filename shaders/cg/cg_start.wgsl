// Kernel (implicit integrator), one thread per node, after A X0 is in AP: the starting
// residual r = b - A X0 and z = D^-1 r (zero on constrained nodes; z is the first search
// direction, cg_search's), and partial sums of r.z, r.r and b.b.

fn cg_start_kernel(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) {
    let i = linear_id(wid, nwg, lid);
    var part = vec4<f32>(0.0);
    if (i < params.node_count) {
        let b = cg_vec[sec_r() + i].xyz;
        var r = vec3<f32>(0.0);
        if (node_info[i].y == 0u) {
            r = b - cg_vec[sec_ap() + i].xyz;
        }
        let z = cg_vec[sec_di() + i].xyz * r;
        cg_vec[sec_r() + i] = vec4<f32>(r, 0.0);
        cg_vec[sec_z() + i] = vec4<f32>(z, 0.0);
        part = vec4<f32>(dot(r, z), dot(r, r), dot(b, b), 0.0);
    }
    write_partial(lid, wid, nwg, part);
}
