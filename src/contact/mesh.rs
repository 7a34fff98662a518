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
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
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
