//! Lattice geometry: points, neighbourhoods, links, incidence and masses.
//!
//! Node index `i = ix + (nx+1) * (iy + (ny+1) * iz)`. Links are listed node-major: for each
//! node in index order, for each "forward" offset (first non-zero component positive) in a
//! fixed order, a link to that neighbour when it exists. Each node's incident links are
//! kept in ascending link order, which makes every gather deterministic.

use crate::scene::{MassDistribution, Neighbourhood};

/// Bit set in a [`LinkIncidence`] entry when the node is the link's second end (`b`).
pub const INCIDENCE_B_BIT: u32 = 1 << 31;

/// The forward neighbour offsets of a neighbourhood (3, 9 or 13 of them).
pub fn forward_offsets(n: Neighbourhood) -> Vec<[i64; 3]> {
    let mut out = Vec::new();
    for dz in -1i64..=1 {
        for dy in -1i64..=1 {
            for dx in -1i64..=1 {
                let d = [dx, dy, dz];
                let nonzero = d.iter().filter(|&&c| c != 0).count();
                let first = d.iter().copied().find(|&c| c != 0);
                let keep = match n {
                    Neighbourhood::Axis => nonzero == 1,
                    Neighbourhood::Face => (1..=2).contains(&nonzero),
                    Neighbourhood::Full => nonzero >= 1,
                };
                if keep && first == Some(1) {
                    out.push(d);
                }
            }
        }
    }
    // Axis links first, then face diagonals, then body diagonals.
    out.sort_by_key(|d| d.iter().filter(|&&c| c != 0).count());
    out
}

/// `(nodes, links)` for a lattice, without building it (saturating on absurd sizes).
pub fn counts(divisions: [u64; 3], n: Neighbourhood) -> (u64, u64) {
    let p = divisions.map(|d| d.saturating_add(1));
    let nodes = p[0].saturating_mul(p[1]).saturating_mul(p[2]);
    let links = forward_offsets(n)
        .iter()
        .map(|d| {
            (0..3)
                .map(|a| p[a].saturating_sub(d[a].unsigned_abs()))
                .fold(1u64, |acc, v| acc.saturating_mul(v))
        })
        .fold(0u64, |acc, v| acc.saturating_add(v));
    (nodes, links)
}

/// Bytes of simulation state per node in the CPU reference stepper (f64): rest position,
/// displacement, velocity, external force (4 x 24), inverse mass and mass (16), incidence
/// offset (4), constraint slot (4).
pub const BYTES_PER_NODE: f64 = 4.0 * 24.0 + 16.0 + 4.0 + 4.0;
/// Bytes per link in the CPU reference stepper: end indices (8), rest vector (24), rest
/// length (8), Voigt extension current and next (16), force on end a (24), two incidence
/// entries (8).
pub const BYTES_PER_LINK: f64 = 8.0 + 24.0 + 8.0 + 16.0 + 24.0 + 8.0;

/// Estimated memory of a lattice's simulation state, bytes.
pub fn memory_estimate_bytes(nodes: u64, links: u64) -> f64 {
    nodes as f64 * BYTES_PER_NODE + links as f64 * BYTES_PER_LINK
}

/// Node incidence in CSR form: node `i`'s entries are `entries[offsets[i]..offsets[i+1]]`,
/// each a link index, with [`INCIDENCE_B_BIT`] set when `i` is that link's `b` end.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkIncidence {
    /// `node_count + 1` offsets into `entries`.
    pub offsets: Vec<u32>,
    /// Link indices, ascending per node, tagged with the end bit.
    pub entries: Vec<u32>,
}

/// A built lattice.
#[derive(Debug, Clone, PartialEq)]
pub struct Lattice {
    /// Intervals per axis.
    pub divisions: [u64; 3],
    /// Spacing per axis, m (0 along an axis with no divisions).
    pub spacing_m: [f64; 3],
    /// Rest position of each node, m.
    pub rest_m: Vec<[f64; 3]>,
    /// Link ends `(a, b)`.
    pub links: Vec<[u32; 2]>,
    /// `rest[b] - rest[a]` per link, m.
    pub link_rest_vec_m: Vec<[f64; 3]>,
    /// Natural length `L` per link, m.
    pub link_rest_len_m: Vec<f64>,
    /// Links incident to each node.
    pub incidence: LinkIncidence,
    /// Mass of each node, kg.
    pub mass_kg: Vec<f64>,
    /// Nodes on the boundary of the box, ascending (all nodes of a flat or line lattice).
    pub surface: Vec<u32>,
}

impl Lattice {
    /// Builds the lattice of a box `size_m` split into `divisions` intervals.
    pub fn new(
        size_m: [f64; 3],
        divisions: [u64; 3],
        neighbours: Neighbourhood,
        mass_kg: f64,
        distribution: MassDistribution,
    ) -> Lattice {
        let p = divisions.map(|d| d as usize + 1);
        let spacing_m: [f64; 3] = std::array::from_fn(|a| {
            if divisions[a] > 0 {
                size_m[a] / divisions[a] as f64
            } else {
                0.0
            }
        });
        let count = p[0] * p[1] * p[2];
        let mut rest_m = Vec::with_capacity(count);
        for iz in 0..p[2] {
            for iy in 0..p[1] {
                for ix in 0..p[0] {
                    rest_m.push([
                        ix as f64 * spacing_m[0],
                        iy as f64 * spacing_m[1],
                        iz as f64 * spacing_m[2],
                    ]);
                }
            }
        }
        let offsets = forward_offsets(neighbours);
        let mut links = Vec::new();
        for iz in 0..p[2] as i64 {
            for iy in 0..p[1] as i64 {
                for ix in 0..p[0] as i64 {
                    let a = (ix + p[0] as i64 * (iy + p[1] as i64 * iz)) as u32;
                    for d in &offsets {
                        let (jx, jy, jz) = (ix + d[0], iy + d[1], iz + d[2]);
                        if jx < 0
                            || jy < 0
                            || jz < 0
                            || jx >= p[0] as i64
                            || jy >= p[1] as i64
                            || jz >= p[2] as i64
                        {
                            continue;
                        }
                        let b = (jx + p[0] as i64 * (jy + p[1] as i64 * jz)) as u32;
                        links.push([a, b]);
                    }
                }
            }
        }
        let link_rest_vec_m: Vec<[f64; 3]> = links
            .iter()
            .map(|&[a, b]| {
                let (ra, rb) = (rest_m[a as usize], rest_m[b as usize]);
                [rb[0] - ra[0], rb[1] - ra[1], rb[2] - ra[2]]
            })
            .collect();
        let link_rest_len_m = link_rest_vec_m
            .iter()
            .map(|d| (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt())
            .collect();

        // CSR incidence, ascending link index per node (links are generated in order).
        let mut degree = vec![0u32; count];
        for &[a, b] in &links {
            degree[a as usize] += 1;
            degree[b as usize] += 1;
        }
        let mut csr_offsets = Vec::with_capacity(count + 1);
        csr_offsets.push(0u32);
        for d in &degree {
            let last = *csr_offsets.last().unwrap();
            csr_offsets.push(last + d);
        }
        let mut fill = csr_offsets[..count].to_vec();
        let mut entries = vec![0u32; *csr_offsets.last().unwrap() as usize];
        for (li, &[a, b]) in links.iter().enumerate() {
            entries[fill[a as usize] as usize] = li as u32;
            fill[a as usize] += 1;
            entries[fill[b as usize] as usize] = li as u32 | INCIDENCE_B_BIT;
            fill[b as usize] += 1;
        }

        let weights: Vec<f64> = match distribution {
            MassDistribution::Equal => vec![1.0; count],
            MassDistribution::Volume => (0..count)
                .map(|i| {
                    let g = grid_index_of(i as u32, divisions);
                    (0..3)
                        .map(|a| {
                            if divisions[a] > 0 && (g[a] == 0 || g[a] as u64 == divisions[a]) {
                                0.5
                            } else {
                                1.0
                            }
                        })
                        .product()
                })
                .collect(),
        };
        let total: f64 = weights.iter().sum();
        let mass_kg = weights.iter().map(|w| mass_kg * w / total).collect();

        let surface = (0..count as u32)
            .filter(|&i| {
                let g = grid_index_of(i, divisions);
                (0..3).any(|a| divisions[a] == 0 || g[a] == 0 || g[a] as u64 == divisions[a])
            })
            .collect();

        Lattice {
            divisions,
            spacing_m,
            rest_m,
            links,
            link_rest_vec_m,
            link_rest_len_m,
            incidence: LinkIncidence {
                offsets: csr_offsets,
                entries,
            },
            mass_kg,
            surface,
        }
    }

    /// Number of mass points.
    pub fn node_count(&self) -> usize {
        self.rest_m.len()
    }

    /// Number of links.
    pub fn link_count(&self) -> usize {
        self.links.len()
    }

    /// `[ix, iy, iz]` of a node.
    pub fn grid_index(&self, i: u32) -> [u32; 3] {
        grid_index_of(i, self.divisions)
    }

    /// Geometric mean of the spacings along axes with divisions, m (used to derive
    /// per-link parameters from moduli).
    pub fn mean_spacing_m(&self) -> f64 {
        let s: Vec<f64> = self
            .spacing_m
            .iter()
            .copied()
            .filter(|&h| h > 0.0)
            .collect();
        if s.is_empty() {
            return 0.0;
        }
        s.iter().product::<f64>().powf(1.0 / s.len() as f64)
    }
}

fn grid_index_of(i: u32, divisions: [u64; 3]) -> [u32; 3] {
    let px = divisions[0] as u32 + 1;
    let py = divisions[1] as u32 + 1;
    [i % px, (i / px) % py, i / (px * py)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn neighbour_counts() {
        assert_eq!(forward_offsets(Neighbourhood::Axis).len(), 3);
        assert_eq!(forward_offsets(Neighbourhood::Face).len(), 9);
        assert_eq!(forward_offsets(Neighbourhood::Full).len(), 13);
        // An interior node of a full lattice has 26 links.
        let l = Lattice::new(
            [1.0; 3],
            [2, 2, 2],
            Neighbourhood::Full,
            1.0,
            MassDistribution::Equal,
        );
        let centre = 13;
        let o = &l.incidence.offsets;
        assert_eq!(o[centre + 1] - o[centre], 26);
        assert_eq!(
            counts([2, 2, 2], Neighbourhood::Full).1 as usize,
            l.link_count()
        );
        assert_eq!(l.surface.len(), 26);
    }

    #[test]
    fn single_link_and_flat_lattices() {
        let l = Lattice::new(
            [0.1, 5.0, 5.0],
            [1, 0, 0],
            Neighbourhood::Full,
            2.0,
            MassDistribution::Equal,
        );
        assert_eq!(l.links, vec![[0, 1]]);
        assert_eq!(l.link_rest_len_m, vec![0.1]);
        assert_eq!(l.mass_kg, vec![1.0, 1.0]);
        let flat = Lattice::new(
            [1.0, 1.0, 0.0],
            [3, 2, 0],
            Neighbourhood::Face,
            1.0,
            MassDistribution::Volume,
        );
        assert_eq!(
            counts([3, 2, 0], Neighbourhood::Face).1 as usize,
            flat.link_count()
        );
        // 3*3 + 4*2 axis links + 2 * 3 * 2 diagonals.
        assert_eq!(flat.link_count(), 9 + 8 + 12);
        let total: f64 = flat.mass_kg.iter().sum();
        assert!((total - 1.0).abs() < 1e-15);
        assert!((flat.mass_kg[0] * 4.0 - flat.mass_kg[5]).abs() < 1e-15);
    }
}
