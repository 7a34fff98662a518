// Kernel (sample steps only): one workgroup per output slot reduces that slot's range of
// contributions in a fixed order (strided per thread, then a tree), so the result is the
// same run to run. Mode 0: sum xyz, max w (tool force and depth, constraint reaction).
// Mode 1: max of every component (health).

struct Range {
    start: u32,
    end: u32,
    mode: u32,
    pad: u32,
}

@group(0) @binding(0) var<storage, read> ranges: array<Range>;
@group(0) @binding(1) var<storage, read> contrib: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> sample_out: array<vec4<f32>>;

const WG: u32 = 64u;

var<workgroup> partial: array<vec4<f32>, 64>;

fn combine(a: vec4<f32>, b: vec4<f32>, mode: u32) -> vec4<f32> {
    if (mode == 0u) {
        return vec4<f32>(a.xyz + b.xyz, max(a.w, b.w));
    }
    return max(a, b);
}

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let r = ranges[wid.x];
    var acc = vec4<f32>(0.0);
    for (var e = r.start + lid; e < r.end; e += WG) {
        acc = combine(acc, contrib[e], r.mode);
    }
    partial[lid] = acc;
    workgroupBarrier();
    for (var stride = 32u; stride > 0u; stride = stride / 2u) {
        if (lid < stride) {
            partial[lid] = combine(partial[lid], partial[lid + stride], r.mode);
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        sample_out[wid.x] = partial[0];
    }
}
