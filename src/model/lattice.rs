//! Lattice geometry: points, neighbourhoods, link slots and masses.
//!
//! Node index `i = ix + (nx+1) * (iy + (ny+1) * iz)`. The lattice is regular, so links are
//! not listed: link *slot* `s = a * F + o` is the link from node `a` along its `o`-th
//! forward offset (first non-zero component positive), `F` being the number of forward
//! offsets the lattice has (3, 9 or 13 for a 3D lattice, fewer for flat and line lattices,
//! which drop the offsets that leave their plane or line). A slot is a link when the
//! neighbour `a + offset` lies inside the lattice; the other slots (on the boundary) stay
//! empty. A node gathers its links in a fixed order (backward links by offset, then
//! forward links by offset), which makes every sum deterministic; the GPU kernels use the
//! same layout and order.

use super::kinds::{MassDistribution, Neighbourhood};

/// The forward neighbour offsets of a neighbourhood (3, 9 or 13 of them): axis links
/// first, then face diagonals, then body diagonals.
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
    out.sort_by_key(|d| d.iter().filter(|&&c| c != 0).count());
    out
}

/// The forward offsets that can form a link in a lattice of `divisions` (an offset that
/// moves along an axis without divisions never does).
pub fn lattice_offsets(divisions: [u64; 3], n: Neighbourhood) -> Vec<[i64; 3]> {
    forward_offsets(n)
        .into_iter()
        .filter(|d| (0..3).all(|a| d[a] == 0 || divisions[a] > 0))
        .collect()
}

/// `(nodes, links, slots)` for a lattice, without building it (saturating on absurd sizes).
pub fn counts(divisions: [u64; 3], n: Neighbourhood) -> (u64, u64, u64) {
    let p = divisions.map(|d| d.saturating_add(1));
    let nodes = p[0].saturating_mul(p[1]).saturating_mul(p[2]);
    let offsets = lattice_offsets(divisions, n);
    let links = offsets
        .iter()
        .map(|d| {
            (0..3)
                .map(|a| p[a].saturating_sub(d[a].unsigned_abs()))
                .fold(1u64, |acc, v| acc.saturating_mul(v))
        })
        .fold(0u64, |acc, v| acc.saturating_add(v));
    (nodes, links, nodes.saturating_mul(offsets.len() as u64))
}

/// Bytes of simulation state per node in the CPU reference stepper (f64): rest position,
/// displacement and velocity, the last two current and next (the one-pass explicit step,
/// `cpu/kernels/links_nodes.rs`; 5 x 24), mass and inverse mass (16), constraint slot and
/// neighbour mask (8).
pub const CPU_BYTES_PER_NODE: f64 = 5.0 * 24.0 + 16.0 + 8.0;
/// Bytes per link slot in the CPU reference stepper: Voigt extension current and next
/// (16; the next one for the one-pass explicit step), force on end a (24).
pub const CPU_BYTES_PER_SLOT: f64 = 16.0 + 24.0;

/// Estimated memory of a lattice's CPU simulation state, bytes.
pub fn memory_estimate_bytes(nodes: u64, slots: u64) -> f64 {
    nodes as f64 * CPU_BYTES_PER_NODE + slots as f64 * CPU_BYTES_PER_SLOT
}

/// A built lattice.
#[derive(Debug, Clone, PartialEq)]
pub struct Lattice {
    /// Intervals per axis.
    pub divisions: [u64; 3],
    /// Points per axis (`divisions + 1`).
    pub points: [u32; 3],
    /// Spacing per axis, m (0 along an axis with no divisions).
    pub spacing_m: [f64; 3],
    /// Rest position of each node, m.
    pub rest_m: Vec<[f64; 3]>,
    /// The forward offsets of this lattice; `F = offsets.len()` slots per node.
    pub offsets: Vec<[i64; 3]>,
    /// Node-index difference of each offset: `dx + px (dy + py dz)`.
    pub offset_delta: Vec<i64>,
    /// Rest vector of each offset, m.
    pub offset_rest_vec_m: Vec<[f64; 3]>,
    /// Rest (natural) length `L` of each offset's links, m.
    pub offset_rest_len_m: Vec<f64>,
    /// Number of links (filled slots).
    pub link_count: usize,
    /// Mass of each node, kg.
    pub mass_kg: Vec<f64>,
    /// Nodes on the boundary of the box, ascending (all nodes of a flat or line lattice).
    pub surface: Vec<u32>,
    /// Per node: bit `o` set when the forward slot `o` holds a link, bit `F + o` when the
    /// backward neighbour along offset `o` exists, bit [`SURFACE_BIT`] on surface nodes,
    /// and the boundary bits of [`super::weights`] (bit `BOUNDARY_SHIFT + a` when the node
    /// is in the first or last layer along axis `a`, an axis with divisions).
    pub node_mask: Vec<u32>,
}

/// The bit of [`Lattice::node_mask`] that marks a surface node.
pub const SURFACE_BIT: u32 = 1 << 31;
// The neighbour bits (at most 2 * 13) stay below the boundary bits.
const _: () = assert!(2 * 13 <= super::weights::BOUNDARY_SHIFT);

impl Lattice {
    /// Builds the lattice of a box `size_m` split into `divisions` intervals.
    pub fn new(
        size_m: [f64; 3],
        divisions: [u64; 3],
        neighbours: Neighbourhood,
        mass_kg: f64,
        distribution: MassDistribution,
    ) -> Lattice {
        let points = divisions.map(|d| d as u32 + 1);
        let spacing_m: [f64; 3] = std::array::from_fn(|a| {
            if divisions[a] > 0 {
                size_m[a] / divisions[a] as f64
            } else {
                0.0
            }
        });
        let count = points.iter().map(|&p| p as usize).product::<usize>();
        let rest_m = (0..count as u32)
            .map(|i| {
                let g = grid_index_of(i, points);
                std::array::from_fn(|a| g[a] as f64 * spacing_m[a])
            })
            .collect();
        let offsets = lattice_offsets(divisions, neighbours);
        let (px, py) = (points[0] as i64, points[1] as i64);
        let offset_delta = offsets
            .iter()
            .map(|d| d[0] + px * (d[1] + py * d[2]))
            .collect();
        let offset_rest_vec_m: Vec<[f64; 3]> = offsets
            .iter()
            .map(|d| std::array::from_fn(|a| d[a] as f64 * spacing_m[a]))
            .collect();
        let offset_rest_len_m = offset_rest_vec_m
            .iter()
            .map(|d| (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt())
            .collect();
        let link_count = counts(divisions, neighbours).1 as usize;

        let weights: Vec<f64> = match distribution {
            MassDistribution::Equal => vec![1.0; count],
            MassDistribution::Volume => (0..count)
                .map(|i| {
                    let g = grid_index_of(i as u32, points);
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

        let mut lattice = Lattice {
            divisions,
            points,
            spacing_m,
            rest_m,
            offsets,
            offset_delta,
            offset_rest_vec_m,
            offset_rest_len_m,
            link_count,
            mass_kg,
            surface: Vec::new(),
            node_mask: Vec::new(),
        };
        lattice.surface = (0..count as u32)
            .filter(|&i| lattice.is_surface(i))
            .collect();
        let f = lattice.slots_per_node();
        lattice.node_mask = (0..count as u32)
            .map(|i| {
                let g = lattice.grid_index(i);
                let mut m = if lattice.is_surface(i) {
                    SURFACE_BIT
                } else {
                    0
                };
                for a in 0..3 {
                    if divisions[a] > 0 && (g[a] == 0 || g[a] as u64 == divisions[a]) {
                        m |= super::weights::boundary_bit(a);
                    }
                }
                for o in 0..f {
                    m |= (lattice.has_neighbour(g, o, 1) as u32) << o;
                    m |= (lattice.has_neighbour(g, o, -1) as u32) << (f + o);
                }
                m
            })
            .collect();
        lattice
    }

    /// Number of mass points.
    pub fn node_count(&self) -> usize {
        self.rest_m.len()
    }

    /// Number of links.
    pub fn link_count(&self) -> usize {
        self.link_count
    }

    /// Forward offsets (link slots) per node.
    pub fn slots_per_node(&self) -> usize {
        self.offsets.len()
    }

    /// Number of link slots (`nodes * slots_per_node`).
    pub fn slot_count(&self) -> usize {
        self.node_count() * self.slots_per_node()
    }

    /// `[ix, iy, iz]` of a node.
    pub fn grid_index(&self, i: u32) -> [u32; 3] {
        grid_index_of(i, self.points)
    }

    /// Whether the neighbour of the node at grid index `g` along `sign * offsets[o]`
    /// lies inside the lattice.
    #[inline]
    pub fn has_neighbour(&self, g: [u32; 3], o: usize, sign: i64) -> bool {
        let d = self.offsets[o];
        (0..3).all(|a| {
            let j = g[a] as i64 + sign * d[a];
            j >= 0 && j < self.points[a] as i64
        })
    }

    /// Whether a node is on the boundary of the box (every node of a flat or line lattice).
    pub fn is_surface(&self, i: u32) -> bool {
        let g = self.grid_index(i);
        (0..3).any(|a| self.divisions[a] == 0 || g[a] == 0 || g[a] as u64 == self.divisions[a])
    }

    /// The links as `(a, b)` node pairs, in slot order (for inspection and tests).
    pub fn links(&self) -> Vec<[u32; 2]> {
        let mut out = Vec::with_capacity(self.link_count);
        for a in 0..self.node_count() as u32 {
            let g = self.grid_index(a);
            for o in 0..self.slots_per_node() {
                if self.has_neighbour(g, o, 1) {
                    out.push([a, (a as i64 + self.offset_delta[o]) as u32]);
                }
            }
        }
        out
    }

    /// The object's size, m: the diagonal of its rest box (at least the largest spacing).
    /// Divergence limits are stated in multiples of it.
    pub fn extent_m(&self) -> f64 {
        let r = self.rest_m.last().copied().unwrap_or([0.0; 3]);
        (r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
            .sqrt()
            .max(self.spacing_m.iter().cloned().fold(0.0, f64::max))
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

/// The grid point of node `i` on a grid of `points` per axis.
pub(crate) fn grid_index_of(i: u32, points: [u32; 3]) -> [u32; 3] {
    [
        i % points[0],
        (i / points[0]) % points[1],
        i / (points[0] * points[1]),
    ]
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
        let centre = l.grid_index(13);
        let n: usize = (0..13)
            .map(|o| {
                l.has_neighbour(centre, o, 1) as usize + l.has_neighbour(centre, o, -1) as usize
            })
            .sum();
        assert_eq!(n, 26);
        assert_eq!(l.links().len(), l.link_count());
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
        assert_eq!(l.links(), vec![[0, 1]]);
        assert_eq!(l.slots_per_node(), 1);
        assert_eq!(l.offset_rest_len_m, vec![0.1]);
        assert_eq!(l.mass_kg, vec![1.0, 1.0]);
        let flat = Lattice::new(
            [1.0, 1.0, 0.0],
            [3, 2, 0],
            Neighbourhood::Face,
            1.0,
            MassDistribution::Volume,
        );
        assert_eq!(flat.slots_per_node(), 4);
        assert_eq!(flat.links().len(), flat.link_count());
        // 3*3 + 4*2 axis links + 2 * 3 * 2 diagonals.
        assert_eq!(flat.link_count(), 9 + 8 + 12);
        let total: f64 = flat.mass_kg.iter().sum();
        assert!((total - 1.0).abs() < 1e-15);
        assert!((flat.mass_kg[0] * 4.0 - flat.mass_kg[5]).abs() < 1e-15);
    }
}
