//! The conjugate-gradient solve's vector operations on the CPU (`cg.rs` calls them; they
//! are not kernels of their own): dot products in a fixed order and the per-iteration
//! updates, over the node vectors seen as flat `f64` slices, in loops that vectorise
//! (AVX2 where the processor has it: the same IEEE operations in the same order, so the
//! same bits on every processor).
//!
//! A dot product sums `CHUNK`-node pieces in sequence, each piece in four interleaved
//! partial sums (element `k` into sum `k mod 4`, then `(s0 + s1) + (s2 + s3)`): the order
//! is fixed by the vector lengths alone, never by the thread count, and four independent
//! sums let the additions overlap instead of waiting on one another.

use rayon::prelude::*;

use crate::cpu::simd::avx2_dispatch;
use crate::cpu::{CHUNK, Vec3};

/// Flat elements per piece of a dot product.
const PIECE: usize = 3 * CHUNK;

avx2_dispatch! {
    /// `a . b` of one piece.
    fn piece_dot(a: &[f64], b: &[f64]) -> f64 {
        dot4(a, b)
    }
}

/// `a . b` of one piece, in four interleaved sums.
#[inline(always)]
fn dot4(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut s = [0.0f64; 4];
    let (ac, bc) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ar, br) = (ac.remainder(), bc.remainder());
    for (x, y) in ac.zip(bc) {
        for l in 0..4 {
            s[l] += x[l] * y[l];
        }
    }
    for (l, (x, y)) in ar.iter().zip(br).enumerate() {
        s[l] += x * y;
    }
    (s[0] + s[1]) + (s[2] + s[3])
}

/// `a . b` over whole node vectors in the module's fixed order; the pieces in parallel
/// when `par` (the same result).
pub(crate) fn fixed_dot(a: &[Vec3], b: &[Vec3], par: bool) -> f64 {
    let (a, b) = (a.as_flattened(), b.as_flattened());
    if par {
        let parts: Vec<f64> = a
            .par_chunks(PIECE)
            .zip(b.par_chunks(PIECE))
            .map(|(x, y)| piece_dot(x, y))
            .collect();
        parts.iter().sum()
    } else {
        a.chunks(PIECE)
            .zip(b.chunks(PIECE))
            .map(|(x, y)| piece_dot(x, y))
            .sum()
    }
}

/// One iteration's update of the solve, piece by piece: on the free elements (`free`
/// 1, else 0) `x += alpha p` and `r -= alpha q` (`q = A p`), then `z = inv r`; returns
/// the new `r . r` and `r . z`, each in the module's order. Constrained elements keep
/// `x` and have `r` zero (`r` must be zero there on entry, as the solve's start leaves
/// it).
#[allow(clippy::too_many_arguments)]
pub(crate) fn update_precondition(
    x: &mut [Vec3],
    r: &mut [Vec3],
    z: &mut [Vec3],
    p: &[Vec3],
    q: &[Vec3],
    inv: &[Vec3],
    free: &[f64],
    alpha: f64,
    par: bool,
) -> (f64, f64) {
    let (x, r, z) = (
        x.as_flattened_mut(),
        r.as_flattened_mut(),
        z.as_flattened_mut(),
    );
    let (p, q, inv) = (p.as_flattened(), q.as_flattened(), inv.as_flattened());
    let one = |k: usize, x: &mut [f64], r: &mut [f64], z: &mut [f64]| {
        let (lo, n) = (k * PIECE, x.len());
        let (p, q) = (&p[lo..lo + n], &q[lo..lo + n]);
        update_piece(x, r, z, p, q, &inv[lo..lo + n], &free[lo..lo + n], alpha)
    };
    let parts: Vec<(f64, f64)> = if par {
        x.par_chunks_mut(PIECE)
            .zip(r.par_chunks_mut(PIECE))
            .zip(z.par_chunks_mut(PIECE))
            .enumerate()
            .map(|(k, ((x, r), z))| one(k, x, r, z))
            .collect()
    } else {
        x.chunks_mut(PIECE)
            .zip(r.chunks_mut(PIECE))
            .zip(z.chunks_mut(PIECE))
            .enumerate()
            .map(|(k, ((x, r), z))| one(k, x, r, z))
            .collect()
    };
    (
        parts.iter().map(|s| s.0).sum(),
        parts.iter().map(|s| s.1).sum(),
    )
}

avx2_dispatch! {
    /// [`update_precondition`] on one piece.
    fn update_piece(
        x: &mut [f64],
        r: &mut [f64],
        z: &mut [f64],
        p: &[f64],
        q: &[f64],
        inv: &[f64],
        free: &[f64],
        alpha: f64,
    ) -> (f64, f64) {
        let n = x.len();
        let (r, z, p, q) = (&mut r[..n], &mut z[..n], &p[..n], &q[..n]);
        let (inv, free) = (&inv[..n], &free[..n]);
        for j in 0..n {
            // Constrained elements by a factor 0, not a branch (a conditional store
            // compiles to masked stores, slow on some processors): on free ones the
            // factor 1 leaves the bits; constrained ones keep `x` (plus 0) and a zero `r`
            // (which is zero there from the start).
            x[j] += (p[j] * alpha) * free[j];
            r[j] = (r[j] - q[j] * alpha) * free[j];
            z[j] = inv[j] * r[j];
        }
        (dot4(r, r), dot4(r, z))
    }
}

avx2_dispatch! {
    /// `p = z + beta p`.
    pub(crate) fn direction(p: &mut [Vec3], z: &[Vec3], beta: f64) {
        let (p, z) = (p.as_flattened_mut(), z.as_flattened());
        let z = &z[..p.len()];
        for j in 0..p.len() {
            p[j] = z[j] + p[j] * beta;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vectors(n: usize, seed: u64) -> Vec<Vec3> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                std::array::from_fn(|_| {
                    s ^= s << 13;
                    s ^= s >> 7;
                    s ^= s << 17;
                    (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
                })
            })
            .collect()
    }

    /// The fixed order: the same bits in parallel and serially, and the sum to within
    /// roundings of an exact (compensated) one, on lengths around the piece size.
    #[test]
    fn fixed_dot_is_the_same_in_parallel_and_accurate() {
        for n in [0, 1, 5, CHUNK - 1, CHUNK, CHUNK + 3, 3 * CHUNK + 7] {
            let (a, b) = (vectors(n, 1 + n as u64), vectors(n, 99 + n as u64));
            let (s, p) = (fixed_dot(&a, &b, false), fixed_dot(&a, &b, true));
            assert_eq!(s.to_bits(), p.to_bits(), "n = {n}");
            // Kahan's sum as the reference.
            let (mut sum, mut c) = (0.0f64, 0.0f64);
            for (x, y) in a.as_flattened().iter().zip(b.as_flattened()) {
                let t = x * y - c;
                let u = sum + t;
                c = (u - sum) - t;
                sum = u;
            }
            let mag: f64 = a
                .as_flattened()
                .iter()
                .zip(b.as_flattened())
                .map(|(x, y)| (x * y).abs())
                .sum();
            assert!(
                (s - sum).abs() <= 1e-14 * mag.max(1e-300),
                "n = {n}: {s} vs {sum}"
            );
        }
    }

    /// The update changes only free elements, and its sums are `r . r` and `r . z` of its
    /// result.
    #[test]
    fn update_keeps_constrained_elements_and_returns_its_dots() {
        let n = CHUNK + 11;
        let (mut x, mut r) = (vectors(n, 3), vectors(n, 4));
        let (p, q, inv) = (vectors(n, 5), vectors(n, 6), vectors(n, 7));
        let free: Vec<f64> = (0..3 * n)
            .map(|k| ((k / 3) % 5 != 0) as u8 as f64)
            .collect();
        for (k, f) in free.iter().enumerate() {
            if *f == 0.0 {
                r[k / 3][k % 3] = 0.0;
            }
        }
        let (x0, r0) = (x.clone(), r.clone());
        let mut z = vec![[0.0; 3]; n];
        let (rr, rz) =
            update_precondition(&mut x, &mut r, &mut z, &p, &q, &inv, &free, 0.37, false);
        for i in 0..n {
            for e in 0..3 {
                if free[3 * i + e] == 0.0 {
                    assert_eq!(x[i][e], x0[i][e]);
                    assert_eq!(r[i][e], r0[i][e]);
                } else {
                    assert_eq!(x[i][e], x0[i][e] + p[i][e] * 0.37);
                    assert_eq!(r[i][e], r0[i][e] - q[i][e] * 0.37);
                }
                assert_eq!(z[i][e], inv[i][e] * r[i][e]);
            }
        }
        assert_eq!(rr.to_bits(), fixed_dot(&r, &r, false).to_bits());
        assert_eq!(rz.to_bits(), fixed_dot(&r, &z, false).to_bits());
    }
}
