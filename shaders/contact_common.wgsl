// Contact of the distance and volume tools: bindings, the deformed lattice's geometry and
// the per-node spreading. Appended to common.wgsl for every lattice kernel. Each function
// is the f32 twin of the one of the same name in src/cpu/kernels/contact_common.rs (or
// contact_force.rs, voxel_overlap.rs), with the same iteration counts and tolerances.
//
// Cell c (each coordinate < cells) has corner k = dx + 2 dy + 4 dz at grid point
// c + (dx, dy, dz); local coordinates xi in [0, 1]^3. A surface face (side s, i, j): side
// s is normal to axis s / 2, at its minimum (even s) or maximum (odd s); (i, j) run along
// axes (a + 1) % 3 and (a + 2) % 3; corners (0,0), (1,0), (1,1), (0,1).

const CONTACT_DISTANCE: u32 = 0u;
const CONTACT_VOLUME: u32 = 1u;
const NEWTON_ITERS: u32 = 8u;
const WALK_MAX: u32 = 16u;
const INSIDE_EPS: f32 = 1e-6;
const PROJECT_ITERS: u32 = 8u;
const MAX_HANDOVER: u32 = 8u;
const ENTRY_WINDOW: i32 = 16;
// Fixed-point unit of a voxel's trilinear weights (the node sums are 64-bit).
const WEIGHT_ONE: f32 = 16777216.0;
// vec4s of `cout` per contact tool, u32s of `cacc` per tool header.
const COUT_STRIDE: u32 = 12u;
const CACC_HEADER: u32 = 32u;
// The `cout` slot of a contact tool's torque; sample slots per contact tool (force and
// penetration, point, torque).
const COUT_TORQUE: u32 = 9u;
const CONTACT_PARTS: u32 = 3u;
// Fixed-point unit of a voxel's occupancy.
const OCC_ONE: f32 = 65536.0;

struct ContactTool {
    // x: kind (CONTACT_DISTANCE, CONTACT_VOLUME); y: first voxel; z: voxel count;
    // w: the friction coefficient's f32 bits (STICK for "stick", negative: none).
    info: vec4<u32>,
    // xyz: voxel grid size; w: first u32 of its node accumulators in `cacc`.
    dims: vec4<u32>,
    // x: lambda (N/m or N/m^3); y: mu (N*s/m); z: voxel edge (m); w: voxel volume (m^3).
    coeffs: vec4<f32>,
    // xyz: half extents of the shape's local bounding box (m).
    half: vec4<f32>,
}

@group(1) @binding(4) var<storage, read> ctools: array<ContactTool>;
// Per tool voxel: xyz its index in the tool's grid; w bits 0-5 the boundary normal
// (each component + 1 in two bits), bits 8- the tool.
@group(1) @binding(5) var<storage, read> tool_voxels: array<vec4<u32>>;
// [0, 6): the box holding every node after the last step (m), as ordered_bits: 0-2 the
// largest x, y, z, 3-5 the largest -x, -y, -z (0: empty); then per contact tool a header of
// CACC_HEADER words (volume, all 64-bit lo/hi pairs of occupancy-weighted sums in
// OCC_ONE units: +0 count, +2 + 4a / +4 + 4a the positive / negative boundary normal along
// axis a, +14 + 2a the index along axis a; +20 the voxels partly inside, a plain count;
// distance: face + 1 or 0, the four corner nodes); then per volume tool 64-bit weight
// sums per node (lo, hi).
@group(1) @binding(6) var<storage, read_write> cacc: array<atomic<u32>>;
// Per contact tool, COUT_STRIDE vec4s: 0 force on the object (N) and penetration (m or
// m^3); 1 contact point or centroid (m) and 1 when in contact; 2 force per overlapping
// voxel (N) and the voxel count; 3 last force direction and 1 when set (volume);
// 4 corner weights (distance); 5 previous point (m) and 1 when set (distance); friction:
// 6 the material point held, in rest coordinates (m), and 1 while held; 7 the tool's point
// held there, in the tool's frame (m), and the tangential stiffness last used (N/m);
// 8 the friction on the object (N) and the normal force (N); the normal penalty
// linearised for the implicit system: 10 the unit direction of the normal force on the
// object and 1 while in contact, 11 its stiffness along it (N/m: lambda, or lambda times
// the overlap's footprint), its damping mu (N*s/m) and the tool's speed along it (m/s).
@group(1) @binding(7) var<storage, read_write> cout: array<vec4<f32>>;

fn cells() -> vec3<u32> {
    return params.points - vec3<u32>(1u);
}

fn node_of(g: vec3<u32>) -> u32 {
    return g.x + params.points.x * (g.y + params.points.y * g.z);
}

fn node_pos(i: u32) -> vec3<f32> {
    return rest_position(i) + disp[i].xyz;
}

fn quat_rotate(q: vec4<f32>, v: vec3<f32>) -> vec3<f32> {
    let t = 2.0 * cross(q.xyz, v);
    return v + q.w * t + cross(q.xyz, t);
}

fn tool_header(j: u32) -> u32 {
    return CACC_HEADER + CACC_HEADER * j;
}

// Pose of contact tool j at this step: position (m), velocity (m/s), quaternion (xyzw).
fn tool_kin(j: u32, part: u32) -> vec4<f32> {
    return kin[si.kin_base + params.contact_kin_base + 3u * j + part];
}

// Contact tool j's velocity over the step (the chord to its pose at the step's end, m/s;
// the implicit integrator's kinematics only).
fn tool_next_velocity(j: u32) -> vec3<f32> {
    return kin[si.kin_base + params.plates_end_kin_base + params.plate_count + j].xyz;
}

fn corner_of(c: vec3<u32>, k: u32) -> u32 {
    return node_of(c + vec3<u32>(k & 1u, (k >> 1u) & 1u, (k >> 2u) & 1u));
}

fn trilinear_weights(xi: vec3<f32>) -> array<f32, 8> {
    var w: array<f32, 8>;
    for (var k = 0u; k < 8u; k++) {
        let b = vec3<f32>(f32(k & 1u), f32((k >> 1u) & 1u), f32((k >> 2u) & 1u));
        let f = mix(vec3<f32>(1.0) - xi, xi, b);
        w[k] = f.x * f.y * f.z;
    }
    return w;
}

// Local coordinates of p in cell c (xyz) and 1 in w, or w = 0 when the map is singular;
// Newton from `start`.
fn inverse_trilinear(c: vec3<u32>, p: vec3<f32>, start: vec3<f32>) -> vec4<f32> {
    var x: array<vec3<f32>, 8>;
    for (var k = 0u; k < 8u; k++) {
        x[k] = node_pos(corner_of(c, k));
    }
    let d = x[7] - x[0];
    let scale = max(dot(d, d), 1e-30);
    var xi = clamp(start, vec3<f32>(-1.0), vec3<f32>(2.0));
    for (var it = 0u; it < NEWTON_ITERS; it++) {
        var w = trilinear_weights(xi);
        var q = vec3<f32>(0.0);
        var c0 = vec3<f32>(0.0);
        var c1 = vec3<f32>(0.0);
        var c2 = vec3<f32>(0.0);
        for (var k = 0u; k < 8u; k++) {
            q += w[k] * x[k];
            let b = vec3<f32>(f32(k & 1u), f32((k >> 1u) & 1u), f32((k >> 2u) & 1u));
            let f = mix(vec3<f32>(1.0) - xi, xi, b);
            let s = 2.0 * b - vec3<f32>(1.0);
            c0 += (s.x * f.y * f.z) * x[k];
            c1 += (f.x * s.y * f.z) * x[k];
            c2 += (f.x * f.y * s.z) * x[k];
        }
        let j = mat3x3<f32>(c0, c1, c2);
        let det = determinant(j);
        if (abs(det) <= 1e-9 * scale * sqrt(scale)) {
            return vec4<f32>(xi, 0.0);
        }
        // Inverse by the adjugate.
        let inv_t = mat3x3<f32>(cross(c1, c2), cross(c2, c0), cross(c0, c1)) * (1.0 / det);
        let step = transpose(inv_t) * (p - q);
        xi = clamp(xi + step, vec3<f32>(-1.0), vec3<f32>(2.0));
        if (max(abs(step.x), max(abs(step.y), abs(step.z))) < 1e-6) {
            break;
        }
    }
    return vec4<f32>(xi, 1.0);
}

struct Located {
    cell: vec3<u32>,
    xi: vec3<f32>,
    inside: bool,
    // Inside, or outside just past the lattice's boundary (xi says how far).
    surface: bool,
}

// The deformed cell holding p: a walk from its rest cell (locate in src/cpu/kernels/contact_common.rs).
fn locate(p: vec3<f32>) -> Located {
    let n = cells();
    let rest = p / params.spacing_m;
    let g = clamp(floor(rest), vec3<f32>(0.0), vec3<f32>(n - vec3<u32>(1u)));
    var c = vec3<u32>(g);
    var xi = vec3<f32>(0.5);
    for (var it = 0u; it < WALK_MAX; it++) {
        // Newton starts where the point would be in the cell at rest.
        let r = inverse_trilinear(c, p, rest - vec3<f32>(c));
        if (r.w == 0.0) {
            return Located(c, xi, false, false);
        }
        xi = r.xyz;
        var next = c;
        var moved = false;
        for (var a = 0u; a < 3u; a++) {
            if (xi[a] < -INSIDE_EPS && next[a] > 0u) {
                next[a] -= 1u;
                moved = true;
            } else if (xi[a] > 1.0 + INSIDE_EPS && next[a] + 1u < n[a]) {
                next[a] += 1u;
                moved = true;
            }
        }
        let lo = xi >= vec3<f32>(-INSIDE_EPS);
        let hi = xi <= vec3<f32>(1.0 + INSIDE_EPS);
        if (all(lo) && all(hi)) {
            return Located(c, clamp(xi, vec3<f32>(0.0), vec3<f32>(1.0)), true, true);
        }
        if (!moved) {
            return Located(c, xi, false, true);
        }
        c = next;
    }
    return Located(c, xi, false, false);
}

// Tangent dX/dxi_axis of cell c at local coordinates xi (m), from the corners relative to
// corner 0 (CellMap::tangent in src/cpu/kernels/contact_common.rs).
fn tangent(c: vec3<u32>, xi: vec3<f32>, axis: u32) -> vec3<f32> {
    let x0 = node_pos(corner_of(c, 0u));
    var t = vec3<f32>(0.0);
    for (var k = 1u; k < 8u; k++) {
        let b = vec3<f32>(f32(k & 1u), f32((k >> 1u) & 1u), f32((k >> 2u) & 1u));
        var g = mix(vec3<f32>(1.0) - xi, xi, b);
        g[axis] = 2.0 * b[axis] - 1.0;
        t += (g.x * g.y * g.z) * (node_pos(corner_of(c, k)) - x0);
    }
    return t;
}

// Share of a voxel of edge `voxel` (m) at a located point (occupancy in
// src/cpu/kernels/contact_common.rs): 1 inside, 0.5 + d / voxel within half a voxel of the
// surface, d the local coordinate across the face times the deformed cell's tangent length.
fn occupancy(at: Located, voxel: f32) -> f32 {
    if (!at.surface) {
        return 0.0;
    }
    let n = cells();
    let half = 0.5 * voxel;
    var d = 3.0e38;
    for (var a = 0u; a < 3u; a++) {
        let low = at.cell[a] == 0u;
        let high = at.cell[a] + 1u == n[a];
        if (!(low || high)) {
            continue;
        }
        var s = select(1.0 - at.xi[a], at.xi[a], low);
        if (low && high) {
            s = min(s, 1.0 - at.xi[a]);
        }
        let t = tangent(at.cell, at.xi, a);
        let t2 = dot(t, t);
        if (s > 0.0 && s * s * t2 >= half * half) {
            continue;
        }
        d = min(d, s * sqrt(t2));
    }
    return clamp(0.5 + d / voxel, 0.0, 1.0);
}

fn velocity_at(at: Located) -> vec3<f32> {
    var w = trilinear_weights(clamp(at.xi, vec3<f32>(0.0), vec3<f32>(1.0)));
    var v = vec3<f32>(0.0);
    for (var k = 0u; k < 8u; k++) {
        v += w[k] * vel[corner_of(at.cell, k)].xyz;
    }
    return v;
}

// (normal axis, first in-face axis, second in-face axis) of side s; sign by side_sign.
fn side_axes(s: u32) -> vec3<u32> {
    let a = s / 2u;
    return vec3<u32>(a, (a + 1u) % 3u, (a + 2u) % 3u);
}

fn side_sign(s: u32) -> f32 {
    return select(-1.0, 1.0, s % 2u == 1u);
}

fn side_faces(s: u32) -> vec2<u32> {
    let ax = side_axes(s);
    let n = cells();
    return vec2<u32>(n[ax.y], n[ax.z]);
}

fn face_id(s: u32, i: u32, j: u32) -> u32 {
    var base = 0u;
    for (var k = 0u; k < s; k++) {
        let f = side_faces(k);
        base += f.x * f.y;
    }
    return base + i + side_faces(s).x * j;
}

// (side, i, j) of a face id.
fn face_of_id(id_in: u32) -> vec3<u32> {
    var id = id_in;
    for (var s = 0u; s < 6u; s++) {
        let f = side_faces(s);
        if (id < f.x * f.y) {
            return vec3<u32>(s, id % f.x, id / f.x);
        }
        id -= f.x * f.y;
    }
    return vec3<u32>(5u, 0u, 0u);
}

fn face_corner(s: u32, i: u32, j: u32, k: u32) -> u32 {
    let ax = side_axes(s);
    var g = vec3<u32>(0u);
    if (s % 2u == 1u) {
        g[ax.x] = cells()[ax.x];
    }
    var di = array<u32, 4>(0u, 1u, 1u, 0u);
    var dj = array<u32, 4>(0u, 0u, 1u, 1u);
    g[ax.y] = i + di[k];
    g[ax.z] = j + dj[k];
    return node_of(g);
}

fn bilinear_weights(u: f32, v: f32) -> vec4<f32> {
    return vec4<f32>((1.0 - u) * (1.0 - v), u * (1.0 - v), u * v, (1.0 - u) * v);
}

struct Patch {
    p: vec3<f32>,
    du: vec3<f32>,
    dv: vec3<f32>,
}

fn bilinear_patch(x: array<vec3<f32>, 4>, u: f32, v: f32) -> Patch {
    let w = bilinear_weights(u, v);
    let p = w.x * x[0] + w.y * x[1] + w.z * x[2] + w.w * x[3];
    let du = (1.0 - v) * (x[1] - x[0]) + v * (x[2] - x[3]);
    let dv = (1.0 - u) * (x[3] - x[0]) + u * (x[2] - x[1]);
    return Patch(p, du, dv);
}

fn project_bilinear(x: array<vec3<f32>, 4>, p: vec3<f32>) -> vec2<f32> {
    var uv = vec2<f32>(0.5);
    for (var it = 0u; it < PROJECT_ITERS; it++) {
        let q = bilinear_patch(x, uv.x, uv.y);
        let r = p - q.p;
        let a = dot(q.du, q.du);
        let b = dot(q.du, q.dv);
        let c = dot(q.dv, q.dv);
        let det = a * c - b * b;
        if (det <= 1e-12 * a * c) {
            break;
        }
        let g0 = dot(q.du, r);
        let g1 = dot(q.dv, r);
        let s = vec2<f32>(c * g0 - b * g1, a * g1 - b * g0) / det;
        uv = clamp(uv + s, vec2<f32>(-1.0), vec2<f32>(2.0));
        if (max(abs(s.x), abs(s.y)) < 1e-6) {
            break;
        }
    }
    return uv;
}

fn face_points(s: u32, i: u32, j: u32) -> array<vec3<f32>, 4> {
    var x: array<vec3<f32>, 4>;
    for (var k = 0u; k < 4u; k++) {
        x[k] = node_pos(face_corner(s, i, j, k));
    }
    return x;
}

// Outward unit normal of a patch at (u, v) on a side with outward sign `sign`.
fn patch_normal(x: array<vec3<f32>, 4>, u: f32, v: f32, sign: f32) -> vec3<f32> {
    let q = bilinear_patch(x, u, v);
    let n = cross(q.du, q.dv);
    let len = length(n);
    if (len > 0.0) {
        return n * (sign / len);
    }
    return vec3<f32>(0.0);
}

// Segment parameter in [0, 1] where p0 -> p1 crosses triangle (a, b, c), or -1.
fn segment_triangle(p0: vec3<f32>, p1: vec3<f32>, a: vec3<f32>, b: vec3<f32>, c: vec3<f32>) -> f32 {
    let d = p1 - p0;
    let e1 = b - a;
    let e2 = c - a;
    let pv = cross(d, e2);
    let det = dot(e1, pv);
    if (abs(det) <= 1e-30) {
        return -1.0;
    }
    let inv = 1.0 / det;
    let tv = p0 - a;
    let u = dot(tv, pv) * inv;
    if (u < 0.0 || u > 1.0) {
        return -1.0;
    }
    let qv = cross(tv, e1);
    let v = dot(d, qv) * inv;
    if (v < 0.0 || u + v > 1.0) {
        return -1.0;
    }
    let t = dot(e2, qv) * inv;
    if (t < 0.0 || t > 1.0) {
        return -1.0;
    }
    return t;
}

fn read_u64_f32(at: u32) -> f32 {
    return f32(atomicLoad(&cacc[at + 1u])) * 4294967296.0 + f32(atomicLoad(&cacc[at]));
}

// Force on node i from the distance and volume tools (N), in tool order; a volume tool's
// weight sums are cleared when `clear` is set (the node kernel, after use).
fn contact_tools_force(i: u32, clear: bool) -> vec3<f32> {
    var f = vec3<f32>(0.0);
    for (var j = 0u; j < params.contact_tools; j++) {
        let t = ctools[j];
        if (t.info.x == CONTACT_VOLUME) {
            let at = t.dims.w + 2u * i;
            let lo = atomicLoad(&cacc[at]);
            let hi = atomicLoad(&cacc[at + 1u]);
            if ((lo | hi) != 0u) {
                let w = (f32(hi) * 4294967296.0 + f32(lo)) / WEIGHT_ONE;
                f += w * cout[COUT_STRIDE * j + 2u].xyz;
                if (clear) {
                    atomicStore(&cacc[at], 0u);
                    atomicStore(&cacc[at + 1u], 0u);
                }
            }
        } else if (cout[COUT_STRIDE * j + 1u].w > 0.0) {
            let h = tool_header(j);
            let w = cout[COUT_STRIDE * j + 4u];
            for (var k = 0u; k < 4u; k++) {
                if (atomicLoad(&cacc[h + 1u + k]) == i) {
                    f += w[k] * cout[COUT_STRIDE * j].xyz;
                }
            }
        }
    }
    return f;
}

// The distance and volume tools' normal penalties linearised on node i for the implicit
// system (the twin of ToolTerm in src/cpu/kernels/contact_force.rs): each tool's stiffness
// k and damping c along its force's direction d, shared out as its force is (a volume
// tool's voxel weights over its voxel count, a distance tool's bilinear weights). `f` is
// the force's predicted change over the step for the node's velocity v (N), `m` the
// node's block h (h k + c) d d^T of the system (kg).
struct ToolLinear {
    f: vec3<f32>,
    m: mat3x3<f32>,
}

fn contact_tools_linear(i: u32, v: vec3<f32>) -> ToolLinear {
    var out = ToolLinear(vec3<f32>(0.0), mat3x3<f32>(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0)));
    let h = params.h_s;
    for (var j = 0u; j < params.contact_tools; j++) {
        let o = COUT_STRIDE * j;
        let d = cout[o + 10u];
        if (d.w <= 0.0) {
            continue;
        }
        var s = 0.0;
        if (ctools[j].info.x == CONTACT_VOLUME) {
            let at = ctools[j].dims.w + 2u * i;
            let lo = atomicLoad(&cacc[at]);
            let hi = atomicLoad(&cacc[at + 1u]);
            if ((lo | hi) != 0u) {
                s = (f32(hi) * 4294967296.0 + f32(lo)) / WEIGHT_ONE / cout[o + 2u].w;
            }
        } else {
            let hd = tool_header(j);
            let w = cout[o + 4u];
            for (var k = 0u; k < 4u; k++) {
                if (atomicLoad(&cacc[hd + 1u + k]) == i) {
                    s += w[k];
                }
            }
        }
        if (s == 0.0) {
            continue;
        }
        let kc = cout[o + 11u];
        let dir = d.xyz;
        out.f += (h * s * kc.x * (kc.z - dot(v, dir))) * dir;
        let w = h * s * (h * kc.x + kc.y);
        out.m += mat3x3<f32>(w * dir.x * dir, w * dir.y * dir, w * dir.z * dir);
    }
    return out;
}

// Clears node i's volume-tool weight sums (after the implicit step, which reads them in
// its right-hand side and every product).
fn clear_tool_weights(i: u32) {
    for (var j = 0u; j < params.contact_tools; j++) {
        let t = ctools[j];
        if (t.info.x == CONTACT_VOLUME) {
            let at = t.dims.w + 2u * i;
            atomicStore(&cacc[at], 0u);
            atomicStore(&cacc[at + 1u], 0u);
        }
    }
}

// An f32 as a u32 in the same order (a larger float, a larger u32), so that atomicMax
// takes the largest float (ordered_bits in src/cpu/kernels/contact_common.rs).
fn ordered_bits(x: f32) -> u32 {
    let b = bitcast<u32>(x);
    return select(b | 0x80000000u, ~b, (b & 0x80000000u) != 0u);
}

fn from_ordered(o: u32) -> f32 {
    return bitcast<f32>(select(~o, o & 0x7fffffffu, (o & 0x80000000u) != 0u));
}

// With volume tools: node position p (m) grows the box of node positions that the next
// step's voxel pass skips voxels by (an atomic only where it grows the box).
fn note_bounds(p: vec3<f32>) {
    if (params.any_volume_tool != 0u) {
        for (var a = 0u; a < 3u; a++) {
            let hi = ordered_bits(p[a]);
            if (hi > atomicLoad(&cacc[a])) {
                atomicMax(&cacc[a], hi);
            }
            let lo = ordered_bits(-p[a]);
            if (lo > atomicLoad(&cacc[3u + a])) {
                atomicMax(&cacc[3u + a], lo);
            }
        }
    }
}

// The box holding every node after the last step (m): minimum corner.
fn object_lo() -> vec3<f32> {
    return -vec3<f32>(from_ordered(atomicLoad(&cacc[3])), from_ordered(atomicLoad(&cacc[4])),
        from_ordered(atomicLoad(&cacc[5])));
}

// Maximum corner, m.
fn object_hi() -> vec3<f32> {
    return vec3<f32>(from_ordered(atomicLoad(&cacc[0])), from_ordered(atomicLoad(&cacc[1])),
        from_ordered(atomicLoad(&cacc[2])));
}
