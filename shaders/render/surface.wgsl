// Render: the lattice's boundary faces, shaded and coloured. The vertex stage reads each
// node's displacement straight from the simulation's buffer (the GPU stepper's `disp`, or
// the renderer's copy of the CPU stepper's), the rest position from the node's grid
// index, and finds the colour map's value at the node: its displacement magnitude, its
// depth inside a tool, plate or the floor, or the volume term's pressure averaged over
// its cells. Normals are per face, from the deformed positions (screen-space
// derivatives).

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) world: vec3<f32>,
    // The colour map's value (m or Pa), or 1 inside a tool for the plain map.
    @location(1) value: f32,
}

// v turned by the inverse of the unit quaternion q.
fn unrotate(q: vec4<f32>, v: vec3<f32>) -> vec3<f32> {
    let u = -q.xyz;
    let t = 2.0 * cross(u, v);
    return v + q.w * t + cross(u, t);
}

// Signed distance (m) from the tool's surface to p: negative inside.
fn tool_distance(t: Tool, p: vec3<f32>) -> f32 {
    let kind = u32(t.centre.w);
    let l = unrotate(t.rotation, p - t.centre.xyz);
    if (kind == 2u) {
        return length(l) - t.dims.x;
    }
    if (kind == 3u) {
        let z = clamp(l.z, -t.dims.y, t.dims.y);
        return length(l - vec3<f32>(0.0, 0.0, z)) - t.dims.x;
    }
    if (kind == 1u || kind == 4u) {
        let q = abs(l) - t.dims.xyz;
        return length(max(q, vec3<f32>(0.0))) + min(max(q.x, max(q.y, q.z)), 0.0);
    }
    // A point has no inside.
    return 1.0;
}

// The deepest a point lies inside a plate, the floor or a tool, m (0 outside them all).
fn penetration(p: vec3<f32>) -> f32 {
    var d = 0.0;
    for (var k = 0u; k < frame.points.w; k++) {
        let pl = frame.planes[k];
        d = max(d, -(dot(pl.xyz, p) + pl.w));
    }
    for (var k = 0u; k < frame.counts.x; k++) {
        d = max(d, -tool_distance(frame.tools[k], p));
    }
    return d;
}

fn position(g: vec3<u32>) -> vec3<f32> {
    let i = g.x + frame.points.x * (g.y + frame.points.y * g.z);
    return vec3<f32>(g) * frame.spacing.xyz + disp[i].xyz;
}

// J = V / V0 of the cell whose lowest corner is g, at its centre (the trilinear map's
// Jacobian there: exact for an affine deformation).
fn cell_ratio(g: vec3<u32>) -> f32 {
    var e = array<vec3<f32>, 3>(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0));
    for (var k = 0u; k < 8u; k++) {
        let b = vec3<u32>(k & 1u, (k >> 1u) & 1u, k >> 2u);
        let x = position(g + b);
        let s = vec3<f32>(b) * 2.0 - vec3<f32>(1.0);
        e[0] += 0.25 * s.x * x;
        e[1] += 0.25 * s.y * x;
        e[2] += 0.25 * s.z * x;
    }
    let h = frame.spacing.xyz;
    return dot(e[0], cross(e[1], e[2])) / (h.x * h.y * h.z);
}

// The volume term's elastic pressure bulk (1 - J) (Pa) averaged over node g's cells.
fn pressure(g: vec3<u32>) -> f32 {
    var sum = 0.0;
    var cells = 0.0;
    for (var k = 0u; k < 8u; k++) {
        let b = vec3<u32>(k & 1u, (k >> 1u) & 1u, k >> 2u);
        // The cell with corner g at its corner b.
        if (any(g < b) || any(g - b + vec3<u32>(1u) >= frame.points.xyz)) {
            continue;
        }
        sum += frame.range.z * (1.0 - cell_ratio(g - b));
        cells += 1.0;
    }
    return sum / max(cells, 1.0);
}

@vertex
fn vs_main(@builtin(vertex_index) i: u32) -> VsOut {
    let px = frame.points.x;
    let py = frame.points.y;
    let g = vec3<u32>(i % px, (i / px) % py, i / (px * py));
    let p = rest_position(i) + disp[i].xyz;
    var out: VsOut;
    out.clip = frame.view_proj * vec4<f32>(p, 1.0);
    out.world = p;
    switch frame.counts.y {
        case 1u: {
            out.value = length(disp[i].xyz);
        }
        case 2u: {
            out.value = penetration(p);
        }
        case 3u: {
            out.value = pressure(g);
        }
        default: {
            out.value = select(0.0, frame.spacing.w, penetration(p) > 0.0);
        }
    }
    return out;
}

// The colour map at t in 0..1 (clamped): the five stops interpolated linearly.
fn ramp(t: f32) -> vec3<f32> {
    let x = clamp(t, 0.0, 1.0) * 4.0;
    let i = min(u32(floor(x)), 3u);
    return mix(frame.ramp[i].rgb, frame.ramp[i + 1u].rgb, x - f32(i));
}

@fragment
fn fs_main(v: VsOut) -> @location(0) vec4<f32> {
    let n = cross(dpdx(v.world), dpdy(v.world));
    var base: vec3<f32>;
    if (frame.counts.y == 0u) {
        base = mix(frame.colour.rgb, vec3<f32>(0.9, 0.15, 0.1), clamp(v.value, 0.0, 1.0));
    } else {
        let span = max(frame.range.y - frame.range.x, 1e-30);
        base = ramp((v.value - frame.range.x) / span);
    }
    return vec4<f32>(base * shade(n), 1.0);
}
