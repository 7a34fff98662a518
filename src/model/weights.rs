//! Cell-assembled link weights and surface shares (`material.link_weights = "cell"`).
//!
//! Every link of the lattice lies in the cells that contain both its ends. A cell gives
//! each of its 12 edges 1/4 of the material's link value (an interior edge is in 4 cells),
//! each of its 12 face diagonals 1/2 (in 2 cells) and each of its 4 body diagonals all of
//! it (in 1 cell). Summed, an interior link keeps the material value; a link that lies in a
//! boundary plane of the box is missing the cells beyond that plane. The weight of a link
//! therefore depends only on its offset and on which boundary planes its nodes lie in: for
//! each axis along which the offset does not move (and the lattice has divisions), a
//! factor 1/2 when its nodes lie in a boundary plane of that axis. Both ends of a link
//! share their coordinate along such an axis, so either end's boundary bits give it.
//!
//! A surface node's share of a face is the same product over the face's two in-plane
//! axes (1 inside the face, 1/2 on an edge of it, 1/4 at a corner): the plates' and the
//! floor's node penalties are scaled by it, so that a penalty per node means a penalty per
//! cell face, whatever the resolution.
//!
//! The kernels (CPU and WGSL) compute the factors from the node's boundary bits
//! ([`BOUNDARY_SHIFT`] in [`super::Lattice::node_mask`]) and a per-offset (or per-plate)
//! selection of those bits, with [`share`]'s product: no per-link memory, and exactly the
//! same powers of two on every backend.

use super::kinds::LinkWeights;

/// First of the three bits of [`super::Lattice::node_mask`] (x, y, z) set on a node that
/// lies in a boundary plane (first or last layer) of that axis; never set along an axis
/// without divisions.
pub const BOUNDARY_SHIFT: u32 = 28;
/// All three boundary bits.
pub const BOUNDARY_BITS: u32 = 0b111 << BOUNDARY_SHIFT;

/// The boundary bit of axis `a` (0, 1, 2).
#[inline]
pub const fn boundary_bit(a: usize) -> u32 {
    1 << (BOUNDARY_SHIFT + a as u32)
}

/// The share of a node whose mask is `mask`, for the boundary bits `bits` that halve it:
/// `1/2` per bit set in both, `2^-k` for `k` such bits (`share` in `common.wgsl` writes it
/// as the product of three factors `1 - b/2`: the same power of two). Built from its
/// exponent bits, integer operations only, so that it vectorises cheaply (the link
/// kernels evaluate it once per link).
#[inline(always)]
pub fn share(mask: u32, bits: u32) -> f64 {
    let m = (mask & bits) >> BOUNDARY_SHIFT;
    let k = (m & 1) + ((m >> 1) & 1) + ((m >> 2) & 1);
    f64::from_bits(((1023 - k) as u64) << 52)
}

/// The boundary bits that halve links along `offset`: one per axis the offset does not
/// move along (none with uniform weights).
pub fn link_share_bits(offset: [i64; 3], weights: LinkWeights) -> u32 {
    if weights == LinkWeights::Uniform {
        return 0;
    }
    (0..3)
        .filter(|&a| offset[a] == 0)
        .map(boundary_bit)
        .fold(0, |acc, b| acc | b)
}

/// The boundary bits that halve a plane's node penalty: the two axes other than the
/// plane normal's dominant one (the face it presses is the one across that axis); none
/// with uniform weights. A plane pressing at a slant gets the shares of the face it is
/// most nearly parallel to.
pub fn plane_share_bits(normal: [f64; 3], weights: LinkWeights) -> u32 {
    if weights == LinkWeights::Uniform {
        return 0;
    }
    let mut dominant = 0;
    for a in 1..3 {
        if normal[a].abs() > normal[dominant].abs() {
            dominant = a;
        }
    }
    BOUNDARY_BITS & !boundary_bit(dominant)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Lattice, MassDistribution, Neighbourhood};

    /// Summing every cell's shares onto its links gives exactly the kernel's weights.
    #[test]
    fn weights_are_the_cells_shares() {
        for div in [[1, 1, 1], [3, 2, 2], [2, 3, 0]] {
            let lat = Lattice::new(
                [0.3, 0.2, 0.2],
                div,
                Neighbourhood::Full,
                1.0,
                MassDistribution::Volume,
            );
            let f = lat.slots_per_node();
            let mut from_cells = vec![0.0f64; lat.slot_count()];
            // Every cell (square in a flat lattice): each pair of its corners is an edge,
            // face diagonal or body diagonal, with 1/2^(axes it does not cross) of the value.
            let cells: Vec<[u64; 3]> = (0..div[2].max(1))
                .flat_map(|z| {
                    (0..div[1].max(1)).flat_map(move |y| (0..div[0]).map(move |x| [x, y, z]))
                })
                .collect();
            let axes: Vec<usize> = (0..3).filter(|&a| div[a] > 0).collect();
            for c in cells {
                let mut corners: Vec<[u64; 3]> = (0..8u64)
                    .map(|k| {
                        std::array::from_fn(|a| c[a] + if div[a] > 0 { (k >> a) & 1 } else { 0 })
                    })
                    .collect();
                corners.sort();
                corners.dedup();
                for p in &corners {
                    for q in &corners {
                        let d: [i64; 3] = std::array::from_fn(|a| q[a] as i64 - p[a] as i64);
                        let Some(o) = lat.offsets.iter().position(|&off| off == d) else {
                            continue;
                        };
                        let flat = axes.iter().filter(|&&a| d[a] == 0).count();
                        let i = p[0] + (div[0] + 1) * (p[1] + (div[1] + 1) * p[2]);
                        from_cells[i as usize * f + o] += 0.5f64.powi(flat as i32);
                    }
                }
            }
            for a in 0..lat.node_count() {
                for o in 0..f {
                    if lat.node_mask[a] & (1 << o) == 0 {
                        continue;
                    }
                    // Each corner pair is visited twice (p, q and q, p: only one is forward).
                    let bits = link_share_bits(lat.offsets[o], LinkWeights::Cell);
                    assert_eq!(
                        share(lat.node_mask[a], bits),
                        from_cells[a * f + o],
                        "divisions {div:?}, node {a}, offset {:?}",
                        lat.offsets[o]
                    );
                }
            }
        }
    }

    #[test]
    fn face_shares_sum_to_the_cell_faces() {
        let lat = Lattice::new(
            [0.1, 0.05, 0.07],
            [10, 5, 7],
            Neighbourhood::Full,
            1.0,
            MassDistribution::Volume,
        );
        let bits = plane_share_bits([1.0, 0.0, 0.0], LinkWeights::Cell);
        let face: f64 = (0..lat.node_count() as u32)
            .filter(|&i| lat.grid_index(i)[0] == 0)
            .map(|i| share(lat.node_mask[i as usize], bits))
            .sum();
        assert_eq!(face, 35.0);
        assert_eq!(plane_share_bits([1.0, 0.0, 0.0], LinkWeights::Uniform), 0);
        assert_eq!(share(u32::MAX, 0), 1.0);
    }

    /// The exponent-bit form is the product of `common.wgsl`'s three factors `1 - b/2`,
    /// bit for bit, for every boundary bit combination, selection and other mask bits.
    #[test]
    fn share_is_the_product_of_halves() {
        for b in 0..8u32 {
            for sel in 0..8u32 {
                for other in [0u32, 0x0FFF_FFFF, 0x8000_0000, 0x8ABC_DEF1 & !BOUNDARY_BITS] {
                    let mask = (b << BOUNDARY_SHIFT) | other;
                    let bits = sel << BOUNDARY_SHIFT;
                    let m = mask & bits;
                    let f = |a: u32| 1.0 - 0.5 * ((m >> (BOUNDARY_SHIFT + a)) & 1) as f64;
                    let product: f64 = f(0) * f(1) * f(2);
                    assert_eq!(share(mask, bits).to_bits(), product.to_bits(), "{b} {sel}");
                    assert_eq!(
                        share(mask, bits),
                        0.5f64.powi((b & sel).count_ones() as i32)
                    );
                }
            }
        }
    }
}
