// Kernel (implicit integrator), one thread per node: v += dv, u += h v; constrained nodes
// take their prescribed displacement and velocity for the step's end. Mirrors
// implicit_finish in src/cpu/kernels/implicit_finish.rs.

fn implicit_finish_kernel(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) {
    let i = linear_id(wid, nwg, lid);
    if (i >= params.node_count) {
        return;
    }
    if (params.contact_tools != 0u) {
        clear_tool_weights(i);
    }
    let info = node_info[i];
    let u = disp[i];
    if (info.y != 0u) {
        let k = constraint_kin(info.y);
        disp[i] = vec4<f32>(kin[k].xyz, u.w);
        vel[i] = vec4<f32>(kin[k + 1u].xyz, 0.0);
        note_bounds(rest_position(i) + kin[k].xyz);
        return;
    }
    let v = vel[i].xyz + cg_vec[sec_x() + i].xyz;
    let u_new = u.xyz + params.h_s * v;
    disp[i] = vec4<f32>(u_new, u.w);
    vel[i] = vec4<f32>(v, 0.0);
    note_bounds(rest_position(i) + u_new);
}
