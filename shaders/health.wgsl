// Kernel (sample steps only): per workgroup of nodes, the largest squared displacement
// (m^2) and squared speed (m^2/s^2), with non-finite values mapped to the largest f32 so
// that divergence is seen. Results go to contrib[health base + workgroup].

const BIG: f32 = 3.0e38;

var<workgroup> partial: array<vec2<f32>, WG>;

fn finite_or_big(x: f32) -> f32 {
    // NaN fails every comparison, infinity fails the upper bound.
    if (x >= 0.0 && x <= BIG) {
        return x;
    }
    return BIG;
}

fn health_kernel(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) {
    let i = linear_id(wid, nwg, lid);
    var m = vec2<f32>(0.0);
    if (i < params.node_count) {
        let u = disp[i].xyz;
        let v = vel[i].xyz;
        m = vec2<f32>(finite_or_big(dot(u, u)), finite_or_big(dot(v, v)));
    }
    partial[lid] = m;
    workgroupBarrier();
    for (var stride = WG / 2u; stride > 0u; stride = stride / 2u) {
        if (lid < stride) {
            partial[lid] = max(partial[lid], partial[lid + stride]);
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        let g = wid.y * nwg.x + wid.x;
        contrib[params.health_base + g] = vec4<f32>(partial[0], 0.0, 0.0);
    }
}
