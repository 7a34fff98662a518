//! Tools as solids: spheres, capsules, boxes and triangle meshes tessellated in their
//! poses (world coordinates, outward normals, counter-clockwise seen from outside), points
//! as small spheres, plates and the floor as translucent squares. The renderer draws them
//! shaded where they are in front of the object and as a faint ghost where the object
//! hides them, inside its box (where a tool has sunk into it).

use bytemuck::{Pod, Zeroable};
use glam::{DQuat, DVec3};

use crate::contact::shape::Shape;

/// A vertex of a solid: world position (m), unit normal, linear RGBA.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct SolidVertex {
    /// World position, m.
    pub position: [f32; 3],
    /// Unit outward normal.
    pub normal: [f32; 3],
    /// Linear RGB and opacity.
    pub colour: [f32; 4],
}

const _: () = assert!(std::mem::size_of::<SolidVertex>() == 40);

/// Triangles of one tool's surface drawn at most (a larger mesh is drawn decimated).
pub const MAX_MESH_TRIANGLES: usize = 65_536;
/// Rings (pole to pole) and segments (around) of a sphere's tessellation.
const RINGS: usize = 16;
const SEGMENTS: usize = 32;

/// Appends triangles (three vertices each) to a vertex list.
#[derive(Debug)]
pub struct SolidBuilder<'a> {
    /// Where the vertices go.
    pub out: &'a mut Vec<SolidVertex>,
    /// Their colour.
    pub colour: [f32; 4],
}

impl SolidBuilder<'_> {
    fn vertex(&mut self, p: DVec3, n: DVec3) {
        self.out.push(SolidVertex {
            position: p.as_vec3().to_array(),
            normal: n.normalize_or_zero().as_vec3().to_array(),
            colour: self.colour,
        });
    }

    /// One triangle with per-vertex normals.
    pub fn triangle(&mut self, p: [DVec3; 3], n: [DVec3; 3]) {
        for k in 0..3 {
            self.vertex(p[k], n[k]);
        }
    }

    /// A sphere-like surface about `centre` turned by `rot`: the unit sphere's rings with
    /// the upper half lifted by `lift` and the lower half lowered by it along local z (a
    /// capsule; `lift = 0` is a sphere), scaled by `radius`.
    fn rounded(&mut self, centre: DVec3, rot: DQuat, radius: f64, lift: f64) {
        use std::f64::consts::PI;
        // The rings, the equator twice for a capsule (its cylinder between them).
        let mut rings: Vec<(f64, f64)> = (0..=RINGS / 2)
            .map(|j| (PI * j as f64 / RINGS as f64, lift))
            .collect();
        rings.extend((RINGS / 2..=RINGS).map(|j| (PI * j as f64 / RINGS as f64, -lift)));
        let at = |ring: (f64, f64), s: usize| {
            let phi = 2.0 * PI * s as f64 / SEGMENTS as f64;
            let n = DVec3::new(
                ring.0.sin() * phi.cos(),
                ring.0.sin() * phi.sin(),
                ring.0.cos(),
            );
            let p = radius * n + DVec3::new(0.0, 0.0, ring.1);
            (centre + rot * p, rot * n)
        };
        for j in 0..rings.len() - 1 {
            for s in 0..SEGMENTS {
                let (a, na) = at(rings[j], s);
                let (b, nb) = at(rings[j + 1], s);
                let (c, nc) = at(rings[j + 1], s + 1);
                let (d, nd) = at(rings[j], s + 1);
                // Counter-clockwise seen from outside (theta grows downwards, phi
                // anticlockwise about +z).
                if j > 0 {
                    self.triangle([a, b, d], [na, nb, nd]);
                }
                if j + 2 < rings.len() {
                    self.triangle([d, b, c], [nd, nb, nc]);
                }
            }
        }
    }

    /// A box of half edges `half` (m) about `centre`, turned by `rot`.
    pub fn cuboid(&mut self, centre: DVec3, rot: DQuat, half: DVec3) {
        for a in 0..3 {
            let (b, c) = ((a + 1) % 3, (a + 2) % 3);
            for sign in [1.0, -1.0] {
                let n = DVec3::AXES[a] * sign;
                let u = DVec3::AXES[b] * half[b];
                let v = DVec3::AXES[c] * half[c] * sign;
                let f = n * half[a];
                let q = [f - u - v, f + u - v, f + u + v, f - u + v].map(|p| centre + rot * p);
                let rn = rot * n;
                self.triangle([q[0], q[1], q[2]], [rn; 3]);
                self.triangle([q[0], q[2], q[3]], [rn; 3]);
            }
        }
    }

    /// `shape` at `position` (m) turned by `rot`; a point as a sphere of `point_radius_m`.
    pub fn shape(&mut self, shape: &Shape, position: DVec3, rot: DQuat, point_radius_m: f64) {
        match shape {
            Shape::Point => self.rounded(position, rot, point_radius_m, 0.0),
            Shape::Sphere { radius_m } => self.rounded(position, rot, *radius_m, 0.0),
            Shape::Capsule {
                radius_m,
                half_length_m,
            } => self.rounded(position, rot, *radius_m, *half_length_m),
            Shape::Box { half_m } => self.cuboid(position, rot, *half_m),
            Shape::Mesh(m) => {
                let every = m.triangles.len().div_ceil(MAX_MESH_TRIANGLES).max(1);
                for t in m.triangles.iter().step_by(every) {
                    let p = t.map(|v| position + rot * v);
                    let n = (p[1] - p[0]).cross(p[2] - p[0]);
                    self.triangle(p, [n; 3]);
                }
            }
        }
    }

    /// An arrow from `a` to `b` (m): a shaft of radius `radius_m` and a cone three times
    /// as wide taking the last fifth (at most twelve radii).
    pub fn arrow(&mut self, a: DVec3, b: DVec3, radius_m: f64) {
        use std::f64::consts::PI;
        let d = b - a;
        let len = d.length();
        let dir = d / len;
        let u = dir.any_orthonormal_vector();
        let w = dir.cross(u);
        let head = (0.2 * len).min(12.0 * radius_m);
        let neck = b - head * dir;
        let n = 12;
        let ring = |k: usize| {
            let phi = 2.0 * PI * k as f64 / n as f64;
            phi.cos() * u + phi.sin() * w
        };
        for k in 0..n {
            let (r0, r1) = (ring(k), ring(k + 1));
            let (p0, p1) = (a + radius_m * r0, a + radius_m * r1);
            let (q0, q1) = (neck + radius_m * r0, neck + radius_m * r1);
            self.triangle([p0, p1, q1], [r0, r1, r1]);
            self.triangle([p0, q1, q0], [r0, r1, r0]);
            // The cone: its base disc and its side (normals tilted towards the tip).
            let (c0, c1) = (neck + 3.0 * radius_m * r0, neck + 3.0 * radius_m * r1);
            self.triangle([neck, c1, c0], [-dir; 3]);
            let slope = 3.0 * radius_m / head;
            let (m0, m1) = (r0 + slope * dir, r1 + slope * dir);
            self.triangle([c0, c1, b], [m0, m1, m0 + m1]);
        }
    }

    /// A square of half side `half_m` in the plane through `point` with unit `normal`,
    /// centred where `centre` projects onto it, both faces (two windings).
    pub fn plane(&mut self, normal: DVec3, point: DVec3, centre: DVec3, half_m: f64) {
        let n = normal.normalize_or(DVec3::Z);
        let c = centre - (centre - point).dot(n) * n;
        let a = n.any_orthonormal_vector() * half_m;
        let b = n.cross(a);
        let q = [c - a - b, c + a - b, c + a + b, c - a + b];
        self.triangle([q[0], q[1], q[2]], [n; 3]);
        self.triangle([q[0], q[2], q[3]], [n; 3]);
        self.triangle([q[0], q[2], q[1]], [-n; 3]);
        self.triangle([q[0], q[3], q[2]], [-n; 3]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Volume enclosed by a triangle list (divergence theorem), m^3: positive for outward
    /// counter-clockwise triangles.
    fn enclosed(v: &[SolidVertex]) -> f64 {
        v.chunks(3)
            .map(|t| {
                let p = t
                    .iter()
                    .map(|x| DVec3::from_array(x.position.map(f64::from)));
                let p: Vec<DVec3> = p.collect();
                p[0].dot(p[1].cross(p[2])) / 6.0
            })
            .sum()
    }

    #[test]
    fn solids_are_closed_outward_and_hold_their_volume() {
        use std::f64::consts::PI;
        let rot = DQuat::from_euler(glam::EulerRot::XYZ, 0.3, -0.7, 1.1);
        let at = DVec3::new(0.02, -0.01, 0.05);
        let cases = [
            (
                Shape::Sphere { radius_m: 0.01 },
                4.0 / 3.0 * PI * 1e-6,
                0.02,
            ),
            (
                Shape::Capsule {
                    radius_m: 0.004,
                    half_length_m: 0.01,
                },
                PI * 0.004f64.powi(2) * (0.02 + 4.0 / 3.0 * 0.004),
                0.02,
            ),
            (
                Shape::Box {
                    half_m: DVec3::new(0.01, 0.005, 0.002),
                },
                8.0 * 0.01 * 0.005 * 0.002,
                1e-6,
            ),
        ];
        for (shape, exact, tol) in cases {
            let mut v = Vec::new();
            SolidBuilder {
                out: &mut v,
                colour: [1.0; 4],
            }
            .shape(&shape, at, rot, 0.001);
            let vol = enclosed(&v);
            // A tessellated sphere's volume is below the ball's by O(1 / segments^2).
            assert!(
                (vol / exact - 1.0).abs() < tol,
                "{shape:?}: {vol:e} against {exact:e}"
            );
            // Normals point away from the centre.
            for x in &v {
                let p = DVec3::from_array(x.position.map(f64::from));
                let n = DVec3::from_array(x.normal.map(f64::from));
                assert!(n.dot(p - at) > 0.0, "{shape:?}");
            }
        }
    }
}
