// Kernel (implicit integrator), one thread per node: AP = A P (mass, every incident link's
// block seen from this end, the plates' and floor's block on surface nodes, the volume
// term's cells, the tools'), and the workgroup's partial sum of P . AP over the free
// nodes; the product of the start's guess (in P) before the iterations, whose products
// cg_search forms. Mirrors cg_matvec in src/cpu/kernels/cg.rs.

fn cg_matvec_kernel(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) {
    if (cg_finished(lid)) {
        return;
    }
    system_product(wid, nwg, lid, sec_p());
}

// AP = A v for v = vec_at(base, ..), and the workgroup's partial v . Av over the free
// nodes.
fn system_product(wid: vec3<u32>, nwg: vec3<u32>, lid: u32, base: u32) {
    let i = linear_id(wid, nwg, lid);
    var part = 0.0;
    if (i < params.node_count) {
        let info = node_info[i];
        let nf = params.slots_per_node;
        let pi = vec_at(base, i);
        let u = disp[i];
        var y = pi / u.w;
        for (var o = 0u; o < nf; o++) {
            // Both ends of a link share its weight's boundary bits.
            let w = share(info.x, params.offset_bits[o].x);
            if ((info.x & (1u << o)) != 0u) {
                let j = u32(i32(i) + params.offsets[o].w);
                y += link_apply(cg_vec[i * nf + o], pi - vec_at(base, j), w);
            }
            if ((info.x & (1u << (nf + o))) != 0u) {
                let j = u32(i32(i) - params.offsets[o].w);
                y += link_apply(cg_vec[j * nf + o], pi - vec_at(base, j), w);
            }
        }
        if ((info.x & SURFACE_BIT) != 0u && (params.plate_count != 0u || params.floor_on != 0u)) {
            y += plate_linear(i, info.x, rest_position(i) + u.xyz, vel[i].xyz).m * pi;
        }
        if (params.volume_on != 0u) {
            y += cell_apply(grid_of(i), base);
        }
        if (params.contact_tools != 0u) {
            y += contact_tools_linear(i, vel[i].xyz).m * pi;
        }
        cg_vec[sec_ap() + i] = vec4<f32>(y, 0.0);
        if (base == SEARCH) {
            cg_vec[sec_search(u32(cg_scal[1].z)) + i] = vec4<f32>(pi, 0.0);
        }
        if (info.y == 0u) {
            part = dot(pi, y);
        }
    }
    write_partial(lid, wid, nwg, vec4<f32>(part, 0.0, 0.0, 0.0));
}
