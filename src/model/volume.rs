//! The volume term (`[material] bulk`, `bulk_viscosity`): per cell of the lattice a
//! pressure `p = bulk (1 - J) - bulk_viscosity dJ/dt`, `J = V / V0` the cell's deformed
//! volume over its rest volume, acting on its eight corners as `f_k = p dV/dx_k` (outward
//! where the cell is compressed: the energy `bulk V0 (J - 1)^2 / 2` and the dissipation
//! `bulk_viscosity V0 (dJ/dt)^2` are what it adds).
//!
//! `V` is the exact volume of the trilinear hexahedron through the corners: the
//! determinant of the trilinear map is of degree 2 in each reference coordinate, so the
//! 2 x 2 x 2 Gauss rule integrates it exactly, and so is its gradient, written without an
//! inverse (it is defined for an inverted cell too): at each Gauss point
//! `d det / d x_k = (x_eta x x_zeta) dN_k/dxi + (x_zeta x x_xi) dN_k/deta + (x_xi x x_eta)
//! dN_k/dzeta`. The kernels (`shaders/cells.wgsl` and its CPU twin) evaluate it per cell;
//! the nodes gather their up to eight cells' corner forces in a fixed order.

/// The volume term of a model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VolumeTerm {
    /// Bulk modulus, Pa.
    pub bulk_pa: f64,
    /// Bulk viscosity, Pa*s.
    pub bulk_viscosity_pa_s: f64,
    /// Rest volume of one cell, m^3.
    pub rest_volume_m3: f64,
}

/// `(1 - 1/sqrt 3) / 2` and `(1 + 1/sqrt 3) / 2`: the 2-point Gauss rule on [0, 1].
pub const GAUSS: [f64; 2] = [0.211_324_865_405_187_1, 0.788_675_134_594_812_9];

/// Corner `k = dx + 2 dy + 4 dz` of a cell as its three bits.
#[inline]
pub fn corner_bits(k: usize) -> [usize; 3] {
    [k & 1, (k >> 1) & 1, (k >> 2) & 1]
}

#[inline]
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The exact volume (m^3) of the trilinear hexahedron with corners `x` (m, corner
/// `k = dx + 2 dy + 4 dz`; any common origin) and its gradient `dV/dx_k` (m^2).
pub fn hex_volume_gradient(x: &[[f64; 3]; 8]) -> (f64, [[f64; 3]; 8]) {
    let mut vol = 0.0;
    let mut grad = [[0.0; 3]; 8];
    for q in 0..8 {
        let [a, b, c] = corner_bits(q);
        let s = [GAUSS[a], GAUSS[b], GAUSS[c]];
        // Shape-function factors along each axis: weight of the 0 and 1 ends.
        let w = |axis: usize, bit: usize| if bit == 1 { s[axis] } else { 1.0 - s[axis] };
        // Jacobian columns x_xi, x_eta, x_zeta.
        let mut col = [[0.0; 3]; 3];
        for (k, xk) in x.iter().enumerate() {
            let kb = corner_bits(k);
            for (axis, c) in col.iter_mut().enumerate() {
                let sign = if kb[axis] == 1 { 1.0 } else { -1.0 };
                let (o1, o2) = ((axis + 1) % 3, (axis + 2) % 3);
                let d = sign * w(o1, kb[o1]) * w(o2, kb[o2]);
                for e in 0..3 {
                    c[e] += d * xk[e];
                }
            }
        }
        let cof = [
            cross(col[1], col[2]),
            cross(col[2], col[0]),
            cross(col[0], col[1]),
        ];
        // Weight 1/8 per point (the reference cube has volume 1).
        vol += 0.125 * (col[0][0] * cof[0][0] + col[0][1] * cof[0][1] + col[0][2] * cof[0][2]);
        for (k, g) in grad.iter_mut().enumerate() {
            let kb = corner_bits(k);
            for (axis, cf) in cof.iter().enumerate() {
                let sign = if kb[axis] == 1 { 1.0 } else { -1.0 };
                let (o1, o2) = ((axis + 1) % 3, (axis + 2) % 3);
                let d = 0.125 * sign * w(o1, kb[o1]) * w(o2, kb[o2]);
                for e in 0..3 {
                    g[e] += d * cf[e];
                }
            }
        }
    }
    (vol, grad)
}

/// The corners of cell `c` of `grid` at displacements `disp` (m), relative to the cell's
/// corner 0 (so that f32 and f64 keep the small differences that matter), m.
pub fn cell_corners_rel(
    grid: &super::Grid,
    c: [u32; 3],
    disp: impl Fn(usize) -> [f64; 3],
) -> [[f64; 3]; 8] {
    let nodes = grid.cell_corners(c);
    let s = grid.spacing_m;
    let s = [s.x, s.y, s.z];
    let u0 = disp(nodes[0]);
    std::array::from_fn(|k| {
        let kb = corner_bits(k);
        let u = disp(nodes[k]);
        std::array::from_fn(|e| kb[e] as f64 * s[e] + (u[e] - u0[e]))
    })
}

/// The deformed volume of every cell of `grid` at displacements `disp` (m), m^3, cells in
/// index order `cx + cells_x (cy + cells_y cz)`.
pub fn cell_volumes_m3(grid: &super::Grid, disp: &[[f64; 3]]) -> Vec<f64> {
    let [nx, ny, nz] = grid.cells;
    let mut out = Vec::with_capacity((nx * ny * nz) as usize);
    for cz in 0..nz {
        for cy in 0..ny {
            for cx in 0..nx {
                let x = cell_corners_rel(grid, [cx, cy, cz], |i| disp[i]);
                out.push(hex_volume_gradient(&x).0);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn box_corners(s: [f64; 3]) -> [[f64; 3]; 8] {
        std::array::from_fn(|k| {
            let b = corner_bits(k);
            std::array::from_fn(|e| b[e] as f64 * s[e])
        })
    }

    #[test]
    fn a_box_has_its_volume_and_face_area_gradients() {
        let s = [0.01, 0.02, 0.03];
        let (v, g) = hex_volume_gradient(&box_corners(s));
        assert!((v - 6e-6).abs() < 1e-20, "{v}");
        // Each corner carries a quarter of each adjacent face's area, outward.
        for (k, gk) in g.iter().enumerate() {
            let b = corner_bits(k);
            for e in 0..3 {
                let area = s[(e + 1) % 3] * s[(e + 2) % 3];
                let want = if b[e] == 1 { area / 4.0 } else { -area / 4.0 };
                assert!((gk[e] - want).abs() < 1e-18, "{k} {e}: {} {want}", gk[e]);
            }
        }
    }

    #[test]
    fn the_gradient_matches_finite_differences_on_a_distorted_cell() {
        let mut x = box_corners([1.0, 1.0, 1.0]);
        let bump = [
            [0.1, -0.05, 0.02],
            [0.0, 0.1, -0.1],
            [-0.07, 0.03, 0.05],
            [0.2, 0.0, 0.1],
            [0.0, -0.1, 0.0],
            [0.05, 0.05, -0.2],
            [-0.1, 0.1, 0.1],
            [0.15, -0.05, 0.3],
        ];
        for k in 0..8 {
            for e in 0..3 {
                x[k][e] += bump[k][e];
            }
        }
        let (_, g) = hex_volume_gradient(&x);
        let eps = 1e-6;
        for k in 0..8 {
            for e in 0..3 {
                let mut p = x;
                let mut m = x;
                p[k][e] += eps;
                m[k][e] -= eps;
                let fd = (hex_volume_gradient(&p).0 - hex_volume_gradient(&m).0) / (2.0 * eps);
                assert!((fd - g[k][e]).abs() < 1e-9, "{k} {e}: {fd} {}", g[k][e]);
            }
        }
    }

    #[test]
    fn the_volume_is_exact_for_a_twisted_cell() {
        // A unit cube whose top face is sheared by (a, b) at corner 7 only: the exact
        // volume of the trilinear solid, by integrating det over the cube with a fine
        // midpoint rule, matches the Gauss value (the integrand is polynomial).
        let mut x = box_corners([1.0, 1.0, 1.0]);
        x[7] = [1.3, 1.2, 1.4];
        x[2][2] += 0.2;
        let (v, _) = hex_volume_gradient(&x);
        let n = 40;
        let mut sum = 0.0;
        let tri = |p: [f64; 3]| -> [f64; 3] {
            let mut out = [0.0; 3];
            for (k, xk) in x.iter().enumerate() {
                let b = corner_bits(k);
                let w: f64 = (0..3)
                    .map(|e| if b[e] == 1 { p[e] } else { 1.0 - p[e] })
                    .product();
                for e in 0..3 {
                    out[e] += w * xk[e];
                }
            }
            out
        };
        let hh = 1e-6;
        for i in 0..n {
            for j in 0..n {
                for l in 0..n {
                    let p = [
                        (i as f64 + 0.5) / n as f64,
                        (j as f64 + 0.5) / n as f64,
                        (l as f64 + 0.5) / n as f64,
                    ];
                    let cols: Vec<[f64; 3]> = (0..3)
                        .map(|e| {
                            let mut a = p;
                            let mut b = p;
                            a[e] += hh;
                            b[e] -= hh;
                            let (fa, fb) = (tri(a), tri(b));
                            std::array::from_fn(|c| (fa[c] - fb[c]) / (2.0 * hh))
                        })
                        .collect();
                    let c = cross(cols[1], cols[2]);
                    sum += cols[0][0] * c[0] + cols[0][1] * c[1] + cols[0][2] * c[2];
                }
            }
        }
        let mid = sum / (n * n * n) as f64;
        assert!((mid - v).abs() < 2e-4 * v, "{mid} {v}");
    }
}
