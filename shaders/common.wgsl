// Shared structs, bindings and functions of every rheotouch kernel. Each kernel file is
// appended to this one; the Rust mirrors of these structs live in src/gpu/layout.rs.
//
// Units: SI (m, s, N, kg). Nodes store their displacement from the rest position (f32
// keeps its precision for the small numbers that matter), the rest position being
// `grid index * spacing`. Link slot `s = a * F + o` is node `a`'s link along its forward
// offset `o` (see src/model/lattice.rs).

const WG: u32 = 64u;
const MAX_OFFSETS: u32 = 13u;
const MAX_PLATES: u32 = 16u;
const SURFACE_BIT: u32 = 0x80000000u;
// Bits BOUNDARY_SHIFT + 0, 1, 2 of a node mask: the node lies in a boundary plane of the
// x, y, z axis (src/model/weights.rs).
const BOUNDARY_SHIFT: u32 = 28u;

struct Plate {
    // xyz: unit normal pointing into the object; w: lambda (N/m).
    normal_lambda: vec4<f32>,
    // mu (N*s/m).
    mu: f32,
    // The boundary bits that halve its penalty on a node (its share of the face).
    share_bits: u32,
    // Coulomb's friction coefficient (1e30: "stick"; negative: friction-free).
    friction: f32,
    pad: u32,
}

// The link law's coefficients over one step (LinkCoeffs in src/model/link.rs).
struct LinkCoeffs {
    // Tension per unit of length rate, N*s/m.
    t_rate: f32,
    // Tension per unit of Voigt extension, N/m.
    t_ext: f32,
    // Voigt extension gained per unit of length rate over the step, s.
    x_rate: f32,
    // Fraction of the Voigt extension relaxed over the step, 1 - exp(-a h) (kept apart
    // from 1 so that f32 holds its digits), dimensionless.
    x_loss: f32,
}

// The scene's constants, one uniform buffer; mirrored field by field (the same names) by
// GpuParams in src/gpu/layout.rs, checked by the shader tests.
struct Params {
    // Points per axis.
    points: vec3<u32>,
    // Node count.
    node_count: u32,
    // Lattice spacing per axis, m.
    spacing_m: vec3<f32>,
    // The integrator's step h, s.
    h_s: f32,
    // Gravity, m/s^2 (zero when off).
    gravity_m_s2: vec3<f32>,
    // The floor's friction coefficient (as Plate.friction).
    floor_friction: f32,
    // A point on the floor, m.
    floor_point_m: vec3<f32>,
    // The floor's lambda, N/m.
    floor_lambda_n_m: f32,
    // The floor's unit normal (into the object).
    floor_normal: vec3<f32>,
    // The floor's mu, N*s/m.
    floor_mu_n_s_m: f32,
    // The link law over one step.
    link: LinkCoeffs,
    // Link slots per node F.
    slots_per_node: u32,
    // Plate tools.
    plate_count: u32,
    // Constraints.
    constraint_count: u32,
    // vec4s of the kinematics buffer per step.
    kin_stride: u32,
    // 1 with gravity.
    gravity_on: u32,
    // 1 with a floor.
    floor_on: u32,
    // Sample entries.
    sample_entries: u32,
    // The first health partial in the sample buffer.
    health_base: u32,
    // Distance and volume tools.
    contact_tools: u32,
    // 1 when one of them is a volume tool.
    any_volume_tool: u32,
    // Their first kinematics vec4 in a step (3 per tool: position, velocity, quaternion).
    contact_kin_base: u32,
    // Tool voxels in all.
    tool_voxels: u32,
    // Implicit integrator: 1 when on.
    implicit_on: u32,
    // Implicit integrator: conjugate-gradient iterations per step at most.
    max_iterations: u32,
    // Implicit integrator: node workgroups (one partial sum each).
    node_groups: u32,
    // Implicit integrator: the first kinematics vec4 of the plates' end-of-step
    // positions in a step.
    plates_end_kin_base: u32,
    // Implicit integrator: the tolerance squared (relative residual), dimensionless.
    tolerance_sq: f32,
    // Implicit integrator: h times the links' backward-Euler damping, kg.
    h_damping_kg: f32,
    // Implicit integrator: h^2, s^2.
    h_sq_s2: f32,
    // The boundary bits that halve the floor's penalty on a node.
    floor_share_bits: u32,
    // 1 with the volume term (the cells kernel runs and nodes gather it).
    volume_on: u32,
    // 1 with friction (the anchors are bound).
    friction_on: u32,
    // Planes (plates, then the floor) per node in `anchor`.
    anchor_planes: u32,
    pad0: u32,
    // Volume term: bulk modulus, Pa.
    bulk_pa: f32,
    // Volume term: bulk viscosity, Pa*s.
    bulk_viscosity_pa_s: f32,
    // Volume term: a cell's rest volume V0, m^3.
    cell_rest_volume_m3: f32,
    // Volume term: h (bulk_viscosity + h bulk) / V0, the implicit system's coefficient,
    // kg/m^4.
    volume_coeff_kg_m4: f32,
    // Per forward offset: xyz grid offset, w: node-index difference.
    offsets: array<vec4<i32>, 13>,
    // Per forward offset: xyz rest vector (m), w: rest length L (m).
    offset_rest: array<vec4<f32>, 13>,
    // Per forward offset: x the boundary bits that halve its links (cell weights); yzw 0.
    offset_bits: array<vec4<u32>, 13>,
    plates: array<Plate, 16>,
}

@group(0) @binding(0) var<uniform> params: Params;
// Displacement from rest (m) in xyz; w: inverse mass (1/kg), constant.
@group(0) @binding(1) var<storage, read_write> disp: array<vec4<f32>>;
// Velocity (m/s) in xyz.
@group(0) @binding(2) var<storage, read_write> vel: array<vec4<f32>>;
// Per link slot: force on end a (N) in xyz (end b gets the opposite).
@group(0) @binding(3) var<storage, read_write> link_force: array<vec4<f32>>;
// Per link slot: Voigt extension l_v - L (m).
@group(0) @binding(4) var<storage, read_write> link_ext: array<f32>;
// Per node: x: neighbour mask (bit o: forward slot o is a link; bit F + o: backward
// neighbour along o exists; SURFACE_BIT); y: 0 when free, 1 + constraint index.
@group(0) @binding(5) var<storage, read> node_info: array<vec2<u32>>;
// Volume term, per cell corner k (cell index * 8 + k): xyz dV/dx_k (m^2), w the cell's
// pressure (Pa); a 1-element dummy in a scene without the term.
@group(0) @binding(6) var<storage, read_write> cell_corner: array<vec4<f32>>;
// Friction anchors, per node per plane (node * planes + plane): xyz the node's tangential
// offset from the plane's point where it sticks (m), w 1 in contact; a 1-element dummy in
// a scene without friction.
@group(0) @binding(7) var<storage, read_write> anchor: array<vec4<f32>>;

struct StepInfo {
    // Index of this step's first vec4 in `kin`.
    kin_base: u32,
    // Step counter within the submission.
    step: u32,
    // 1 when the advanced link state is stored (0 only for a sample taken without a step).
    commit: u32,
    // 1 when the stored link state is already the current one (after set_state), so it
    // is not advanced; set by the host for one submission.
    ext_current: u32,
    // The fused kernels (read in the first step's slot): the steps of this submission,
    // and 1 when the first step's links (and cells) have already run (a sampled batch:
    // the samples see them before the nodes move).
    fused_steps: u32,
    fused_links_done: u32,
    pad0: u32,
    pad1: u32,
}

// Per step: per plate its position (m) and velocity (m/s) at the step's start; then per
// constraint its displacement (m) and velocity (m/s) at the step's end; then per distance
// or volume tool its position (m), velocity (m/s) and orientation quaternion (xyzw) at the
// step's start; then (implicit integrator) per plate its position (m) at the step's end,
// and per contact tool its velocity (m/s) over the step.
@group(1) @binding(0) var<storage, read> kin: array<vec4<f32>>;
// One StepInfo per step, bound at a dynamic offset.
@group(1) @binding(1) var<uniform> step_info: StepInfo;
// The step being computed: every function reads this, not `step_info`. Each kernel's
// entry point sets it from `step_info`; the fused kernels set it per step of their loop.
var<private> si: StepInfo;
// Sample entries (node, code): code < plates is that plate's penalty on a surface node,
// otherwise the node's total force (a constrained node's reaction).
@group(1) @binding(2) var<storage, read> entries: array<vec2<u32>>;
// Per entry (then per health workgroup): a contribution to one output slot.
@group(1) @binding(3) var<storage, read_write> contrib: array<vec4<f32>>;

// Thread index over a 2D grid of workgroups (dispatches wider than the per-dimension
// limit wrap into y).
fn linear_id(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) -> u32 {
    return (wid.y * nwg.x + wid.x) * WG + lid;
}

// First kinematics vec4 of constraint `c` (1-based, as node_info.y) in this step: its
// displacement (m) at the step's end, then its velocity (m/s).
fn constraint_kin(c: u32) -> u32 {
    return si.kin_base + 2u * params.plate_count + 2u * (c - 1u);
}

fn rest_position(i: u32) -> vec3<f32> {
    let px = params.points.x;
    let py = params.points.y;
    let g = vec3<u32>(i % px, (i / px) % py, i / (px * py));
    return vec3<f32>(g) * params.spacing_m;
}

// Penalty of a plane on a node (PlanePenalty in src/contact): xyz force on the node (N),
// w depth (m, > 0 only when in contact). Pushes only.
fn plane_penalty(normal: vec3<f32>, point: vec3<f32>, plane_vel: vec3<f32>, pos: vec3<f32>,
                 v: vec3<f32>, lambda: f32, mu: f32) -> vec4<f32> {
    let depth = dot(point - pos, normal);
    if (depth <= 0.0) {
        return vec4<f32>(0.0);
    }
    let closing = dot(plane_vel - v, normal);
    let mag = max(lambda * depth + mu * closing, 0.0);
    return vec4<f32>(normal * mag, depth);
}

// A node's share for the boundary bits `bits` (src/model/weights.rs): 1/2 per bit set in
// both the node's mask and `bits`, as a product of three factors (exact powers of two).
fn share(mask: u32, bits: u32) -> f32 {
    let m = (mask & bits) >> BOUNDARY_SHIFT;
    return (1.0 - 0.5 * f32(m & 1u)) * (1.0 - 0.5 * f32((m >> 1u) & 1u))
        * (1.0 - 0.5 * f32((m >> 2u) & 1u));
}

// One link (link_row in src/cpu): the stored Voigt extension `x` is the previous step's;
// unless `advance` is 0 it is first brought up to date with the length rate of the step
// that just ended (the velocities). `w` is the link's cell weight (it scales K, C1, C2
// alike, so only the tension). Returns xyz the force on end a (N) at the current time, w
// the current Voigt extension (m).
fn link_update(o: u32, ua: vec3<f32>, ub: vec3<f32>, va: vec3<f32>, vb: vec3<f32>, x_prev: f32,
               advance: bool, w: f32) -> vec4<f32> {
    let rest = params.offset_rest[o];
    let d = rest.xyz + (ub - ua);
    let len = length(d);
    var inv_len = 0.0;
    if (len > 1e-6 * rest.w) {
        inv_len = 1.0 / len;
    }
    let ldot = dot(vb - va, d) * inv_len;
    let c = params.link;
    var x = x_prev;
    if (advance) {
        x = x_prev - c.x_loss * x_prev + c.x_rate * ldot;
    }
    let tension = (c.t_rate * ldot + c.t_ext * x) * w;
    return vec4<f32>(d * (tension * inv_len), x);
}

// Sum of the link forces on node i (N): per offset, the forward link's force minus the
// backward one's (node_force in src/cpu, same order).
fn gather_links(i: u32, mask: u32) -> vec3<f32> {
    let nf = params.slots_per_node;
    var f = vec3<f32>(0.0);
    for (var o = 0u; o < nf; o++) {
        var fw = vec3<f32>(0.0);
        var bw = vec3<f32>(0.0);
        if ((mask & (1u << o)) != 0u) {
            fw = link_force[i * nf + o].xyz;
        }
        if ((mask & (1u << (nf + o))) != 0u) {
            let j = u32(i32(i) - params.offsets[o].w);
            bw = link_force[j * nf + o].xyz;
        }
        f += fw - bw;
    }
    return f;
}

// Grid point of node i.
fn grid_of(i: u32) -> vec3<u32> {
    let px = params.points.x;
    let py = params.points.y;
    return vec3<u32>(i % px, (i / px) % py, i / (px * py));
}

// The cell whose corner k is grid point g: xyz its cell coordinates, w its index, or w
// 0xffffffff where there is none (for_cells_of in src/cpu/kernels/common.rs).
fn cell_of_corner(g: vec3<u32>, k: u32) -> vec4<u32> {
    let nc = cells();
    let b = vec3<u32>(k & 1u, (k >> 1u) & 1u, (k >> 2u) & 1u);
    if (any(g < b) || any(g - b >= nc)) {
        return vec4<u32>(0u, 0u, 0u, 0xffffffffu);
    }
    let c = g - b;
    return vec4<u32>(c, c.x + nc.x * (c.y + nc.y * c.z));
}

// The volume term's force on the node at grid point g (N): p dV/dx_k over the cells whose
// corner k it is, in ascending k (cell_gather in src/cpu/kernels/common.rs).
fn cell_gather(g: vec3<u32>) -> vec3<f32> {
    var f = vec3<f32>(0.0);
    for (var k = 0u; k < 8u; k++) {
        let c = cell_of_corner(g, k);
        if (c.w != 0xffffffffu) {
            let e = cell_corner[c.w * 8u + k];
            f += e.w * e.xyz;
        }
    }
    return f;
}

struct Friction {
    // The tangential force on the node (N).
    f: vec3<f32>,
    // The anchor for the next step.
    anchor: vec4<f32>,
}

// Friction of a plane on a node (plane_friction in src/cpu/kernels/common.rs): the
// tangential anchor spring k_t (N/m) and damper c_t (N*s/m) from where the node touched
// down, inside the Coulomb cone `coef` times the normal force fn (N); beyond it the node
// slides at the cone's force and the anchor follows; cleared out of contact.
fn plane_friction(normal: vec3<f32>, point: vec3<f32>, plane_vel: vec3<f32>, pos: vec3<f32>,
                  v: vec3<f32>, depth: f32, fn_mag: f32, k_t: f32, c_t: f32, coef: f32,
                  a_in: vec4<f32>) -> Friction {
    if (depth <= 0.0) {
        return Friction(vec3<f32>(0.0), vec4<f32>(0.0));
    }
    let d = pos - point;
    let rel = d - dot(d, normal) * normal;
    var a = rel;
    if (a_in.w != 0.0) {
        a = a_in.xyz;
    }
    let dv = v - plane_vel;
    let vt = dv - dot(dv, normal) * normal;
    var f = -k_t * (rel - a) - c_t * vt;
    let mag = length(f);
    // No normal force, no friction (as the CPU, which has "stick" as an infinite coef).
    var limit = 0.0;
    if (fn_mag > 0.0) {
        limit = coef * fn_mag;
    }
    // w 2 while sticking (the implicit system's tangential block), 1 while sliding.
    var w = 2.0;
    if (mag > limit) {
        f = f * (limit / mag);
        a = rel;
        if (k_t > 0.0) {
            a = rel + f / k_t;
        }
        w = 1.0;
    }
    return Friction(f, vec4<f32>(a, w));
}

struct Contact {
    // xyz the penalty on the node (N), w its depth (m, > 0 in contact).
    pen: vec4<f32>,
    // The friction on the node (N).
    fric: vec3<f32>,
}

// Plane t's contact on node i (plates in order, then the floor): the penalty times the
// node's share of its face, and its friction; with `store`, the node's anchor for the next
// step is written (the node kernels), else only read (the samples).
fn plane_contact(t: u32, i: u32, mask: u32, pos: vec3<f32>, v: vec3<f32>, store: bool) -> Contact {
    var normal: vec3<f32>;
    var point: vec3<f32>;
    var pvel = vec3<f32>(0.0);
    var lambda: f32;
    var mu: f32;
    var coef: f32;
    var bits: u32;
    if (t < params.plate_count) {
        let p = params.plates[t];
        let base = si.kin_base;
        normal = p.normal_lambda.xyz;
        point = kin[base + 2u * t].xyz;
        pvel = kin[base + 2u * t + 1u].xyz;
        lambda = p.normal_lambda.w;
        mu = p.mu;
        coef = p.friction;
        bits = p.share_bits;
    } else {
        normal = params.floor_normal;
        point = params.floor_point_m;
        lambda = params.floor_lambda_n_m;
        mu = params.floor_mu_n_s_m;
        coef = params.floor_friction;
        bits = params.floor_share_bits;
    }
    let w = share(mask, bits);
    let pen = plane_penalty(normal, point, pvel, pos, v, lambda * w, mu * w);
    if (coef < 0.0) {
        return Contact(pen, vec3<f32>(0.0));
    }
    let k = i * params.anchor_planes + t;
    let fr = plane_friction(normal, point, pvel, pos, v, pen.w, dot(pen.xyz, normal), lambda * w,
                            mu * w, coef, anchor[k]);
    if (store) {
        anchor[k] = fr.anchor;
    }
    return Contact(pen, fr.f);
}

// The fused kernels (fused.wgsl, fused_implicit.wgsl): step j of the batch, from the first
// step's slot (the slots lie `params.kin_stride` kinematics vec4 apart; only the first step
// may find the link state already current).
fn fused_step(j: u32) -> StepInfo {
    var s = step_info;
    s.kin_base = step_info.kin_base + j * params.kin_stride;
    s.step = step_info.step + j;
    s.commit = 1u;
    if (j > 0u) {
        s.ext_current = 0u;
    }
    return s;
}

// Workgroups of WG threads the per-phase kernels over the link slots, the nodes and (with
// the volume term) the cells have: what a fused kernel stands in for.
fn fused_groups() -> vec3<u32> {
    let nodes = params.node_count;
    let nc = cells();
    let cells_on = params.volume_on != 0u;
    let c = select(0u, nc.x * nc.y * nc.z, cells_on);
    return (vec3<u32>(nodes * params.slots_per_node, nodes, c) + vec3<u32>(WG - 1u)) / WG;
}
