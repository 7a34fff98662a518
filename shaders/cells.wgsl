// Kernel: the volume term, one thread per cell (scenes with `bulk` or `bulk_viscosity`
// only). The exact volume of the cell's trilinear hexahedron and its gradient dV/dx_k by
// the 2 x 2 x 2 Gauss rule (exact: the map's determinant is of degree 2 in each reference
// coordinate), the volume rate sum_k dV/dx_k . v_k, and the pressure
// p = bulk (1 - J) - bulk_viscosity dJ/dt, J = V / V0; written per corner as (dV/dx_k, p)
// for the nodes to gather in a fixed order. Mirrors cells in src/cpu/kernels/cells.rs.

const GAUSS_LO: f32 = 0.21132486540518713;
const GAUSS_HI: f32 = 0.78867513459481287;

// The pressure (Pa) of a cell of volume v (m^3) changing at rate (m^3/s).
fn pressure(v: f32, rate: f32) -> f32 {
    let inv = 1.0 / params.cell_rest_volume_m3;
    return params.bulk_pa * (1.0 - v * inv) - params.bulk_viscosity_pa_s * (rate * inv);
}

// Cell c (index ci): its corners relative to corner 0 (so that f32 keeps the small
// differences), the Gauss sums, and the corners' (dV/dx_k, p).
fn cell_geometry(ci: u32, c: vec3<u32>) {
    var x: array<vec3<f32>, 8>;
    let u0 = disp[corner_of(c, 0u)].xyz;
    for (var k = 0u; k < 8u; k++) {
        let b = vec3<f32>(f32(k & 1u), f32((k >> 1u) & 1u), f32((k >> 2u) & 1u));
        x[k] = b * params.spacing_m + (disp[corner_of(c, k)].xyz - u0);
    }
    var vol = 0.0;
    var g: array<vec3<f32>, 8>;
    for (var k = 0u; k < 8u; k++) {
        g[k] = vec3<f32>(0.0);
    }
    for (var q = 0u; q < 8u; q++) {
        let s = vec3<f32>(select(GAUSS_LO, GAUSS_HI, (q & 1u) != 0u),
                          select(GAUSS_LO, GAUSS_HI, ((q >> 1u) & 1u) != 0u),
                          select(GAUSS_LO, GAUSS_HI, ((q >> 2u) & 1u) != 0u));
        var col: array<vec3<f32>, 3>;
        col[0] = vec3<f32>(0.0);
        col[1] = vec3<f32>(0.0);
        col[2] = vec3<f32>(0.0);
        var dn: array<vec3<f32>, 8>;
        for (var k = 0u; k < 8u; k++) {
            let b = vec3<u32>(k & 1u, (k >> 1u) & 1u, (k >> 2u) & 1u);
            // Shape-function factor along each axis at the point, and the sign of its slope.
            let w = select(vec3<f32>(1.0) - s, s, b == vec3<u32>(1u));
            let sg = select(vec3<f32>(-1.0), vec3<f32>(1.0), b == vec3<u32>(1u));
            dn[k] = sg * vec3<f32>(w.y * w.z, w.z * w.x, w.x * w.y);
            col[0] += dn[k].x * x[k];
            col[1] += dn[k].y * x[k];
            col[2] += dn[k].z * x[k];
        }
        let c0 = cross(col[1], col[2]);
        let c1 = cross(col[2], col[0]);
        let c2 = cross(col[0], col[1]);
        vol += 0.125 * dot(col[0], c0);
        for (var k = 0u; k < 8u; k++) {
            g[k] += 0.125 * (c0 * dn[k].x + c1 * dn[k].y + c2 * dn[k].z);
        }
    }
    var rate = 0.0;
    for (var k = 0u; k < 8u; k++) {
        rate += dot(g[k], vel[corner_of(c, k)].xyz);
    }
    let p = pressure(vol, rate);
    for (var k = 0u; k < 8u; k++) {
        cell_corner[ci * 8u + k] = vec4<f32>(g[k], p);
    }
}

fn cells_kernel(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) {
    let ci = linear_id(wid, nwg, lid);
    let nc = cells();
    if (params.volume_on == 0u || ci >= nc.x * nc.y * nc.z) {
        return;
    }
    cell_geometry(ci, vec3<u32>(ci % nc.x, (ci / nc.x) % nc.y, ci / (nc.x * nc.y)));
}
