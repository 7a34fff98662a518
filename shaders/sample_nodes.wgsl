// Kernel (sample steps only): one thread per sample entry. An entry (node, code) is the
// penalty of plate `code` on a surface node (code < plates), a distance or volume tool's
// result (code >= CONTACT_CODE), or the total force on a constrained node (links, contact,
// the volume term, gravity: its reaction). Runs between the contact and nodes kernels of a sample's first
// step, so it sees the state at the sample time. Mirrors sample_nodes in src/cpu/kernels/sample_nodes.rs.

const CONTACT_CODE: u32 = 0x40000000u;

// Plate t's penalty on node i, times the node's share of its face, with its friction (the
// anchor read, not moved).
fn plate_on(t: u32, i: u32, pos: vec3<f32>, v: vec3<f32>) -> vec4<f32> {
    let c = plane_contact(t, i, node_info[i].x, pos, v, false);
    return vec4<f32>(c.pen.xyz + c.fric, c.pen.w);
}

fn sample_nodes_kernel(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) {
    let e = linear_id(wid, nwg, lid);
    if (e >= params.sample_entries) {
        return;
    }
    let entry = entries[e];
    if (entry.y >= CONTACT_CODE) {
        // A distance or volume tool's result: part 0 force and penetration, 1 the point,
        // 2 the torque.
        let c = entry.y - CONTACT_CODE;
        let part = c % CONTACT_PARTS;
        contrib[e] = cout[COUT_STRIDE * (c / CONTACT_PARTS) + select(part, COUT_TORQUE, part == 2u)];
        return;
    }
    let i = entry.x;
    let u = disp[i];
    let v = vel[i].xyz;
    let pos = rest_position(i) + u.xyz;
    let plates = params.plate_count;
    let info = node_info[i];
    if (entry.y < plates) {
        contrib[e] = plate_on(entry.y, i, pos, v);
        return;
    }
    var f = gather_links(i, info.x);
    if ((info.x & SURFACE_BIT) != 0u) {
        for (var t = 0u; t < plates + params.floor_on; t++) {
            let c = plane_contact(t, i, info.x, pos, v, false);
            f += c.pen.xyz + c.fric;
        }
    }
    if (params.contact_tools != 0u) {
        f += contact_tools_force(i, false);
    }
    if (params.volume_on != 0u) {
        f += cell_gather(grid_of(i));
    }
    if (params.gravity_on != 0u) {
        f += params.gravity_m_s2 / u.w;
    }
    contrib[e] = vec4<f32>(f, 0.0);
}
