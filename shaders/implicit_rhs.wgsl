// Kernel (implicit integrator), one thread per node: the right-hand side h F* (predicted
// link forces, plates and floor linearised, the distance and volume tools' reactions, the
// volume term's predicted pressure and gravity), the inverse of the system's diagonal, and the starting guess: the prescribed
// velocity change on constrained nodes, the previous step's solution elsewhere. Mirrors
// implicit_rhs in src/cpu/kernels/implicit_rhs.rs.

fn implicit_rhs_kernel(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) {
    let i = linear_id(wid, nwg, lid);
    if (i >= params.node_count) {
        return;
    }
    let info = node_info[i];
    let u = disp[i];
    let v = vel[i].xyz;
    // The tools' force at the step's start and its linearised change (the weights stay
    // for the products; implicit_finish clears them).
    var tools_f = vec3<f32>(0.0);
    var tools_m = mat3x3<f32>(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0));
    if (params.contact_tools != 0u) {
        let lin = contact_tools_linear(i, v);
        tools_f = contact_tools_force(i, false) + lin.f;
        tools_m = lin.m;
    }
    let h = params.h_s;
    if (info.y != 0u) {
        let k = constraint_kin(info.y);
        let dv = (kin[k].xyz - u.xyz) / h - v;
        cg_vec[sec_x() + i] = vec4<f32>(dv, 0.0);
        cg_vec[sec_xp() + i] = vec4<f32>(dv, 0.0);
        cg_vec[sec_p() + i] = vec4<f32>(dv, 0.0);
        cg_vec[sec_r() + i] = vec4<f32>(0.0);
        cg_vec[sec_di() + i] = vec4<f32>(0.0);
        return;
    }
    let mass = 1.0 / u.w;
    var f = gather_links(i, info.x);
    var diag = vec3<f32>(mass);
    let nf = params.slots_per_node;
    let hc = params.h_damping_kg;
    let h2 = params.h_sq_s2;
    for (var o = 0u; o < nf; o++) {
        let hcw = hc * share(info.x, params.offset_bits[o].x);
        if ((info.x & (1u << o)) != 0u) {
            let j = cg_vec[i * nf + o];
            diag += (hcw - h2 * j.w) * j.xyz * j.xyz + vec3<f32>(h2 * j.w);
        }
        if ((info.x & (1u << (nf + o))) != 0u) {
            let b = u32(i32(i) - params.offsets[o].w);
            let j = cg_vec[b * nf + o];
            diag += (hcw - h2 * j.w) * j.xyz * j.xyz + vec3<f32>(h2 * j.w);
        }
    }
    if ((info.x & SURFACE_BIT) != 0u && (params.plate_count != 0u || params.floor_on != 0u)) {
        if (params.friction_on != 0u) {
            // Friction at the step's start, the anchors moved on (plate_linear reads them:
            // a sticking node's anchor spring and damper go in the system; a sliding
            // node's cone force stays explicit).
            for (var t = 0u; t < params.plate_count + params.floor_on; t++) {
                f += plane_contact(t, i, info.x, rest_position(i) + u.xyz, v, true).fric;
            }
        }
        let pl = plate_linear(i, info.x, rest_position(i) + u.xyz, v);
        f += pl.f;
        diag += vec3<f32>(pl.m[0].x, pl.m[1].y, pl.m[2].z);
    }
    f += tools_f;
    diag += vec3<f32>(tools_m[0].x, tools_m[1].y, tools_m[2].z);
    if (params.volume_on != 0u) {
        // The pressure at the step's end, linearised: p - h bulk (dV/dt) / V0.
        let g = grid_of(i);
        let kr = h * params.bulk_pa / params.cell_rest_volume_m3;
        for (var k = 0u; k < 8u; k++) {
            let c = cell_of_corner(g, k);
            if (c.w == 0xffffffffu) {
                continue;
            }
            let e = cell_corner[c.w * 8u + k];
            f += e.xyz * (e.w - kr * cell_rate(c.w, c.xyz, 0xffffffffu));
            diag += params.volume_coeff_kg_m4 * e.xyz * e.xyz;
        }
    }
    if (params.gravity_on != 0u) {
        f += params.gravity_m_s2 * mass;
    }
    cg_vec[sec_r() + i] = vec4<f32>(h * f, 0.0);
    // The start: the last two solutions extrapolated (cg_solve in src/cpu/kernels/cg.rs).
    let x_last = cg_vec[sec_x() + i].xyz;
    let x0 = vec4<f32>(2.0 * x_last - cg_vec[sec_xp() + i].xyz, 0.0);
    cg_vec[sec_xp() + i] = vec4<f32>(x_last, 0.0);
    cg_vec[sec_x() + i] = x0;
    cg_vec[sec_p() + i] = x0;
    cg_vec[sec_di() + i] = vec4<f32>(1.0 / diag, 1.0);
}
