// Render: the tools as shaded solids (world-space triangles with normals and an RGBA
// colour), plates and the floor as translucent squares. `fs_main` draws what is in front
// of the object; `fs_ghost` draws, faintly, what the object hides but only inside its
// box (a tool sunk into it), with the depth test reversed.

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) colour: vec4<f32>,
}

@vertex
fn vs_solid(
    @location(0) p: vec3<f32>,
    @location(1) n: vec3<f32>,
    @location(2) c: vec4<f32>,
) -> VsOut {
    var out: VsOut;
    out.clip = frame.view_proj * vec4<f32>(p, 1.0);
    out.world = p;
    out.normal = n;
    out.colour = c;
    return out;
}

@fragment
fn fs_main(v: VsOut) -> @location(0) vec4<f32> {
    return vec4<f32>(v.colour.rgb * shade(v.normal), v.colour.a);
}

// Opacity of a hidden part of a tool inside the object.
const GHOST_ALPHA: f32 = 0.4;

@fragment
fn fs_ghost(v: VsOut) -> @location(0) vec4<f32> {
    let size = vec3<f32>(frame.points.xyz - vec3<u32>(1u)) * frame.spacing.xyz;
    let margin = 0.05 * max(size.x, max(size.y, size.z));
    if (any(v.world < vec3<f32>(-margin)) || any(v.world > size + vec3<f32>(margin))) {
        discard;
    }
    return vec4<f32>(v.colour.rgb * shade(v.normal), GHOST_ALPHA * v.colour.a);
}
