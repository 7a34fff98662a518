//! Patch tests (the standard check of a discretisation): a block of any resolution, given
//! as moduli, compressed homogeneously between friction-free plates, must carry exactly
//! `A sigma(t)`, where `sigma` is the three-element law with (young, eta1, eta2) in place
//! of (k, c1, c2) driven by the block's strain. With cell-assembled links a homogeneous
//! strain is an exact equilibrium of the lattice at every resolution (docs/model.md), so
//! the test holds for 1 x 1 x 1, 3 x 2 x 2 and 10 x 5 x 7 alike, on every backend and
//! with both integrators. The plates' penalty compliance is taken out by measuring the
//! block's strain where it is: the plates' travel less the face nodes' depth (equal over
//! the face in a homogeneous state), which every sample reports.

mod common;

use rheotouch::Scene;
use rheotouch::model::{LinkCoeffs, LinkParams};

/// Cell edge, m: cubic cells (the neighbourhood factor `beta` is exact for cubes; the
/// non-cubic case is measured in `non_cubic_cells_measure_beta`).
const H: f64 = 0.01;
/// Moduli: Voigt spring (Pa), Voigt damper and series damper (Pa*s).
const YOUNG: f64 = 11e3;
const ETA1: f64 = 5.0;
const ETA2: f64 = 2000.0;
/// Density, kg/m^3: light, so that the block's inertia stays under 1e-4 of the force
/// (the ramp's acceleration times the face's mass, against the stress).
const DENSITY: f64 = 30.0;
/// Compressions: one where the links' geometry is linear to 1e-5 (the force then follows
/// the linear law; f64 only, as f32 holds a length change of 1e-5 of a link to about 1 %),
/// and the issue's 1 %, where the lattice's finite-strain response (a diagonal link's
/// length and direction are second order in the strain) softens the force by 0.88 times
/// the strain: the same at every resolution, on every backend.
const SMALL_STRAIN: f64 = 1e-5;
const STRAIN: f64 = 0.01;
/// Loading time (a smooth ramp, so that inertia stays negligible) and hold, s.
const LOAD_S: f64 = 0.2;
const HOLD_S: f64 = 0.1;
/// Penalty per area of the plates, N/m^3 and N*s/m^3 (5 times the default scene's 2000 N/m
/// per 1 cm^2 cell face, so that the plates' compliance, which the strain measurement takes
/// out, changes the strain of the shortest block by under 3 %; and its 1 N*s/m).
const LAMBDA_PER_AREA: f64 = 1e8;
const MU_PER_AREA: f64 = 1e4;

/// The plates' keyframes: a smooth ramp of the nominal strain (speed `1 - cos`, so the
/// acceleration starts and ends at zero and excites no ringing), sampled every 1 ms (the
/// keyframes are linear in between), then held.
fn keyframes(left: bool, length: f64, strain: f64, axis: usize) -> String {
    let travel = 0.5 * strain * length;
    let mut k = Vec::new();
    let steps = 200;
    for j in 0..=steps {
        let t = LOAD_S * j as f64 / steps as f64;
        let tau = std::f64::consts::TAU * t / LOAD_S;
        let d = travel * (t / LOAD_S - tau.sin() / std::f64::consts::TAU);
        let x = if left { d } else { length - d };
        k.push(format!("[{t}, {}]", point(x, axis)));
    }
    let x = if left { travel } else { length - travel };
    k.push(format!("[{}, {}]", LOAD_S + HOLD_S, point(x, axis)));
    k.join(", ")
}

/// A point on a plate across `axis` at coordinate `x` (m), as keyframe text.
fn point(x: f64, axis: usize) -> String {
    let p: [f64; 3] = std::array::from_fn(|a| if a == axis { x } else { 0.0 });
    format!("{}, {}, {}", p[0], p[1], p[2])
}

/// A block of `divisions` cells of `cell` m compressed along x.
fn patch_scene(divisions: [u64; 3], cell: [f64; 3], strain: f64) -> Scene {
    patch_scene_along(divisions, cell, strain, 0)
}

/// A block of `divisions` cells of `cell` m compressed along `axis`.
fn patch_scene_along(divisions: [u64; 3], cell: [f64; 3], strain: f64, axis: usize) -> Scene {
    let size: [f64; 3] = std::array::from_fn(|a| divisions[a] as f64 * cell[a]);
    let face = cell[(axis + 1) % 3] * cell[(axis + 2) % 3];
    let normal = point(1.0, axis);
    let back = point(-1.0, axis);
    let (lambda, mu) = (LAMBDA_PER_AREA * face, MU_PER_AREA * face);
    let text = format!(
        r#"
[object]
size = [{}, {}, {}]
divisions = [{}, {}, {}]
mass = {}
[material]
young = {YOUNG}
eta1 = {ETA1}
eta2 = {ETA2}
[[tool]]
name = "left"
shape = {{ kind = "plate", normal = [{normal}] }}
keyframes = [{}]
penalty = "nodes"
lambda = {lambda}
mu = {mu}
[[tool]]
name = "right"
shape = {{ kind = "plate", normal = [{back}] }}
keyframes = [{}]
penalty = "nodes"
lambda = {lambda}
mu = {mu}
[simulation]
dt = 1e-4
substeps = "auto"
max_iterations = 40
duration = {}
[output]
every = 1e-3
"#,
        size[0],
        size[1],
        size[2],
        divisions[0],
        divisions[1],
        divisions[2],
        DENSITY * size[0] * size[1] * size[2],
        keyframes(true, size[axis], strain, axis),
        keyframes(false, size[axis], strain, axis),
        LOAD_S + HOLD_S,
    );
    common::scene(&text)
}

/// A run's left-plate force (N, the object's push on it along -x) and the three-element
/// law's `A sigma(t)` on the block's measured strain (N), per sample.
struct PatchRun {
    force: Vec<f64>,
    expected: Vec<f64>,
}

impl PatchRun {
    fn peak(&self) -> f64 {
        self.expected.iter().copied().fold(0.0, f64::max)
    }

    /// The largest difference from `A sigma(t)`, relative to its peak.
    fn error(&self) -> f64 {
        let worst = self
            .force
            .iter()
            .zip(&self.expected)
            .fold(0.0f64, |w, (f, e)| w.max((f - e).abs()));
        worst / self.peak()
    }

    /// Per sample the departure from `A sigma(t)`, relative to the peak.
    fn departure(&self) -> Vec<f64> {
        let p = self.peak();
        self.force
            .iter()
            .zip(&self.expected)
            .map(|(f, e)| (f - e) / p)
            .collect()
    }

    /// The largest difference between this run's departure from the law and another's
    /// (blocks of different sizes: each relative to its own peak).
    fn difference(&self, other: &PatchRun) -> f64 {
        self.departure()
            .iter()
            .zip(other.departure())
            .fold(0.0f64, |w, (a, b)| w.max((a - b).abs()))
    }
}

fn patch_run(scene: &Scene, st: &mut dyn rheotouch::Stepper) -> PatchRun {
    patch_run_along(scene, st, 0)
}

fn patch_run_along(scene: &Scene, st: &mut dyn rheotouch::Stepper, axis: usize) -> PatchRun {
    let (samples, _) = rheotouch::run::record_samples(scene, st).unwrap_or_else(|e| panic!("{e}"));
    let model = st.model().clone();
    let size = model.lattice.rest_m.last().copied().unwrap();
    // The block's strain at each sample: the plates' travel less the face nodes' depth
    // (equal over a face in a homogeneous state).
    let strain: Vec<(f64, f64)> = samples
        .iter()
        .map(|s| {
            let l = model.plates[0].track.at(s.time_s)[axis];
            let r = model.plates[1].track.at(s.time_s)[axis];
            let gap = (r + s.tool_penetration[1]) - (l - s.tool_penetration[0]);
            (s.time_s, 1.0 - gap / size[axis])
        })
        .collect();
    // The three-element law on the measured strain, exact for a strain linear between
    // samples (x: the Voigt part's strain).
    let law = LinkParams {
        k: YOUNG,
        c1: ETA1,
        c2: ETA2,
    };
    let area = size[(axis + 1) % 3] * size[(axis + 2) % 3];
    let mut x = 0.0;
    let mut expected = vec![0.0];
    for w in strain.windows(2) {
        let h = w[1].0 - w[0].0;
        let rate = (w[1].1 - w[0].1) / h;
        let c = LinkCoeffs::new(&law, h);
        x = c.step(x, rate).1;
        // The stress at the sample's end with the rate of the interval that led to it.
        expected.push(area * (c.t_rate * rate + c.t_ext * x));
    }
    PatchRun {
        force: samples.iter().map(|s| -s.tool_force_n[0][axis]).collect(),
        expected,
    }
}

/// The resolutions of the patch test, cubic cells of [`H`].
const RESOLUTIONS: [[u64; 3]; 3] = [[1, 1, 1], [3, 2, 2], [10, 5, 7]];

/// Every resolution with the symplectic integrator at 0.1 ms and the implicit one at 1 ms,
/// on the CPU and (`gpu`, when there is an adapter) the GPU.
fn all_runs(strain: f64, gpu: bool) -> Vec<(String, PatchRun)> {
    let mut out = Vec::new();
    for div in RESOLUTIONS {
        let scene = patch_scene(div, [H; 3], strain);
        for (name, s, mut st) in common::variants_on(&scene, 10.0, gpu) {
            out.push((format!("{div:?} {name}"), patch_run(&s, st.as_mut())));
        }
    }
    out
}

#[test]
fn a_homogeneous_compression_carries_the_moduli_at_every_resolution() {
    for (name, run) in all_runs(SMALL_STRAIN, false) {
        let err = run.error();
        eprintln!(
            "{SMALL_STRAIN} strain, {name}: peak {:.4e} N, off A sigma(t) by {err:.2e} of it",
            run.peak()
        );
        assert!(err < 1e-3, "{name}: {err:.2e} of the peak {} N", run.peak());
    }
}

#[test]
fn a_one_percent_compression_is_the_same_at_every_resolution() {
    let runs = all_runs(STRAIN, true);
    let (_, one_cell) = &runs[0];
    for (name, run) in &runs {
        let d = one_cell.difference(run);
        eprintln!(
            "{STRAIN} strain, {name}: peak {:.5} N, {d:.2e} of it from one cell, {:.2e} off the \
             linear law",
            run.peak(),
            run.error()
        );
        assert!(
            d < 1e-3,
            "{name}: {d:.2e} of the peak from the one-cell block"
        );
    }
    // What remains against the linear law is the links' geometry, second order in the
    // strain: it scales with the strain (within 10 % from 1e-5 to 1e-2), not a
    // discretisation error.
    let scene = patch_scene([1, 1, 1], [H; 3], SMALL_STRAIN);
    let small = patch_run(&scene, &mut common::stepper(&scene)).error();
    let ratio = one_cell.error() / small;
    eprintln!(
        "geometric softening: {:.2e} at 1 %, {small:.2e} at 1e-5",
        one_cell.error()
    );
    assert!(
        (ratio / (STRAIN / SMALL_STRAIN) - 1.0).abs() < 0.1,
        "the departure from the linear law does not scale with the strain: {ratio}"
    );
}

/// The uniaxial moduli (Pa) of the lattice's elastic tensor for cells `cell` (m) with every
/// link of a full neighbourhood at the spring `k` (N/m): `C_ijkl = (1/V) sum k d_i d_j
/// d_k d_l / L^2` over one node's 13 forward links, inverted in Voigt notation.
fn lattice_moduli(cell: [f64; 3], k: f64) -> [f64; 3] {
    let offsets = rheotouch::model::lattice::forward_offsets(rheotouch::model::Neighbourhood::Full);
    let pairs = [(0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1)];
    let volume = cell[0] * cell[1] * cell[2];
    let mut c = [[0.0f64; 6]; 6];
    for o in offsets {
        let d: [f64; 3] = std::array::from_fn(|a| o[a] as f64 * cell[a]);
        let l2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        for (p, &(i, j)) in pairs.iter().enumerate() {
            for (q, &(m, n)) in pairs.iter().enumerate() {
                c[p][q] += k * d[i] * d[j] * d[m] * d[n] / l2 / volume;
            }
        }
    }
    // The normal block (a central-force lattice's shear block is decoupled from it here:
    // every mixed term vanishes by the offsets' symmetry).
    let m = [
        [c[0][0], c[0][1], c[0][2]],
        [c[1][0], c[1][1], c[1][2]],
        [c[2][0], c[2][1], c[2][2]],
    ];
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    // E_a = 1 / S_aa, S = m^-1: S_aa = cofactor_aa / det.
    let cof = |a: usize| {
        let (b, c2) = ((a + 1) % 3, (a + 2) % 3);
        m[b][b] * m[c2][c2] - m[b][c2] * m[c2][b]
    };
    std::array::from_fn(|a| det / cof(a))
}

/// Non-cubic cells: `beta` is derived for cubes, so the three axial moduli are not `young`.
/// Measured by compressing a block along each axis (CPU, small strain) and checked against
/// the lattice's own elastic tensor within 1e-3: the departure from `young` is the
/// lattice's, not the integration's. The numbers are in docs/model.md.
#[test]
fn non_cubic_cells_measure_beta() {
    let cell: [f64; 3] = [0.01, 0.005, 0.007];
    let h = (cell[0] * cell[1] * cell[2]).powf(1.0 / 3.0);
    let k =
        YOUNG * h / rheotouch::model::neighbourhood_factor(rheotouch::model::Neighbourhood::Full);
    let predicted = lattice_moduli(cell, k);
    // A cube's moduli are young exactly (the tensor check of beta itself).
    let cube = lattice_moduli([H; 3], YOUNG * H / 2.7);
    for e in cube {
        assert!((e / YOUNG - 1.0).abs() < 1e-12, "cubic modulus {e}");
    }
    for (axis, &expected_modulus) in predicted.iter().enumerate() {
        let scene = patch_scene_along([2, 2, 2], cell, SMALL_STRAIN, axis);
        let run = patch_run_along(&scene, &mut common::stepper(&scene), axis);
        // The run's modulus: its force over the linear law's with young, at the peak.
        let (i, _) = run
            .expected
            .iter()
            .enumerate()
            .fold((0, 0.0), |b, (i, &e)| if e > b.1 { (i, e) } else { b });
        let measured = YOUNG * run.force[i] / run.expected[i];
        eprintln!(
            "cells {cell:?} m, along axis {axis}: modulus {measured:.1} Pa = {:.4} young \
             (lattice tensor {:.4})",
            measured / YOUNG,
            expected_modulus / YOUNG
        );
        assert!(
            (measured / expected_modulus - 1.0).abs() < 1e-3,
            "axis {axis}: {measured} Pa against the tensor's {} Pa",
            expected_modulus
        );
    }
}
