// Render: the lattice's boundary faces, shaded. The vertex stage reads each node's
// displacement straight from the simulation's buffer (the GPU stepper's `disp`, or the
// renderer's copy of the CPU stepper's), the rest position from the node's grid index.
// Normals are per face, from the deformed positions (screen-space derivatives).

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) contact: f32,
}

// 1 where the node is inside a plate, the floor or a tool's bounding sphere.
fn in_contact(p: vec3<f32>) -> f32 {
    var c = 0.0;
    for (var k = 0u; k < frame.points.w; k++) {
        let pl = frame.planes[k];
        if (dot(pl.xyz, p) + pl.w < 0.0) {
            c = 1.0;
        }
    }
    for (var k = 0u; k < frame.counts.x; k++) {
        let s = frame.spheres[k];
        if (distance(s.xyz, p) < s.w) {
            c = 1.0;
        }
    }
    return c * frame.spacing.w;
}

@vertex
fn vs_main(@builtin(vertex_index) i: u32) -> VsOut {
    let p = rest_position(i) + disp[i].xyz;
    var out: VsOut;
    out.clip = frame.view_proj * vec4<f32>(p, 1.0);
    out.world = p;
    out.contact = in_contact(p);
    return out;
}

@fragment
fn fs_main(v: VsOut, @builtin(front_facing) front: bool) -> @location(0) vec4<f32> {
    var n = normalize(cross(dpdx(v.world), dpdy(v.world)));
    let l = frame.light.xyz;
    let shade = frame.light.w + (1.0 - frame.light.w) * abs(dot(n, l));
    let base = mix(frame.colour.rgb, vec3<f32>(0.9, 0.15, 0.1), clamp(v.contact, 0.0, 1.0));
    return vec4<f32>(base * shade, 1.0);
}
