//! Triangle-mesh tools: STL reading (binary or ASCII), the watertight check, and the
//! inside test (generalised winding number).

use std::collections::HashMap;
use std::path::Path;

use glam::DVec3;

use crate::error::{Error, Result};

/// A closed, consistently oriented triangle mesh, centred on the centre of its bounding
/// box (the tool's keyframed point), m.
#[derive(Debug, Clone, PartialEq)]
pub struct TriMesh {
    /// Triangles, vertices in m relative to the bounding-box centre.
    pub triangles: Vec<[DVec3; 3]>,
    /// Half the bounding box's edges, m.
    pub half_extents_m: DVec3,
    /// Enclosed volume, m^3 (divergence theorem).
    pub volume_m3: f64,
}

fn mesh_err(path: &Path, message: impl Into<String>) -> Error {
    Error::Mesh {
        path: path.display().to_string(),
        message: message.into(),
    }
}

/// Reads an STL file (binary or ASCII), scales it by `scale` (STL has no units: 0.001 for
/// a file in mm), checks that it is watertight and centres it.
pub fn load_stl(path: &Path, scale: f64) -> Result<TriMesh> {
    let bytes = crate::files::read_capped(path, crate::files::MAX_MESH_BYTES, "a mesh (STL)")?;
    let raw = parse_stl(&bytes).map_err(|m| mesh_err(path, m))?;
    TriMesh::from_triangles(raw, scale).map_err(|m| mesh_err(path, m))
}

/// The triangles of an STL file's bytes, in the file's units.
pub fn parse_stl(bytes: &[u8]) -> std::result::Result<Vec<[[f32; 3]; 3]>, String> {
    if bytes.len() >= 84 {
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
        if n.checked_mul(50).and_then(|b| b.checked_add(84)) == Some(bytes.len()) {
            let tri = |t: usize, v: usize| -> [f32; 3] {
                let at = 84 + 50 * t + 12 + 12 * v;
                std::array::from_fn(|c| {
                    let o = at + 4 * c;
                    f32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]])
                })
            };
            return Ok((0..n).map(|t| [tri(t, 0), tri(t, 1), tri(t, 2)]).collect());
        }
    }
    let text = std::str::from_utf8(bytes).map_err(|_| {
        "neither a binary STL (its size does not match its triangle count) nor ASCII text"
            .to_string()
    })?;
    if !text.trim_start().starts_with("solid") {
        return Err("not an STL file: ASCII STL starts with `solid`, and the size does not match a binary STL".into());
    }
    let mut verts: Vec<[f32; 3]> = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let mut w = line.split_whitespace();
        if w.next() == Some("vertex") {
            let mut v = [0f32; 3];
            for c in &mut v {
                *c = w
                    .next()
                    .and_then(|s| s.parse().ok())
                    .ok_or_else(|| format!("line {}: a vertex needs three numbers", ln + 1))?;
            }
            verts.push(v);
        }
    }
    if verts.is_empty() || !verts.len().is_multiple_of(3) {
        return Err(format!(
            "{} vertices found: an ASCII STL needs three per facet and at least one facet",
            verts.len()
        ));
    }
    Ok(verts.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

impl TriMesh {
    /// Builds a mesh from raw triangles (file units) scaled by `scale`, refusing anything
    /// that does not bound a solid: non-finite or degenerate triangles, open edges, edges
    /// shared by more than two triangles, and neighbours with opposite orientations.
    pub fn from_triangles(
        raw: Vec<[[f32; 3]; 3]>,
        scale: f64,
    ) -> std::result::Result<TriMesh, String> {
        if raw.is_empty() {
            return Err("the mesh has no triangles".into());
        }
        // Vertices are merged where their coordinates are bit-identical, as STL writers
        // repeat them.
        let mut ids: HashMap<[u32; 3], u32> = HashMap::new();
        let mut pts: Vec<DVec3> = Vec::new();
        let mut tris: Vec<[u32; 3]> = Vec::with_capacity(raw.len());
        for (t, tri) in raw.iter().enumerate() {
            let mut idx = [0u32; 3];
            for (k, v) in tri.iter().enumerate() {
                if v.iter().any(|c| !c.is_finite()) {
                    return Err(format!("triangle {t} has a non-finite coordinate"));
                }
                let key = v.map(|c| (c + 0.0).to_bits());
                let next = pts.len() as u32;
                idx[k] = *ids.entry(key).or_insert_with(|| {
                    pts.push(DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64) * scale);
                    next
                });
            }
            let [a, b, c] = idx.map(|i| pts[i as usize]);
            if a == b || b == c || a == c || (b - a).cross(c - a).length_squared() == 0.0 {
                return Err(format!("triangle {t} is degenerate (zero area)"));
            }
            tris.push(idx);
        }
        // Watertight and consistently oriented: each directed edge once, and its reverse
        // once.
        let mut directed: HashMap<(u32, u32), usize> = HashMap::new();
        for (t, tri) in tris.iter().enumerate() {
            for e in 0..3 {
                let (a, b) = (tri[e], tri[(e + 1) % 3]);
                if let Some(other) = directed.insert((a, b), t) {
                    return Err(format!(
                        "triangles {other} and {t} run along the same edge in the same \
                         direction: the mesh is not consistently oriented, or an edge is \
                         shared by more than two triangles"
                    ));
                }
            }
        }
        let open = directed
            .keys()
            .filter(|(a, b)| !directed.contains_key(&(*b, *a)))
            .count();
        if open > 0 {
            let (a, b) = directed
                .keys()
                .filter(|(a, b)| !directed.contains_key(&(*b, *a)))
                .min()
                .copied()
                .unwrap_or_default();
            let (pa, pb) = (pts[a as usize], pts[b as usize]);
            return Err(format!(
                "not watertight: {open} edges belong to one triangle only (for example the \
                 edge from {pa:?} to {pb:?}); a volume tool needs a closed surface"
            ));
        }
        let lo = pts
            .iter()
            .fold(DVec3::splat(f64::INFINITY), |m, p| m.min(*p));
        let hi = pts
            .iter()
            .fold(DVec3::splat(f64::NEG_INFINITY), |m, p| m.max(*p));
        let centre = 0.5 * (lo + hi);
        let triangles: Vec<[DVec3; 3]> = tris
            .iter()
            .map(|t| t.map(|i| pts[i as usize] - centre))
            .collect();
        let volume_m3 = triangles
            .iter()
            .map(|[a, b, c]| a.dot(b.cross(*c)) / 6.0)
            .sum::<f64>()
            .abs();
        if volume_m3 <= 0.0 {
            return Err("the mesh encloses no volume".into());
        }
        Ok(TriMesh {
            triangles,
            half_extents_m: 0.5 * (hi - lo),
            volume_m3,
        })
    }

    /// Whether `p` (m, mesh frame) is inside: the generalised winding number, the sum of
    /// the triangles' solid angles over 4 pi, exceeds one half in magnitude.
    pub fn contains(&self, p: DVec3) -> bool {
        let mut omega = 0.0;
        for [a, b, c] in &self.triangles {
            let (a, b, c) = (*a - p, *b - p, *c - p);
            let (la, lb, lc) = (a.length(), b.length(), c.length());
            let num = a.dot(b.cross(c));
            let den = la * lb * lc + a.dot(b) * lc + a.dot(c) * lb + b.dot(c) * la;
            omega += 2.0 * num.atan2(den);
        }
        (omega / (4.0 * std::f64::consts::PI)).abs() > 0.5
    }
}

impl TriMesh {
    /// The number of triangle-column tests [`occupancy`](Self::occupancy) makes on this
    /// grid: for each triangle, the columns of voxel centres under its bounding box in
    /// (y, z), plus the voxels (the sweep).
    pub fn column_work(&self, dims: [u32; 3], voxel_m: f64) -> f64 {
        let span = |lo: f64, hi: f64, n: u32| ((hi - lo) / voxel_m + 1.0).min(n as f64).max(1.0);
        let tests: f64 = self
            .triangles
            .iter()
            .map(|t| {
                let (ylo, yhi) = (
                    t[0].y.min(t[1].y).min(t[2].y),
                    t[0].y.max(t[1].y).max(t[2].y),
                );
                let (zlo, zhi) = (
                    t[0].z.min(t[1].z).min(t[2].z),
                    t[0].z.max(t[1].z).max(t[2].z),
                );
                span(ylo, yhi, dims[1]) * span(zlo, zhi, dims[2])
            })
            .sum();
        tests + dims.iter().map(|&d| d as f64).product::<f64>()
    }

    /// Which voxel centres of a grid (`dims` voxels of edge `voxel_m`, centred on the
    /// mesh frame's origin, x fastest) are inside: one ray along +x per (y, z) column of
    /// centres, crossed with the triangles whose projection covers it (found through their
    /// bounding boxes, so the cost is the triangles plus the voxels, not their product),
    /// each crossing signed by the side its normal faces; a centre is inside where the
    /// crossings beyond it sum to a winding number other than zero, as
    /// [`contains`](Self::contains) says. A column through an edge or a vertex counts it
    /// once: the edge function of each edge is computed from its endpoints in one fixed
    /// order, so two triangles sharing an edge get exactly opposite values, and a tie is
    /// given to one side by a fixed rule.
    pub fn occupancy(&self, dims: [u32; 3], voxel_m: f64) -> Vec<bool> {
        let (nx, ny, nz) = (dims[0] as usize, dims[1] as usize, dims[2] as usize);
        let coord = |a: usize, i: usize| (i as f64 + 0.5 - 0.5 * dims[a] as f64) * voxel_m;
        // Crossings per column: (x, +1 or -1).
        let mut cols: Vec<Vec<(f64, i32)>> = vec![Vec::new(); ny * nz];
        let index_range = |a: usize, lo: f64, hi: f64, n: usize| {
            // Columns whose centre coordinate lies in [lo, hi].
            let first = ((lo / voxel_m + 0.5 * dims[a] as f64 - 0.5).ceil()).max(0.0);
            let last = ((hi / voxel_m + 0.5 * dims[a] as f64 - 0.5).floor()).min(n as f64 - 1.0);
            (first as i64, last as i64)
        };
        for tri in &self.triangles {
            // Projected onto (y, z); orientation sign of the projection.
            let p = tri.map(|v| (v.y, v.z));
            let area =
                (p[1].0 - p[0].0) * (p[2].1 - p[0].1) - (p[1].1 - p[0].1) * (p[2].0 - p[0].0);
            if area == 0.0 {
                continue; // parallel to the rays
            }
            let sign = if area > 0.0 { 1.0 } else { -1.0 };
            let (ylo, yhi) = (
                p.iter().map(|q| q.0).fold(f64::INFINITY, f64::min),
                p.iter().map(|q| q.0).fold(f64::NEG_INFINITY, f64::max),
            );
            let (zlo, zhi) = (
                p.iter().map(|q| q.1).fold(f64::INFINITY, f64::min),
                p.iter().map(|q| q.1).fold(f64::NEG_INFINITY, f64::max),
            );
            let (j0, j1) = index_range(1, ylo, yhi, ny);
            let (k0, k1) = index_range(2, zlo, zhi, nz);
            if j0 > j1 || k0 > k1 {
                continue;
            }
            // The crossing's sign: +1 where the ray leaves through the triangle (its normal
            // along +x), -1 where it enters.
            let nx_sign = if (tri[1] - tri[0]).cross(tri[2] - tri[0]).x > 0.0 {
                1
            } else {
                -1
            };
            for k in k0..=k1 {
                for j in j0..=j1 {
                    let q = (coord(1, j as usize), coord(2, k as usize));
                    let mut w = [0.0; 3];
                    let mut inside = true;
                    for e in 0..3 {
                        let (a, b) = (p[e], p[(e + 1) % 3]);
                        // Canonical order: the same numbers for this edge in both of its
                        // triangles, negated by the direction this one runs it.
                        let (s, t, flip) = if (a.0, a.1) < (b.0, b.1) {
                            (a, b, 1.0)
                        } else {
                            (b, a, -1.0)
                        };
                        let f =
                            flip * sign * ((t.0 - s.0) * (q.1 - s.1) - (t.1 - s.1) * (q.0 - s.0));
                        // Which way the edge runs once the triangle is made counter-clockwise.
                        let (du, dv) = (sign * (b.0 - a.0), sign * (b.1 - a.1));
                        let ok = f > 0.0 || (f == 0.0 && (dv > 0.0 || (dv == 0.0 && du < 0.0)));
                        if !ok {
                            inside = false;
                            break;
                        }
                        // Weight of the vertex opposite this edge.
                        w[(e + 2) % 3] = f;
                    }
                    if !inside {
                        continue;
                    }
                    let sum = w[0] + w[1] + w[2];
                    let x = if sum > 0.0 {
                        (w[0] * tri[0].x + w[1] * tri[1].x + w[2] * tri[2].x) / sum
                    } else {
                        tri[0].x
                    };
                    cols[k as usize * ny + j as usize].push((x, nx_sign));
                }
            }
        }
        let mut occ = vec![false; nx * ny * nz];
        for (c, list) in cols.iter_mut().enumerate() {
            if list.is_empty() {
                continue;
            }
            list.sort_by(|a, b| b.0.total_cmp(&a.0));
            // Sweep from +x down: the winding number of a centre is the sum of the signs
            // of the crossings beyond it.
            let (mut next, mut winding) = (0usize, 0i32);
            for i in (0..nx).rev() {
                let x = coord(0, i);
                while next < list.len() && list[next].0 > x {
                    winding += list[next].1;
                    next += 1;
                }
                occ[c * nx + i] = winding != 0;
            }
        }
        occ
    }
}

/// ASCII STL text of a triangle list (for tests and examples).
pub fn ascii_stl(name: &str, triangles: &[[[f64; 3]; 3]]) -> String {
    let mut s = format!("solid {name}\n");
    for t in triangles {
        let [a, b, c] = t.map(DVec3::from_array);
        let n = (b - a).cross(c - a).normalize_or_zero();
        s += &format!("  facet normal {} {} {}\n    outer loop\n", n.x, n.y, n.z);
        for v in [a, b, c] {
            s += &format!("      vertex {} {} {}\n", v.x, v.y, v.z);
        }
        s += "    endloop\n  endfacet\n";
    }
    s + &format!("endsolid {name}\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn octahedron(r: f32) -> Vec<[[f32; 3]; 3]> {
        let v = [
            [r, 0.0, 0.0],
            [-r, 0.0, 0.0],
            [0.0, r, 0.0],
            [0.0, -r, 0.0],
            [0.0, 0.0, r],
            [0.0, 0.0, -r],
        ];
        let f = [
            [0, 2, 4],
            [2, 1, 4],
            [1, 3, 4],
            [3, 0, 4],
            [2, 0, 5],
            [1, 2, 5],
            [3, 1, 5],
            [0, 3, 5],
        ];
        f.iter().map(|t| t.map(|i| v[i])).collect()
    }

    #[test]
    fn octahedron_volume_and_inside() {
        let m = TriMesh::from_triangles(octahedron(1.0), 0.01).unwrap();
        let exact = 4.0 / 3.0 * 1e-6;
        assert!((m.volume_m3 - exact).abs() < 1e-12 * exact.max(1.0));
        assert!(m.contains(DVec3::new(0.003, 0.003, 0.003)));
        assert!(!m.contains(DVec3::new(0.004, 0.004, 0.004)));
    }

    /// A closed UV sphere of radius `r` with `n` bands and `2 n` sectors, turned about a
    /// skew axis so that no vertex is aligned with a grid.
    fn uv_sphere(r: f64, n: usize) -> Vec<[[f32; 3]; 3]> {
        use std::f64::consts::PI;
        let rot = glam::DQuat::from_axis_angle(DVec3::new(0.3, -0.5, 0.8).normalize(), 0.7);
        let at = |i: usize, j: usize| {
            let (th, ph) = (PI * i as f64 / n as f64, PI * j as f64 / n as f64);
            let p = rot * (r * DVec3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()));
            [p.x as f32, p.y as f32, p.z as f32]
        };
        let mut t = Vec::new();
        for i in 0..n {
            for j in 0..2 * n {
                let (a, b) = (at(i, j), at(i, (j + 1) % (2 * n)));
                let (c, d) = (at(i + 1, j), at(i + 1, (j + 1) % (2 * n)));
                if i > 0 {
                    t.push([a, c, b]);
                }
                if i + 1 < n {
                    t.push([b, c, d]);
                }
            }
        }
        t
    }

    #[test]
    fn column_occupancy_equals_the_winding_number_at_every_voxel() {
        // The octahedron's vertices and the edges through them lie on voxel columns (odd
        // grid: the centre column is the x axis), the sphere's triangles on nothing.
        for (mesh, voxel, dims) in [
            (
                TriMesh::from_triangles(octahedron(1.0), 0.01).unwrap(),
                1e-3,
                [21u32, 21, 21],
            ),
            (
                TriMesh::from_triangles(octahedron(1.0), 0.01).unwrap(),
                2.5e-3,
                [9, 9, 9],
            ),
            (
                TriMesh::from_triangles(uv_sphere(0.01, 24), 1.0).unwrap(),
                7e-4,
                [31, 31, 31],
            ),
        ] {
            let occ = mesh.occupancy(dims, voxel);
            let (nx, ny) = (dims[0] as usize, dims[1] as usize);
            let mut inside = 0;
            for (i, o) in occ.iter().enumerate() {
                let idx = [
                    (i % nx) as i64,
                    ((i / nx) % ny) as i64,
                    (i / (nx * ny)) as i64,
                ];
                let c = crate::contact::shape::local_centre(dims, voxel, idx);
                // A centre on the octahedron's surface is neither (winding 1/2).
                if (c.x.abs() + c.y.abs() + c.z.abs() - 0.01).abs() < 1e-12 {
                    continue;
                }
                assert_eq!(*o, mesh.contains(c), "voxel {idx:?} at {c:?}");
                inside += *o as usize;
            }
            assert!(inside > 0);
        }
    }

    #[test]
    fn a_fine_mesh_sphere_voxelises_as_the_sphere_and_its_cost_is_linear() {
        // 57 600 triangles (the old per-voxel winding number: 7 tests of every triangle per
        // voxel; the columns: each triangle once per column under it).
        let tris = uv_sphere(0.01, 120);
        let m = TriMesh::from_triangles(tris, 1.0).unwrap();
        let voxel = 5e-4;
        let mesh = crate::contact::shape::Shape::Mesh(std::sync::Arc::new(m.clone()));
        let ball = crate::contact::shape::Shape::Sphere { radius_m: 0.01 };
        let (a, b) = (mesh.voxelise(voxel), ball.voxelise(voxel));
        let (na, nb) = (a.voxels.len() as f64, b.voxels.len() as f64);
        // The facets lie inside the sphere by at most r (1 - cos(pi / 120)) = 3.4 um, 0.7 %
        // of a voxel: a few surface voxels differ.
        assert!(
            (na / nb - 1.0).abs() < 2e-3,
            "{na} mesh voxels, {nb} sphere voxels"
        );
        let dims = a.dims;
        let work = m.column_work(dims, voxel);
        let voxels = dims.iter().map(|&d| d as f64).product::<f64>();
        assert!(
            work > voxels && work < voxels + 4.0 * m.triangles.len() as f64,
            "{work}"
        );
    }

    #[test]
    fn open_and_flipped_meshes_are_refused() {
        let mut open = octahedron(1.0);
        open.pop();
        let e = TriMesh::from_triangles(open, 1.0).unwrap_err();
        assert!(e.contains("not watertight"), "{e}");
        let mut flipped = octahedron(1.0);
        flipped[0].swap(0, 1);
        let e = TriMesh::from_triangles(flipped, 1.0).unwrap_err();
        assert!(e.contains("oriented") || e.contains("watertight"), "{e}");
    }

    #[test]
    fn ascii_and_binary_parse_alike() {
        let tris: Vec<[[f64; 3]; 3]> = octahedron(1.0)
            .iter()
            .map(|t| t.map(|v| v.map(|c| c as f64)))
            .collect();
        let text = ascii_stl("oct", &tris);
        let a = parse_stl(text.as_bytes()).unwrap();
        let mut bin = vec![0u8; 80];
        bin.extend((a.len() as u32).to_le_bytes());
        for t in &a {
            bin.extend([0u8; 12]);
            for v in t {
                for c in v {
                    bin.extend(c.to_le_bytes());
                }
            }
            bin.extend([0u8; 2]);
        }
        assert_eq!(parse_stl(&bin).unwrap(), a);
        assert!(parse_stl(b"garbage").is_err());
    }
}
