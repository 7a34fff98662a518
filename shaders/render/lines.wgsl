// Render: coloured line segments in world space (links as a wireframe read from the
// displacement buffer; tools, force arrows and axes from a vertex buffer).

struct Frame {
    view_proj: mat4x4<f32>,
    light: vec4<f32>,
    spacing: vec4<f32>,
    points: vec4<u32>,
    counts: vec4<u32>,
    planes: array<vec4<f32>, 17>,
    spheres: array<vec4<f32>, 16>,
    colour: vec4<f32>,
}

@group(0) @binding(0) var<uniform> frame: Frame;
@group(0) @binding(1) var<storage, read> disp: array<vec4<f32>>;

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) colour: vec3<f32>,
}

fn rest_position(i: u32) -> vec3<f32> {
    let px = frame.points.x;
    let py = frame.points.y;
    let g = vec3<u32>(i % px, (i / px) % py, i / (px * py));
    return vec3<f32>(g) * frame.spacing.xyz;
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
