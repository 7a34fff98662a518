// Kernel (implicit integrator), one thread per link slot: the link's direction and
// geometric stiffness for the system, and its tension predicted for the step's end
// (rate held, Voigt extension on its exact update) with the direction turned by the ends'
// relative velocity, as the force on end a. Mirrors implicit_links in src/cpu/kernels/implicit_links.rs.
// Thread 0 also resets the solve's flags (keeping its count of iterations over all steps).

fn implicit_links_kernel(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) {
    let s = linear_id(wid, nwg, lid);
    if (s == 0u) {
        cg_scal[1] = vec4<f32>(0.0, 0.0, 0.0, cg_scal[1].w);
    }
    let nf = params.slots_per_node;
    if (s >= params.node_count * nf) {
        return;
    }
    let a = s / nf;
    let o = s % nf;
    cg_vec[s] = vec4<f32>(0.0);
    link_force[s] = vec4<f32>(0.0);
    let mask = node_info[a].x;
    if ((mask & (1u << o)) == 0u) {
        return;
    }
    let b = u32(i32(a) + params.offsets[o].w);
    let rest = params.offset_rest[o];
    let d = rest.xyz + (disp[b].xyz - disp[a].xyz);
    let len = length(d);
    if (len <= 1e-6 * rest.w) {
        return;
    }
    let dir = d / len;
    let w = vel[b].xyz - vel[a].xyz;
    let ldot = dot(w, dir);
    let c = params.link;
    let tension = ((c.t_rate + c.t_ext * c.x_rate) * ldot + c.t_ext * (1.0 - c.x_loss) * link_ext[s])
        * share(mask, params.offset_bits[o].x);
    let kg = max(tension, 0.0) / len;
    let across = w - dir * ldot;
    cg_vec[s] = vec4<f32>(dir, kg);
    link_force[s] = vec4<f32>(dir * tension + across * (params.h_s * kg), 0.0);
}
