// Kernel: per node, gather the link forces, add contact (plates and floor on surface
// nodes, then the distance and volume tools' spread reactions), the cells' volume term
// and gravity, and
// integrate by symplectic Euler; constrained nodes take their prescribed displacement and
// velocity for the next step instead. Mirrors nodes in src/cpu/kernels/nodes.rs.

// Plates and the floor on surface node i with mask `mask`, each times the node's share of
// its face, with their friction (the node's anchors move on).
fn contact_force(i: u32, mask: u32, pos: vec3<f32>, v: vec3<f32>) -> vec3<f32> {
    var f = vec3<f32>(0.0);
    let planes = params.plate_count + params.floor_on;
    for (var t = 0u; t < planes; t++) {
        let c = plane_contact(t, i, mask, pos, v, true);
        f += c.pen.xyz + c.fric;
    }
    return f;
}

fn nodes_kernel(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) {
    let i = linear_id(wid, nwg, lid);
    if (i >= params.node_count) {
        return;
    }
    var tools_f = vec3<f32>(0.0);
    if (params.contact_tools != 0u) {
        tools_f = contact_tools_force(i, true);
    }
    if (si.commit == 0u) {
        // A sample taken without a step only clears the volume tools' node sums.
        return;
    }
    let info = node_info[i];
    if (info.y != 0u) {
        let k = constraint_kin(info.y);
        disp[i] = vec4<f32>(kin[k].xyz, disp[i].w);
        vel[i] = vec4<f32>(kin[k + 1u].xyz, 0.0);
        note_bounds(rest_position(i) + kin[k].xyz);
        return;
    }
    let u = disp[i];
    var v = vel[i].xyz;
    var f = gather_links(i, info.x);
    if ((info.x & SURFACE_BIT) != 0u) {
        f += contact_force(i, info.x, rest_position(i) + u.xyz, v);
    }
    f += tools_f;
    if (params.volume_on != 0u) {
        f += cell_gather(grid_of(i));
    }
    let inv_m = u.w;
    if (params.gravity_on != 0u) {
        f += params.gravity_m_s2 / inv_m;
    }
    let h = params.h_s;
    v += (h * inv_m) * f;
    let u_new = u.xyz + h * v;
    disp[i] = vec4<f32>(u_new, inv_m);
    vel[i] = vec4<f32>(v, 0.0);
    note_bounds(rest_position(i) + u_new);
}
