//! Conservation laws, rest, and determinism of the CPU reference stepper.

mod common;

use common::{SplitMix, scene, stepper};
use rheotouch::Stepper;

fn free_lattice(dt: f64) -> rheotouch::Scene {
    scene(&format!(
        r#"
        [object]
        size = [0.04, 0.03, 0.03]
        divisions = [4, 3, 3]
        mass = 0.1
        neighbours = "full"
        [material]
        k = 50.0
        c1 = 0.05
        c2 = 5.0
        [simulation]
        dt = {dt:e}
        duration = 1.0
        "#
    ))
}

fn random_velocities(n: usize, amp: f64, seed: u64) -> Vec<[f64; 3]> {
    let mut r = SplitMix(seed);
    (0..n)
        .map(|_| {
            [
                amp * r.next_signed(),
                amp * r.next_signed(),
                amp * r.next_signed(),
            ]
        })
        .collect()
}

#[test]
fn free_lattice_conserves_momentum_and_dissipates_energy() {
    let h = 2e-5;
    let s = free_lattice(h);
    let mut st = stepper(&s);
    let n = st.model().lattice.node_count();
    let mass = st.model().lattice.mass_kg.clone();
    let v0 = random_velocities(n, 0.01, 7);
    let ext0 = vec![0.0; st.model().lattice.slot_count()];
    st.set_state(&vec![[0.0; 3]; n], &v0, &ext0).unwrap();
    let p0 = st.momentum_kg_m_s();
    let scale: f64 = v0
        .iter()
        .zip(&mass)
        .map(|(v, m)| m * (v[0].abs() + v[1].abs() + v[2].abs()))
        .sum();
    let e0 = st.mechanical_energy_j();

    // Energy bound. Symplectic Euler keeps a modified energy H~ = H - (h/2) v.K u + O(h^2)
    // for the linearised undamped system, and |v.K u| <= omega_max H, so
    // H(t) <= H(0) (1 + h omega/2) / (1 - h omega/2); the links' dampers only lower it.
    // omega_max^2 is at most the largest row sum of M^-1 K (Gershgorin): per node
    // 2 sqrt(3) k (sum of its links' cell weights) / m, each link's stiffness being at
    // most w k (the Voigt spring sits behind the series damper). With cell weights and
    // volume masses every node has the same ratio (a corner: 3.25 link weights, 1/8 of an
    // interior node's mass; interior: 26 links).
    let k = st.model().params.k;
    let model = st.model().clone();
    let lat = &model.lattice;
    let f = lat.slots_per_node();
    let omega2 = (0..n)
        .map(|i| {
            let mask = lat.node_mask[i];
            let w: f64 = (0..f)
                .map(|o| {
                    let links = (mask >> o & 1) + (mask >> (f + o) & 1);
                    links as f64
                        * rheotouch::model::weights::share(mask, model.offset_share_bits[o])
                })
                .sum();
            2.0 * 3f64.sqrt() * k * w / mass[i]
        })
        .fold(0.0, f64::max);
    let omega = omega2.sqrt();
    let bound = (1.0 + h * omega / 2.0) / (1.0 - h * omega / 2.0);
    assert!(bound < 1.05, "bound {bound} too loose to mean anything");

    let mut max_ratio = 0.0f64;
    for _ in 0..10_000 {
        st.advance(1).unwrap();
        let p = st.momentum_kg_m_s();
        let dp = ((p[0] - p0[0]).powi(2) + (p[1] - p0[1]).powi(2) + (p[2] - p0[2]).powi(2)).sqrt();
        assert!(
            dp <= 1e-12 * scale,
            "momentum drifted by {dp:e} (scale {scale:e})"
        );
        let ratio = st.mechanical_energy_j() / e0;
        max_ratio = max_ratio.max(ratio);
        assert!(
            ratio <= bound,
            "energy rose to {ratio} x its start, over the bound {bound}"
        );
    }
    let end = st.mechanical_energy_j() / e0;
    eprintln!(
        "energy: max {max_ratio:.6} x start (bound {bound:.4}), end {end:.4} x start after 0.2 s"
    );
    assert!(
        end < 0.9,
        "energy should decay through the dampers, ended at {end} x start"
    );
}

#[test]
fn lattice_at_rest_stays_at_rest() {
    for neighbours in ["axis", "face", "full"] {
        let s = scene(&format!(
            r#"
            [object]
            size = [0.03, 0.02, 0.05]
            divisions = [3, 4, 5]
            mass = 0.2
            neighbours = "{neighbours}"
            mass_distribution = "volume"
            [material]
            k = 100.0
            c1 = 1.0
            c2 = 10.0
            [[constraint]]
            name = "base"
            nodes = "-z"
            kind = "fixed"
            [simulation]
            dt = 1e-4
            duration = 1.0
            "#
        ));
        let mut st = stepper(&s);
        st.advance(2000).unwrap();
        let vel = st.velocities_m_s().unwrap();
        let worst = st
            .displacements_m()
            .iter()
            .flatten()
            .chain(vel.iter().flatten())
            .fold(0.0f64, |a, v| a.max(v.abs()));
        assert!(
            worst <= 1e-15,
            "{neighbours}: the lattice moved by {worst:e}"
        );
        let smp = st.sample().unwrap();
        assert!(smp.constraint_force_n[0].iter().all(|f| f.abs() <= 1e-12));
    }
}

/// Runs a lattice large enough that every kernel takes its parallel path.
fn run_big(threads: usize) -> (Vec<Vec<f64>>, Vec<[f64; 3]>) {
    let s = scene(
        r#"
        [object]
        size = [0.32, 0.24, 0.20]
        divisions = [32, 24, 20]
        mass = 40.0
        [material]
        k = 40.0
        c1 = 0.2
        c2 = 30.0
        [[constraint]]
        name = "base"
        nodes = "-z"
        kind = "fixed"
        [[tool]]
        name = "press"
        shape = { kind = "plate", normal = [0.0, 0.0, -1.0] }
        keyframes = [[0.0, 0.1, 0.1, 0.2], [0.01, 0.1, 0.1, 0.195]]
        penalty = "nodes"
        lambda = 2000.0
        mu = 1.0
        [simulation]
        dt = 1e-4
        duration = 0.01
        gravity = true
        [output]
        every = 1e-3
        "#,
    );
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let mut st = stepper(&s);
        assert!(st.model().lattice.node_count() >= 16384);
        let (samples, _) = rheotouch::run::record_samples(&s, &mut st).unwrap();
        let rows: Vec<Vec<f64>> = samples
            .iter()
            .map(|x| rheotouch::output::csv_out::row(st.model(), x))
            .collect();
        (rows, st.positions_m().unwrap())
    })
}

#[test]
fn bit_identical_for_one_and_many_threads() {
    let (rows1, pos1) = run_big(1);
    let (rows4, pos4) = run_big(4);
    assert!(
        rows1.last().unwrap()[1..].iter().any(|v| *v != 0.0),
        "the test must exercise forces"
    );
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for (a, b) in rows1.iter().zip(&rows4) {
        assert_eq!(
            bits(a),
            bits(b),
            "force rows differ between 1 and 4 threads"
        );
    }
    for (a, b) in pos1.iter().zip(&pos4) {
        assert_eq!(bits(a), bits(b), "positions differ between 1 and 4 threads");
    }
}
