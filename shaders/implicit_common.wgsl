// The implicit integrator's bindings and helpers, appended to common.wgsl and
// contact_common.wgsl for the implicit kernels (src/cpu/kernels/implicit_common.rs is the CPU twin).
//
// The unknown is every node's velocity change dv over the step. The system
// (M + h C + h^2 K_g + h B) dv = h F* is solved by Jacobi-preconditioned conjugate
// gradients, matrix-free, with every dot product reduced per workgroup and then by one
// workgroup in a fixed order (deterministic). The solve's scalars stay on the GPU; once it
// has converged (or met a non-positive curvature) the remaining iterations are not run:
// where the adapter has indirect execution each iteration's kernels are dispatched
// indirectly with workgroup counts the previous iteration's cg_gate wrote (zero once the
// solve has finished; cg_open writes the first iteration's), elsewhere every iteration is
// dispatched and its kernels exit at once. Either way a step needs no readback.

// Sections (vec4 each): per link slot JAC (unit direction a -> b in xyz, geometric
// stiffness max(T, 0) / len in w, N/m); then per node X (dv, m/s), R (residual, kg*m/s;
// the right-hand side h F* before cg_start), P (the even iterations' search direction,
// m/s; the start's guess for its product before them), AP (A P, kg*m/s), DI (inverse
// diagonal in xyz, 1/kg; zero on constrained nodes), XP (the previous step's dv, m/s: the
// start extrapolates the last two), Z (D^-1 R, m/s; zero on constrained nodes) and Q (the
// odd iterations' search direction, m/s). An iteration forms its search direction from Z
// and the last one (cg_search) into the section of its parity, so that the last one stays
// readable by the neighbours that form the new one at the same time.
@group(2) @binding(0) var<storage, read_write> cg_vec: array<vec4<f32>>;
// [0]: rz, alpha, beta, goal (tolerance^2 times the reference residual^2); [1]: rr, done
// (1 or 0), iterations this step and over all steps; [2]: the gated solve's iterations launched this step and
// over all steps, and the node kernels' workgroups in x and y (written by the host); from
// [3]: one partial sum per node workgroup.
@group(2) @binding(1) var<storage, read_write> cg_scal: array<vec4<f32>>;

fn sec_x() -> u32 {
    return params.node_count * params.slots_per_node;
}
fn sec_r() -> u32 {
    return sec_x() + params.node_count;
}
fn sec_p() -> u32 {
    return sec_x() + 2u * params.node_count;
}
fn sec_ap() -> u32 {
    return sec_x() + 3u * params.node_count;
}
fn sec_di() -> u32 {
    return sec_x() + 4u * params.node_count;
}
fn sec_xp() -> u32 {
    return sec_x() + 5u * params.node_count;
}
fn sec_z() -> u32 {
    return sec_x() + 6u * params.node_count;
}
fn sec_q() -> u32 {
    return sec_x() + 7u * params.node_count;
}

// The section holding iteration k's search direction (k from cg_scal[1].z).
fn sec_search(k: u32) -> u32 {
    return select(sec_p(), sec_q(), (k & 1u) == 1u);
}

// A vector for the system's product: cg_vec[base + n], or with base SEARCH the current
// iteration's search direction formed at n (search_at).
const SEARCH: u32 = 0xfffffffeu;
// The last search direction's section (NONE at the first iteration) and beta, set by
// cg_search for search_at.
const NONE: u32 = 0xffffffffu;
var<private> search_last: u32;
var<private> search_beta: f32;

// The current iteration's search direction at node n: Z + beta P_last, or Z at the first
// iteration (zero on constrained nodes, where Z and every earlier direction are zero).
fn search_at(n: u32) -> vec3<f32> {
    let z = cg_vec[sec_z() + n].xyz;
    if (search_last == NONE) {
        return z;
    }
    return z + search_beta * cg_vec[search_last + n].xyz;
}

fn vec_at(base: u32, n: u32) -> vec3<f32> {
    if (base == SEARCH) {
        return search_at(n);
    }
    return cg_vec[base + n].xyz;
}

var<workgroup> cg_red: array<vec4<f32>, 64>;
var<workgroup> cg_flag: f32;

// Whether the solve has finished, as a value uniform over the workgroup (so that kernels
// with barriers may return on it). The first barrier lets a fused kernel call it again:
// every thread has read the last value before thread 0 writes the next.
fn cg_finished(lid: u32) -> bool {
    workgroupBarrier();
    if (lid == 0u) {
        cg_flag = cg_scal[1].y;
    }
    return workgroupUniformLoad(&cg_flag) != 0.0;
}

// Sum of `v` over the workgroup in a fixed (tree) order; valid in thread 0. The first
// barrier lets a fused kernel call it again (the last sum has been read).
fn wg_sum(lid: u32, v: vec4<f32>) -> vec4<f32> {
    workgroupBarrier();
    cg_red[lid] = v;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s = s / 2u) {
        if (lid < s) {
            cg_red[lid] = cg_red[lid] + cg_red[lid + s];
        }
        workgroupBarrier();
    }
    return cg_red[0];
}

// Sum of the per-workgroup partials, by the single workgroup of a scalar kernel; valid in
// thread 0.
fn partials_sum(lid: u32) -> vec4<f32> {
    var acc = vec4<f32>(0.0);
    for (var e = lid; e < params.node_groups; e += WG) {
        acc += cg_scal[3u + e];
    }
    return wg_sum(lid, acc);
}

// Writes a node workgroup's partial sum.
fn write_partial(lid: u32, wid: vec3<u32>, nwg: vec3<u32>, v: vec4<f32>) {
    let s = wg_sum(lid, v);
    if (lid == 0u) {
        cg_scal[3u + wid.y * nwg.x + wid.x] = s;
    }
}

// One link's block of the system applied to `delta` = (this end's value - the other's):
// h c w (d.delta) d + h^2 kg (delta - (d.delta) d), w the link's cell weight (kg is
// already weighted).
fn link_apply(jac: vec4<f32>, delta: vec3<f32>, w: f32) -> vec3<f32> {
    let hc = params.h_damping_kg * w;
    let iso = params.h_sq_s2 * jac.w;
    return jac.xyz * ((hc - iso) * dot(jac.xyz, delta)) + delta * iso;
}

struct PlateLinear {
    // The plates' and floor's penalty predicted for the step's end, N.
    f: vec3<f32>,
    // h (lambda h + mu) n n^T summed over the contacts, kg.
    m: mat3x3<f32>,
}

// Plates and floor on surface node i with mask `mask` at `pos` (m) moving at `v` (m/s),
// linearised over the step (plane_penalty_predicted in src/cpu/kernels/implicit_common.rs),
// each times the node's share of its face: a node is in contact when it is now or is
// predicted to be at the step's end. Where the plane has friction and the anchor the
// step's start wrote says the node sticks (w 2), its anchor spring's growth -h k_t v_t and
// the block h (h k_t + c_t) (I - n n^T) too (friction_linear there), k_t and c_t the
// plane's lambda and mu times the node's share.
fn plate_linear(i: u32, mask: u32, pos: vec3<f32>, v: vec3<f32>) -> PlateLinear {
    var out = PlateLinear(vec3<f32>(0.0), mat3x3<f32>(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0)));
    let h = params.h_s;
    let base = si.kin_base;
    let np = params.plate_count;
    for (var t = 0u; t <= np; t++) {
        var n: vec3<f32>;
        var point: vec3<f32>;
        var next: vec3<f32>;
        var lambda: f32;
        var mu: f32;
        var coef: f32;
        if (t < np) {
            let p = params.plates[t];
            n = p.normal_lambda.xyz;
            let w = share(mask, p.share_bits);
            lambda = p.normal_lambda.w * w;
            mu = p.mu * w;
            coef = p.friction;
            point = kin[base + 2u * t].xyz;
            next = kin[base + params.plates_end_kin_base + t].xyz;
        } else {
            if (params.floor_on == 0u) {
                break;
            }
            n = params.floor_normal;
            let w = share(mask, params.floor_share_bits);
            lambda = params.floor_lambda_n_m * w;
            mu = params.floor_mu_n_s_m * w;
            coef = params.floor_friction;
            point = params.floor_point_m;
            next = point;
        }
        let nn = mat3x3<f32>(n * n.x, n * n.y, n * n.z);
        let now = dot(point - pos, n);
        let closing = dot(next - point, n) / h - dot(v, n);
        let depth = now + h * closing;
        if (now > 0.0 || depth > 0.0) {
            out.f += n * (lambda * depth + mu * closing);
            out.m += nn * (h * (lambda * h + mu));
        }
        if (coef >= 0.0 && anchor[i * params.anchor_planes + t].w == 2.0) {
            let rel = v - (next - point) / h;
            out.f += -h * lambda * (rel - dot(rel, n) * n);
            let eye = mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0));
            out.m += (eye - nn) * (h * (h * lambda + mu));
        }
    }
    return out;
}

// sum_m dV/dx_m . v_m over the corners of cell c (index ci), the velocities read from
// `vel` when base is NONE, else from vec_at(base, node) (m^3/s).
fn cell_rate(ci: u32, c: vec3<u32>, base: u32) -> f32 {
    var s = 0.0;
    for (var m = 0u; m < 8u; m++) {
        let n = corner_of(c, m);
        var v: vec3<f32>;
        if (base == NONE) {
            v = vel[n].xyz;
        } else {
            v = vec_at(base, n);
        }
        s += dot(cell_corner[ci * 8u + m].xyz, v);
    }
    return s;
}

// The volume term's part of the system at the node at grid point g for the vector at
// cg_vec[base + ..]: h (bulk_viscosity + h bulk) / V0 (dV/dx . v) dV/dx_k over its cells.
fn cell_apply(g: vec3<u32>, base: u32) -> vec3<f32> {
    var out = vec3<f32>(0.0);
    for (var k = 0u; k < 8u; k++) {
        let c = cell_of_corner(g, k);
        if (c.w != 0xffffffffu) {
            out += cell_corner[c.w * 8u + k].xyz * (params.volume_coeff_kg_m4 * cell_rate(c.w, c.xyz, base));
        }
    }
    return out;
}

// Indirect dispatch arguments of one iteration: the node kernels' workgroups (x, y, 1),
// then the scalar kernels' (1, 1, 1); all zero when `live` is false.
fn cg_args(live: bool) -> array<u32, 6> {
    if (!live) {
        return array<u32, 6>(0u, 0u, 0u, 0u, 0u, 0u);
    }
    return array<u32, 6>(u32(cg_scal[2].z), u32(cg_scal[2].w), 1u, 1u, 1u, 1u);
}
