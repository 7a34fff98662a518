// Kernel (volume tools): one thread per tool voxel, all volume tools together. The voxel's
// centre is moved to the world by its tool's pose and located in the deformed lattice; a
// voxel with a positive occupancy adds it to its tool's count, boundary-normal and index
// sums, and gives its trilinear weights times it (fixed point, summing exactly to its
// occupancy times WEIGHT_ONE) to the eight corners of its cell. Integer atomics only, so the sums do not depend on the thread order.
// Mirrors voxel_overlap in src/cpu/kernels/voxel_overlap.rs.

// Adds x to the 64-bit sum (lo at `at`, hi at `at + 1`): exact, carries counted once.
fn add_u64(at: u32, x: u32) {
    let old = atomicAdd(&cacc[at], x);
    if (old + x < old) {
        atomicAdd(&cacc[at + 1u], 1u);
    }
}

// Whether the tool's world bounding box meets the box holding every node, lo..hi (m).
fn may_touch(j: u32, lo_obj: vec3<f32>, hi_obj: vec3<f32>) -> bool {
    let pos = tool_kin(j, 0u).xyz;
    let q = tool_kin(j, 2u);
    let h = ctools[j].half.xyz;
    let hw = abs(quat_rotate(q, vec3<f32>(h.x, 0.0, 0.0))) + abs(quat_rotate(q, vec3<f32>(0.0, h.y, 0.0)))
        + abs(quat_rotate(q, vec3<f32>(0.0, 0.0, h.z)));
    let lo = pos - hw;
    let hi = pos + hw;
    return all(lo <= hi_obj) && all(hi >= lo_obj);
}

fn voxel_overlap_kernel(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) {
    let e = linear_id(wid, nwg, lid);
    if (e >= params.tool_voxels) {
        return;
    }
    let rec = tool_voxels[e];
    let j = rec.w >> 8u;
    let lo_obj = object_lo();
    let hi_obj = object_hi();
    if (!may_touch(j, lo_obj, hi_obj)) {
        return;
    }
    let t = ctools[j];
    let local = (vec3<f32>(rec.xyz) + vec3<f32>(0.5) - 0.5 * vec3<f32>(t.dims.xyz)) * t.coeffs.z;
    let p = tool_kin(j, 0u).xyz + quat_rotate(tool_kin(j, 2u), local);
    // No cell reaches outside the nodes' box: a centre half a voxel outside it has no
    // occupancy.
    let half = vec3<f32>(0.5 * t.coeffs.z);
    if (any(p <= lo_obj - half) || any(p >= hi_obj + half)) {
        return;
    }
    let at = locate(p);
    let q = u32(round(occupancy(at, t.coeffs.z) * OCC_ONE));
    if (q == 0u) {
        return;
    }
    let h = tool_header(j);
    add_u64(h, q);
    if (q < u32(OCC_ONE)) {
        atomicAdd(&cacc[h + 20u], 1u);
    }
    let b = vec3<i32>(vec3<u32>(rec.w & 3u, (rec.w >> 2u) & 3u, (rec.w >> 4u) & 3u)) - vec3<i32>(1);
    for (var a = 0u; a < 3u; a++) {
        if (b[a] > 0) {
            add_u64(h + 2u + 4u * a, q);
        } else if (b[a] < 0) {
            add_u64(h + 4u + 4u * a, q);
        }
        add_u64(h + 14u + 2u * a, rec[a] * q);
    }
    var w = trilinear_weights(clamp(at.xi, vec3<f32>(0.0), vec3<f32>(1.0)));
    // This voxel's share in weight units: its occupancy times WEIGHT_ONE, split exactly.
    let total = q * u32(WEIGHT_ONE / OCC_ONE);
    var left = total;
    for (var k = 0u; k < 8u; k++) {
        var qk = left;
        if (k < 7u) {
            qk = min(u32(floor(w[k] * f32(total))), left);
        }
        left -= qk;
        if (qk != 0u) {
            add_u64(t.dims.w + 2u * corner_of(at.cell, k), qk);
        }
    }
}
