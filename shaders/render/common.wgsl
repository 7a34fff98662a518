// Shared by the render shaders (each is appended to this file): the frame uniform
// (mirrored by FrameUniform in src/view/render.rs), the node displacements the vertex
// stages read (the simulation's own buffer or the CPU path's upload), and the rest
// position of node i from its grid index.

// A distance or volume tool as the surface shader sees it (mirrored by ToolUniform).
struct Tool {
    // xyz: centre (m); w: shape (0 point, 1 box, 2 sphere, 3 capsule, 4 mesh by its
    // bounding box).
    centre: vec4<f32>,
    // The tool's orientation as a unit quaternion (x, y, z, w).
    rotation: vec4<f32>,
    // Box and mesh: half edges (m); sphere: x radius (m); capsule: x radius, y half
    // length (m).
    dims: vec4<f32>,
}

struct Frame {
    // Clip from world (m).
    view_proj: mat4x4<f32>,
    // xyz: unit direction towards the light; w: ambient share.
    light: vec4<f32>,
    // xyz: lattice spacing (m); w: 1 to tint nodes inside a tool (plain map).
    spacing: vec4<f32>,
    // xyz: points per axis; w: planes in use.
    points: vec4<u32>,
    // x: tools in use; y: colour map (0 plain, 1 displacement, 2 penetration,
    // 3 pressure).
    counts: vec4<u32>,
    // x, y: the values at the ramp's two ends (m or Pa); z: bulk modulus (Pa).
    range: vec4<f32>,
    // Per plate or floor: xyz inward normal, w: -dot(normal, point) (m).
    planes: array<vec4<f32>, 17>,
    // Per distance or volume tool.
    tools: array<Tool, 16>,
    // The colour map's stops, linear RGB (src/view/colour.rs RAMP).
    ramp: array<vec4<f32>, 5>,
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

// Lambert shading with the frame's light and ambient share.
fn shade(n: vec3<f32>) -> f32 {
    return frame.light.w + (1.0 - frame.light.w) * abs(dot(normalize(n), frame.light.xyz));
}
