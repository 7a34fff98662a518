// Shared by the render shaders (each is appended to this file): the frame uniform
// (mirrored by FrameUniform in src/view/render.rs), the node displacements the vertex
// stages read (the simulation's own buffer or the CPU path's upload), and the rest
// position of node i from its grid index.

struct Frame {
    // Clip from world (m).
    view_proj: mat4x4<f32>,
    // xyz: unit direction towards the light; w: ambient share.
    light: vec4<f32>,
    // xyz: lattice spacing (m); w: 1 to highlight penetration.
    spacing: vec4<f32>,
    // xyz: points per axis; w: planes in use.
    points: vec4<u32>,
    // x: contact spheres in use.
    counts: vec4<u32>,
    // Per plate or floor: xyz inward normal, w: -dot(normal, point) (m).
    planes: array<vec4<f32>, 17>,
    // Per distance or volume tool: xyz centre (m), w: bounding radius (m).
    spheres: array<vec4<f32>, 16>,
    // RGB of the object; a: unused.
    colour: vec4<f32>,
}

@group(0) @binding(0) var<uniform> frame: Frame;
// Displacement from rest (m) in xyz, per node (w: unused here).
@group(0) @binding(1) var<storage, read> disp: array<vec4<f32>>;

fn rest_position(i: u32) -> vec3<f32> {
    let px = frame.points.x;
    let py = frame.points.y;
    let g = vec3<u32>(i % px, (i / px) % py, i / (px * py));
    return vec3<f32>(g) * frame.spacing.xyz;
}
