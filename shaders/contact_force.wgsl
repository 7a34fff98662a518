// Kernel (distance and volume tools): one thread per contact tool. A volume tool turns its
// voxel sums into the overlap volume, centroid, force direction and force (finalize in
// src/cpu/kernels/contact_force.rs) and clears the sums; a distance tool runs its proxy (distance_update in
// src/cpu/kernels/contact_force.rs). Results go to `cout` for the node and sample kernels.
// A tool with friction holds its contact point to a material point (tool_friction).

fn store_none(j: u32) {
    let o = COUT_STRIDE * j;
    cout[o] = vec4<f32>(0.0);
    cout[o + 1u] = vec4<f32>(0.0);
    cout[o + 2u] = vec4<f32>(0.0);
    cout[o + 6u] = vec4<f32>(0.0);
    cout[o + 8u] = vec4<f32>(0.0);
    cout[o + COUT_TORQUE] = vec4<f32>(0.0);
    cout[o + 10u] = vec4<f32>(0.0);
    cout[o + 11u] = vec4<f32>(0.0);
}

// A local map dX/dr with a determinant at or below this is singular (a collapsed cell).
const SINGULAR_MAP: f32 = 1e-9;

struct MaterialPoint {
    // Position (m) and velocity (m/s).
    p: vec3<f32>,
    v: vec3<f32>,
    // The columns of dX/dr (dimensionless).
    j0: vec3<f32>,
    j1: vec3<f32>,
    j2: vec3<f32>,
}

// The material point at rest coordinates r (m, clamped to the rest box), trilinear in its
// cell (material_point in src/cpu/kernels/contact_force.rs).
fn material_point(r: vec3<f32>) -> MaterialPoint {
    let n = cells();
    let g = clamp(r / params.spacing_m, vec3<f32>(0.0), vec3<f32>(n));
    let c = min(vec3<u32>(floor(g)), n - vec3<u32>(1u));
    let xi = g - vec3<f32>(c);
    let w = trilinear_weights(xi);
    var m = MaterialPoint(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0),
                          vec3<f32>(0.0));
    for (var k = 0u; k < 8u; k++) {
        let node = corner_of(c, k);
        let x = node_pos(node);
        m.p += w[k] * x;
        m.v += w[k] * vel[node].xyz;
        let b = vec3<f32>(f32(k & 1u), f32((k >> 1u) & 1u), f32((k >> 2u) & 1u));
        let f = mix(vec3<f32>(1.0) - xi, xi, b);
        let s = 2.0 * b - vec3<f32>(1.0);
        m.j0 += (s.x * f.y * f.z) * x;
        m.j1 += (f.x * s.y * f.z) * x;
        m.j2 += (f.x * f.y * s.z) * x;
    }
    let h = params.spacing_m;
    m.j0 /= h.x;
    m.j1 /= h.y;
    m.j2 /= h.z;
    return m;
}

// Friction of contact tool j (tool_friction in src/cpu/kernels/contact_force.rs): where
// contact begins, the tool's point at_tool (m) is held to the material point at_rest (rest
// coordinates, m); with `follow` (a distance tool's proxy point on the face) at_tool is the
// tool's point at every call, else it is kept in the tool's frame from the first; the tangential spring k_t (N/m) and damper c_t (N*s/m) between them,
// inside the Coulomb cone coef times the normal force fn_mag (N) along `normal` (unit, on
// the object); beyond it the material point moves so that the spring alone gives the cone's
// force. Returns the friction on the object (N) and keeps the anchor in `cout`.
fn tool_friction(j: u32, coef: f32, at_tool: vec3<f32>, follow: bool, at_rest: vec3<f32>,
                 normal: vec3<f32>, fn_mag: f32, k_t: f32, c_t: f32) -> vec3<f32> {
    let o = COUT_STRIDE * j;
    let pos = tool_kin(j, 0u).xyz;
    let q = tool_kin(j, 2u);
    var held = cout[o + 6u];
    var local = cout[o + 7u].xyz;
    if (held.w == 0.0) {
        held = vec4<f32>(at_rest, 1.0);
        local = quat_rotate(vec4<f32>(-q.xyz, q.w), at_tool - pos);
    }
    let m = material_point(held.xyz);
    var point = pos + quat_rotate(q, local);
    if (follow) {
        point = at_tool;
    }
    let d = point - m.p;
    let rel = d - dot(d, normal) * normal;
    let dv = tool_kin(j, 1u).xyz - m.v;
    let vt = dv - dot(dv, normal) * normal;
    // On the tool.
    var f = -k_t * rel - c_t * vt;
    // No normal force, no friction (as the CPU, which has "stick" as an infinite coef).
    var limit = 0.0;
    if (fn_mag > 0.0) {
        limit = coef * fn_mag;
    }
    let mag = length(f);
    if (mag > limit) {
        f = f * (limit / mag);
        var shift = rel;
        if (k_t > 0.0) {
            shift = rel + f / k_t;
        }
        // The inverse of the local map by its adjugate; the rest spacing where singular.
        let a0 = cross(m.j1, m.j2);
        let det = dot(m.j0, a0);
        var dr = shift;
        if (abs(det) > SINGULAR_MAP) {
            dr = vec3<f32>(dot(a0, shift), dot(cross(m.j2, m.j0), shift),
                           dot(cross(m.j0, m.j1), shift)) / det;
        }
        let size = vec3<f32>(cells()) * params.spacing_m;
        held = vec4<f32>(clamp(held.xyz + dr, vec3<f32>(0.0), size), 1.0);
    }
    cout[o + 6u] = held;
    cout[o + 7u] = vec4<f32>(local, k_t);
    cout[o + 8u] = vec4<f32>(-f, fn_mag);
    return -f;
}

fn friction_coef(j: u32) -> f32 {
    return bitcast<f32>(ctools[j].info.w);
}

fn nearest_side_inward(p: vec3<f32>) -> vec3<f32> {
    let size = vec3<f32>(cells()) * params.spacing_m;
    var best = 3.0e38;
    var n = vec3<f32>(1.0, 0.0, 0.0);
    for (var s = 0u; s < 6u; s++) {
        let a = s / 2u;
        var d = p[a];
        if (s % 2u == 1u) {
            d = size[a] - p[a];
        }
        if (d < best) {
            best = d;
            n = vec3<f32>(0.0);
            n[a] = -side_sign(s);
        }
    }
    return n;
}

// Contact tool j's speed along `dir` over the coming step (m/s) for the implicit system;
// 0 for the symplectic integrator, which does not read it.
fn next_speed(j: u32, dir: vec3<f32>) -> f32 {
    if (params.implicit_on == 0u) {
        return 0.0;
    }
    return dot(tool_next_velocity(j), dir);
}

// The overlap's footprint dV / d depth (m^2): the larger of the boundary's vector area
// inside the object and the voxels on the occupancy ramp, times a voxel's face.
fn footprint_m2(boundary: f32, partial: f32, voxel: f32) -> f32 {
    return max(boundary, partial) * voxel * voxel;
}

fn finalize_volume(j: u32) {
    let t = ctools[j];
    let h = tool_header(j);
    let o = COUT_STRIDE * j;
    let count = read_u64_f32(h);
    if (count == 0.0) {
        store_none(j);
        return;
    }
    let n = count / OCC_ONE;
    let volume = n * t.coeffs.w;
    let b = vec3<f32>(read_u64_f32(h + 2u) - read_u64_f32(h + 4u),
                      read_u64_f32(h + 6u) - read_u64_f32(h + 8u),
                      read_u64_f32(h + 10u) - read_u64_f32(h + 12u)) / OCC_ONE;
    let mean_idx = vec3<f32>(read_u64_f32(h + 14u), read_u64_f32(h + 16u), read_u64_f32(h + 18u))
        / count;
    let local = (mean_idx + vec3<f32>(0.5) - 0.5 * vec3<f32>(t.dims.xyz)) * t.coeffs.z;
    let q = tool_kin(j, 2u);
    let centroid = tool_kin(j, 0u).xyz + quat_rotate(q, local);
    var dir: vec3<f32>;
    if (dot(b, b) > 1e-12) {
        dir = normalize(quat_rotate(q, b));
    } else if (cout[o + 3u].w > 0.0) {
        dir = cout[o + 3u].xyz;
    } else {
        dir = nearest_side_inward(centroid);
    }
    cout[o + 3u] = vec4<f32>(dir, 1.0);
    let at = locate(centroid);
    let v_obj = velocity_at(at);
    let closing = dot(tool_kin(j, 1u).xyz - v_obj, dir);
    let mag = max(t.coeffs.x * volume + t.coeffs.y * closing, 0.0);
    var force = mag * dir;
    let coef = friction_coef(j);
    if (coef >= 0.0) {
        // The tangential spring: lambda times the contact's projected area (the boundary
        // normals' vector area), kept while that vanishes.
        var k_t = cout[o + 7u].w;
        if (dot(b, b) > 1e-12) {
            k_t = t.coeffs.x * length(b) * t.coeffs.z * t.coeffs.z;
        }
        let rest = (vec3<f32>(at.cell) + clamp(at.xi, vec3<f32>(0.0), vec3<f32>(1.0)))
            * params.spacing_m;
        force += tool_friction(j, coef, centroid, false, rest, dir, mag, k_t, t.coeffs.y);
    }
    cout[o] = vec4<f32>(force, volume);
    cout[o + 1u] = vec4<f32>(centroid, 1.0);
    cout[o + 2u] = vec4<f32>(force / n, n);
    // dV / d depth: the footprint (footprint_m2 in src/cpu/kernels/contact_force.rs).
    let area = footprint_m2(length(b), f32(atomicLoad(&cacc[h + 20u])), t.coeffs.z);
    cout[o + 10u] = vec4<f32>(dir, 1.0);
    cout[o + 11u] = vec4<f32>(t.coeffs.x * area, t.coeffs.y, next_speed(j, dir), 0.0);
    // The torque on the tool about its centre: every voxel's equal share of -force at its
    // offset, summed (the centroid's offset crossed with the force on the tool).
    cout[o + COUT_TORQUE] = vec4<f32>(cross(quat_rotate(q, local), -force), 0.0);
    for (var k = 0u; k < 21u; k++) {
        atomicStore(&cacc[h + k], 0u);
    }
}

fn lattice_coords(at: Located) -> vec3<f32> {
    return clamp(vec3<f32>(at.cell) + at.xi, vec3<f32>(-1.0), vec3<f32>(cells()) + vec3<f32>(1.0));
}

// The face of side nearest to lattice coordinates g (ties: lowest side).
fn nearest_side_face(g: vec3<f32>) -> u32 {
    let n = vec3<f32>(cells());
    var best = 3.0e38;
    var side = 0u;
    for (var s = 0u; s < 6u; s++) {
        let a = s / 2u;
        var d = g[a];
        if (s % 2u == 1u) {
            d = n[a] - g[a];
        }
        if (d < best) {
            best = d;
            side = s;
        }
    }
    let ax = side_axes(side);
    let c = cells();
    let i = min(u32(max(floor(g[ax.y]), 0.0)), c[ax.y] - 1u);
    let jj = min(u32(max(floor(g[ax.z]), 0.0)), c[ax.z] - 1u);
    return face_id(side, i, jj);
}

fn entry_face(has_prev: bool, p0: vec3<f32>, p: vec3<f32>, here: Located) -> u32 {
    let gp = lattice_coords(here);
    if (has_prev && any(p0 != p)) {
        let g0 = lattice_coords(locate(p0));
        let lo = min(gp, g0) - vec3<f32>(1.0);
        let hi = max(gp, g0) + vec3<f32>(1.0);
        var best_t = 2.0;
        var best_id = 0xffffffffu;
        let c = cells();
        for (var s = 0u; s < 6u; s++) {
            let ax = side_axes(s);
            let sign = side_sign(s);
            var plane = 0.0;
            if (sign > 0.0) {
                plane = f32(c[ax.x]);
            }
            if (plane < lo[ax.x] || plane > hi[ax.x]) {
                continue;
            }
            let cb = i32(floor(gp[ax.y]));
            let cc = i32(floor(gp[ax.z]));
            let i0 = max(max(i32(floor(lo[ax.y])), cb - ENTRY_WINDOW), 0);
            let i1 = min(min(i32(floor(hi[ax.y])), cb + ENTRY_WINDOW), i32(c[ax.y]) - 1);
            let j0 = max(max(i32(floor(lo[ax.z])), cc - ENTRY_WINDOW), 0);
            let j1 = min(min(i32(floor(hi[ax.z])), cc + ENTRY_WINDOW), i32(c[ax.z]) - 1);
            for (var fj = j0; fj <= j1; fj++) {
                for (var fi = i0; fi <= i1; fi++) {
                    let id = face_id(s, u32(fi), u32(fj));
                    let x = face_points(s, u32(fi), u32(fj));
                    let nrm = patch_normal(x, 0.5, 0.5, sign);
                    if (dot(p - p0, nrm) >= 0.0) {
                        continue;
                    }
                    let t1 = segment_triangle(p0, p, x[0], x[1], x[2]);
                    if (t1 >= 0.0 && (t1 < best_t || (t1 == best_t && id < best_id))) {
                        best_t = t1;
                        best_id = id;
                    }
                    let t2 = segment_triangle(p0, p, x[0], x[2], x[3]);
                    if (t2 >= 0.0 && (t2 < best_t || (t2 == best_t && id < best_id))) {
                        best_t = t2;
                        best_id = id;
                    }
                }
            }
        }
        if (best_id != 0xffffffffu) {
            return best_id;
        }
    }
    return nearest_side_face(gp);
}

fn over(t: f32) -> f32 {
    return max(max(-t, t - 1.0), 0.0);
}

fn distance_update(j: u32) {
    let t = ctools[j];
    let h = tool_header(j);
    let o = COUT_STRIDE * j;
    let p = tool_kin(j, 0u).xyz;
    let prev = cout[o + 5u];
    cout[o + 5u] = vec4<f32>(p, 1.0);
    var face1 = atomicLoad(&cacc[h]);
    let here = locate(p);
    if (!here.inside) {
        // Out of the object (through the entry face or any other): no contact.
        atomicStore(&cacc[h], 0u);
        store_none(j);
        return;
    }
    if (face1 == 0u) {
        face1 = entry_face(prev.w > 0.0, prev.xyz, p, here) + 1u;
    }
    var face = face1 - 1u;
    var uv = vec2<f32>(0.5);
    var x: array<vec3<f32>, 4>;
    for (var k = 0u; k <= MAX_HANDOVER; k++) {
        let f = face_of_id(face);
        x = face_points(f.x, f.y, f.z);
        uv = project_bilinear(x, p);
        if (k == MAX_HANDOVER) {
            break;
        }
        let nf = side_faces(f.x);
        let ou = over(uv.x);
        let ov = over(uv.y);
        var try_u = -1;
        var try_v = -1;
        if (ou > 0.0) {
            let ni = i32(f.y) + select(1, -1, uv.x < 0.0);
            if (ni >= 0 && ni < i32(nf.x)) {
                try_u = ni;
            }
        }
        if (ov > 0.0) {
            let nj = i32(f.z) + select(1, -1, uv.y < 0.0);
            if (nj >= 0 && nj < i32(nf.y)) {
                try_v = nj;
            }
        }
        if (try_u >= 0 && (try_v < 0 || ou >= ov)) {
            face = face_id(f.x, u32(try_u), f.z);
        } else if (try_v >= 0) {
            face = face_id(f.x, f.y, u32(try_v));
        } else {
            break;
        }
    }
    let f = face_of_id(face);
    let sign = side_sign(f.x);
    let u = clamp(uv.x, 0.0, 1.0);
    let v = clamp(uv.y, 0.0, 1.0);
    let surface = bilinear_patch(x, u, v).p;
    let nrm = patch_normal(x, u, v, sign);
    let depth = dot(surface - p, nrm);
    if (depth <= 0.0 || all(nrm == vec3<f32>(0.0))) {
        atomicStore(&cacc[h], 0u);
        store_none(j);
        return;
    }
    atomicStore(&cacc[h], face + 1u);
    let w = bilinear_weights(u, v);
    var surf_vel = vec3<f32>(0.0);
    var surf_rest = vec3<f32>(0.0);
    for (var k = 0u; k < 4u; k++) {
        let node = face_corner(f.x, f.y, f.z, k);
        atomicStore(&cacc[h + 1u + k], node);
        surf_vel += w[k] * vel[node].xyz;
        surf_rest += w[k] * rest_position(node);
    }
    let closing = -dot(tool_kin(j, 1u).xyz - surf_vel, nrm);
    let mag = max(t.coeffs.x * depth + t.coeffs.y * closing, 0.0);
    var force = -mag * nrm;
    let coef = friction_coef(j);
    if (coef >= 0.0) {
        force += tool_friction(j, coef, surface, true, surf_rest, -nrm, mag, t.coeffs.x, t.coeffs.y);
    }
    cout[o] = vec4<f32>(force, depth);
    cout[o + 1u] = vec4<f32>(surface, 1.0);
    cout[o + 4u] = w;
    cout[o + 10u] = vec4<f32>(-nrm, 1.0);
    cout[o + 11u] = vec4<f32>(t.coeffs.x, t.coeffs.y, next_speed(j, -nrm), 0.0);
    // A point takes no torque.
    cout[o + COUT_TORQUE] = vec4<f32>(0.0);
}

fn contact_force_kernel(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) {
    let j = lid;
    if (j < params.contact_tools) {
        if (ctools[j].info.x == CONTACT_VOLUME) {
            finalize_volume(j);
        } else {
            distance_update(j);
        }
    }
    // The voxel pass has read the box of node positions; the node kernel of a real step
    // measures it afresh.
    if (lid == 0u && si.commit != 0u) {
        for (var a = 0u; a < 6u; a++) {
            atomicStore(&cacc[a], 0u);
        }
    }
}
