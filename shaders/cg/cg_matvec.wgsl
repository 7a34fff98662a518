// Kernel (implicit integrator), one thread per node: AP = A P (mass, every incident link's
// block seen from this end, the plates' and floor's block on surface nodes, the volume term's cells), and the
// workgroup's partial sum of P . AP over the free nodes. Mirrors cg_matvec in
// src/cpu/kernels/cg.rs.

fn cg_matvec_kernel(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) {
    if (cg_finished(lid)) {
        return;
    }
    let i = linear_id(wid, nwg, lid);
    var part = 0.0;
    if (i < params.node_count) {
        let info = node_info[i];
        let nf = params.slots_per_node;
        let pp = sec_p();
        let pi = cg_vec[pp + i].xyz;
        let u = disp[i];
        var y = pi / u.w;
        for (var o = 0u; o < nf; o++) {
            // Both ends of a link share its weight's boundary bits.
            let w = share(info.x, params.offset_bits[o].x);
            if ((info.x & (1u << o)) != 0u) {
                let j = u32(i32(i) + params.offsets[o].w);
                y += link_apply(cg_vec[i * nf + o], pi - cg_vec[pp + j].xyz, w);
            }
            if ((info.x & (1u << (nf + o))) != 0u) {
                let j = u32(i32(i) - params.offsets[o].w);
                y += link_apply(cg_vec[j * nf + o], pi - cg_vec[pp + j].xyz, w);
            }
        }
        if ((info.x & SURFACE_BIT) != 0u && (params.plate_count != 0u || params.floor_on != 0u)) {
            y += plate_linear(i, info.x, rest_position(i) + u.xyz, vel[i].xyz).m * pi;
        }
        if (params.volume_on != 0u) {
            y += cell_apply(grid_of(i), pp);
        }
        if (params.contact_tools != 0u) {
            y += contact_tools_linear(i, vel[i].xyz).m * pi;
        }
        cg_vec[sec_ap() + i] = vec4<f32>(y, 0.0);
        if (info.y == 0u) {
            part = dot(pi, y);
        }
    }
    write_partial(lid, wid, nwg, vec4<f32>(part, 0.0, 0.0, 0.0));
}
