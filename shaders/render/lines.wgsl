// Render: coloured line segments in world space (links as a wireframe read from the
// displacement buffer; tools, force arrows and axes from a vertex buffer).

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) colour: vec3<f32>,
}

// A link end: node index i of the lattice (the index buffer holds link pairs).
@vertex
fn vs_link(@builtin(vertex_index) i: u32) -> VsOut {
    var out: VsOut;
    out.clip = frame.view_proj * vec4<f32>(rest_position(i) + disp[i].xyz, 1.0);
    out.clip.z = out.clip.z - 1e-4 * out.clip.w;
    out.colour = vec3<f32>(0.15, 0.15, 0.2);
    return out;
}

// A free segment end: position (m) and colour.
@vertex
fn vs_free(@location(0) p: vec3<f32>, @location(1) c: vec3<f32>) -> VsOut {
    var out: VsOut;
    out.clip = frame.view_proj * vec4<f32>(p, 1.0);
    out.colour = c;
    return out;
}

@fragment
fn fs_main(v: VsOut) -> @location(0) vec4<f32> {
    return vec4<f32>(v.colour, 1.0);
}
