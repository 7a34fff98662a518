// Kernel: the three-element link update, one thread per link slot: advances the stored
// Voigt extension exactly over the step that just ended (equation 3 with dl/dt constant
// over it) and writes the tension at the current time, times the link's cell weight, as a
// force on end a. Mirrors
// link_row in src/cpu.

fn links_kernel(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) {
    let s = linear_id(wid, nwg, lid);
    let nf = params.slots_per_node;
    if (s >= params.node_count * nf) {
        return;
    }
    let a = s / nf;
    let o = s % nf;
    let mask = node_info[a].x;
    if ((mask & (1u << o)) == 0u) {
        return;
    }
    let b = u32(i32(a) + params.offsets[o].w);
    let advance = si.ext_current == 0u;
    let w = share(mask, params.offset_bits[o].x);
    let r = link_update(o, disp[a].xyz, disp[b].xyz, vel[a].xyz, vel[b].xyz, link_ext[s], advance, w);
    link_force[s] = vec4<f32>(r.xyz, 0.0);
    if (advance && si.commit != 0u) {
        link_ext[s] = r.w;
    }
}
