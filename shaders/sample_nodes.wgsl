// Kernel (sample steps only): one thread per sample entry. An entry (node, code) is the
// penalty of plate `code` on a surface node (code < plates), a distance or volume tool's
// result (code >= CONTACT_CODE), or the total force on a constrained node (links, contact,
// the volume term, gravity: its reaction). Runs between the contact and nodes kernels of a sample's first
// step, so it sees the state at the sample time. Mirrors sample_now in src/cpu.

const CONTACT_CODE: u32 = 0x40000000u;

// Plate t's penalty on a node with mask `mask`, times the node's share of its face.
fn plate_on(t: u32, mask: u32, pos: vec3<f32>, v: vec3<f32>) -> vec4<f32> {
    let p = params.plates[t];
    let base = step_info.kin_base;
    let w = share(mask, p.share_bits);
    return plane_penalty(p.normal_lambda.xyz, kin[base + 2u * t].xyz, kin[base + 2u * t + 1u].xyz,
                         pos, v, p.normal_lambda.w * w, p.mu * w);
}

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let e = linear_id(wid, nwg, lid);
    if (e >= params.flags.z) {
        return;
    }
    let entry = entries[e];
    if (entry.y >= CONTACT_CODE) {
        // A distance or volume tool's result: part 0 force and penetration, 1 the point.
        let c = entry.y - CONTACT_CODE;
        contrib[e] = cout[COUT_STRIDE * (c >> 1u) + (c & 1u)];
        return;
    }
    let i = entry.x;
    let u = disp[i];
    let v = vel[i].xyz;
    let pos = rest_position(i) + u.xyz;
    let plates = params.counts.y;
    let info = node_info[i];
    if (entry.y < plates) {
        contrib[e] = plate_on(entry.y, info.x, pos, v);
        return;
    }
    var f = gather_links(i, info.x);
    if ((info.x & SURFACE_BIT) != 0u) {
        for (var t = 0u; t < plates; t++) {
            f += plate_on(t, info.x, pos, v).xyz;
        }
        if (params.flags.y != 0u) {
            let w = share(info.x, params.shares.x);
            f += plane_penalty(params.floor_normal.xyz, params.floor_point.xyz, vec3<f32>(0.0), pos, v,
                               params.floor_point.w * w, params.floor_normal.w * w).xyz;
        }
    }
    if (params.contact.x != 0u) {
        f += contact_tools_force(i, false);
    }
    if (params.cells_on.x != 0u) {
        f += cell_gather(grid_of(i));
    }
    if (params.flags.x != 0u) {
        f += params.gravity.xyz / u.w;
    }
    contrib[e] = vec4<f32>(f, 0.0);
}
