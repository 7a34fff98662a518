#!/usr/bin/env python3
"""The explicit step against peers: rheotouch's CPU path beside Numba (parallel)
and Taichi's CPU backend on the same 26-neighbour lattice, interleaved round by round.

Each peer runs the explicit step rheotouch runs (PAPER.md's three-element link with the
exact Voigt update, then symplectic Euler): a link pass over the 13 forward offsets (the
link from node a to a + delta: its vector, length, length rate, the Voigt extension's
exact update and the tension as a force on end a, f32), then a node pass that gathers per
node the forward links' forces minus the backward ones and moves the node. rheotouch's
row is `rheotouch bench --backend cpu --json` (f64). Peers are not installed by the
project: run this with a Python that has numba and taichi (`pip install numba taichi`).

    python3 scripts/peers.py [--points 32] [--rounds 3] [--seconds 1] [--bin target/release/rheotouch]
                             [--baseline OTHER_BUILD]

Prints one JSON object per row (round, peer, steps per second) and a summary: the median
of the rounds per peer and rheotouch's ratio to the best peer.
"""

import argparse
import json
import statistics
import subprocess
import sys
import time

import numpy as np

# The 13 forward offsets of the full (26) neighbourhood (their order does not matter for
# the timing); each is a link from a to a + (dx, dy, dz).
OFFSETS = [
    (dx, dy, dz)
    for dz in (-1, 0, 1)
    for dy in (-1, 0, 1)
    for dx in (-1, 0, 1)
    if (dz, dy, dx) > (0, 0, 0)
]
assert len(OFFSETS) == 13

H = 1e-5  # s, the bench scene's step
X_LOSS, X_RATE, T_RATE, T_EXT = 1e-3, 1e-5, 0.2, 40.0  # per-step Voigt update, N*s/m, N/m


def lattice(p):
    """Node count, per-offset index deltas and rest vectors (m), and per offset and node
    whether the link exists (1) or not (0)."""
    n = p**3
    h = 0.1 / (p - 1)
    idx = np.arange(n)
    x, y, z = idx % p, (idx // p) % p, idx // (p * p)
    deltas = np.array([dx + p * (dy + p * dz) for dx, dy, dz in OFFSETS], dtype=np.int64)
    rest = np.array([[dx * h, dy * h, dz * h] for dx, dy, dz in OFFSETS], dtype=np.float32)
    mask = np.zeros((13, n), dtype=np.float32)
    for o, (dx, dy, dz) in enumerate(OFFSETS):
        ok = (x + dx >= 0) & (x + dx < p) & (y + dy >= 0) & (y + dy < p) & (z + dz >= 0) & (z + dz < p)
        mask[o] = ok
    return n, deltas, rest, mask


def numba_peer(p):
    import numba

    n, deltas, rest, mask = lattice(p)

    @numba.njit(parallel=True, fastmath=False)
    def links(u, v, ext, f, deltas, rest, mask):
        for a in numba.prange(u.shape[0]):
            for o in range(13):
                if mask[o, a] == 0.0:
                    continue
                b = a + deltas[o]
                ex = rest[o, 0] + (u[b, 0] - u[a, 0])
                ey = rest[o, 1] + (u[b, 1] - u[a, 1])
                ez = rest[o, 2] + (u[b, 2] - u[a, 2])
                inv = np.float32(1.0) / np.sqrt(ex * ex + ey * ey + ez * ez)
                ldot = ((v[b, 0] - v[a, 0]) * ex + (v[b, 1] - v[a, 1]) * ey + (v[b, 2] - v[a, 2]) * ez) * inv
                x = ext[o, a] - np.float32(X_LOSS) * ext[o, a] + np.float32(X_RATE) * ldot
                ext[o, a] = x
                t = (np.float32(T_RATE) * ldot + np.float32(T_EXT) * x) * inv
                f[o, a, 0] = t * ex
                f[o, a, 1] = t * ey
                f[o, a, 2] = t * ez

    @numba.njit(parallel=True, fastmath=False)
    def nodes(u, v, f, deltas, mask, inv_m, h):
        for i in numba.prange(u.shape[0]):
            fx = np.float32(0.0)
            fy = np.float32(0.0)
            fz = np.float32(0.0)
            for o in range(13):
                if mask[o, i] != 0.0:
                    fx += f[o, i, 0]
                    fy += f[o, i, 1]
                    fz += f[o, i, 2]
                j = i - deltas[o]
                if 0 <= j < u.shape[0] and mask[o, j] != 0.0:
                    fx -= f[o, j, 0]
                    fy -= f[o, j, 1]
                    fz -= f[o, j, 2]
            v[i, 0] += h * fx * inv_m
            v[i, 1] += h * fy * inv_m
            v[i, 2] += h * fz * inv_m
            u[i, 0] += h * v[i, 0]
            u[i, 1] += h * v[i, 1]
            u[i, 2] += h * v[i, 2]

    rng = np.random.default_rng(1)
    u = (rng.standard_normal((n, 3)) * 1e-5).astype(np.float32)
    v = np.zeros((n, 3), dtype=np.float32)
    ext = np.zeros((13, n), dtype=np.float32)
    f = np.zeros((13, n, 3), dtype=np.float32)
    inv_m, h = np.float32(1.0 / 1e-3), np.float32(H)

    def step():
        links(u, v, ext, f, deltas, rest, mask)
        nodes(u, v, f, deltas, mask, inv_m, h)

    return step


def taichi_peer(p):
    import taichi as ti

    ti.init(arch=ti.cpu, default_fp=ti.f32, log_level=ti.ERROR)
    n, deltas_np, rest_np, mask_np = lattice(p)
    u = ti.Vector.field(3, ti.f32, shape=n)
    v = ti.Vector.field(3, ti.f32, shape=n)
    ext = ti.field(ti.f32, shape=(13, n))
    f = ti.Vector.field(3, ti.f32, shape=(13, n))
    mask = ti.field(ti.f32, shape=(13, n))
    deltas = ti.field(ti.i32, shape=13)
    rest = ti.Vector.field(3, ti.f32, shape=13)
    rng = np.random.default_rng(1)
    u.from_numpy((rng.standard_normal((n, 3)) * 1e-5).astype(np.float32))
    mask.from_numpy(mask_np)
    deltas.from_numpy(deltas_np.astype(np.int32))
    rest.from_numpy(rest_np)

    @ti.kernel
    def links():
        for a in range(n):
            for o in range(13):
                if mask[o, a] != 0.0:
                    b = a + deltas[o]
                    e = rest[o] + (u[b] - u[a])
                    inv = 1.0 / ti.sqrt(e.dot(e))
                    ldot = (v[b] - v[a]).dot(e) * inv
                    x = ext[o, a] - X_LOSS * ext[o, a] + X_RATE * ldot
                    ext[o, a] = x
                    f[o, a] = (T_RATE * ldot + T_EXT * x) * inv * e

    @ti.kernel
    def nodes():
        for i in range(n):
            acc = ti.Vector([0.0, 0.0, 0.0])
            for o in range(13):
                if mask[o, i] != 0.0:
                    acc += f[o, i]
                j = i - deltas[o]
                if 0 <= j < n:
                    if mask[o, j] != 0.0:
                        acc -= f[o, j]
            v[i] += H * acc * 1e3
            u[i] += H * v[i]

    def step():
        links()
        nodes()
        ti.sync()

    return step


def time_peer(step, seconds):
    for _ in range(3):
        step()
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        step()
        steps += 1
    return steps / (time.perf_counter() - t0)


def rheotouch_row(binary, p, seconds):
    d = p - 1
    out = subprocess.run(
        [binary, "bench", "--divisions", f"{d},{d},{d}", "--backend", "cpu", "--min-time", str(seconds), "--json"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    row = json.loads(out.strip().splitlines()[-1])
    return row["steps_per_s"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=32, help="points per axis (32: the 32^3 lattice)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=1.0, help="least wall time per row, s")
    ap.add_argument("--bin", default="target/release/rheotouch")
    ap.add_argument("--baseline", help="another rheotouch binary timed in the same rounds (to compare builds)")
    a = ap.parse_args()
    if a.points < 2 or a.rounds < 1 or not a.seconds > 0:
        sys.exit("--points must be at least 2, --rounds at least 1, --seconds positive")
    peers = {"numba parallel (f32)": numba_peer(a.points), "taichi cpu (f32)": taichi_peer(a.points)}
    ours = {"rheotouch cpu (f64)": a.bin}
    if a.baseline:
        ours["rheotouch baseline (f64)"] = a.baseline
    rates = {name: [] for name in [*ours, *peers]}
    for r in range(1, a.rounds + 1):
        for name, binary in ours.items():
            rates[name].append(rheotouch_row(binary, a.points, a.seconds))
        for name, step in peers.items():
            rates[name].append(time_peer(step, a.seconds))
        for name, rs in rates.items():
            print(json.dumps({"round": r, "peer": name, "steps_per_s": rs[-1]}))
    med = {name: statistics.median(rs) for name, rs in rates.items()}
    best = max((m, name) for name, m in med.items() if not name.startswith("rheotouch"))
    print(json.dumps({"median_steps_per_s": med, "best_peer": best[1],
                      "rheotouch_over_best_peer": med["rheotouch cpu (f64)"] / best[0]}))


if __name__ == "__main__":
    main()
