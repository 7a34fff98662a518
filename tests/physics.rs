//! Gravity, floor, plate and moduli: small cases with known answers.

mod common;

use common::{scene, stepper};
use rheotouch::{Model, Scene, Stepper};

/// A free lattice under gravity: every node feels only `m g` (the links stay at rest), so
/// symplectic Euler gives `z_n = -g h^2 n (n + 1) / 2` exactly.
#[test]
fn free_fall_is_exact() {
    let s = scene(
        r#"
        [object]
        size = [0.02, 0.02, 0.02]
        divisions = [2, 2, 2]
        mass = 0.1
        [material]
        k = 10.0
        c1 = 0.1
        c2 = 1.0
        [simulation]
        dt = 1e-3
        duration = 1.0
        gravity = [0.0, 0.0, -9.81]
        "#,
    );
    let mut st = stepper(&s);
    st.advance(100).unwrap();
    let exact = -9.81 * 1e-6 * 100.0 * 101.0 / 2.0;
    for u in st.displacements_m() {
        assert!(
            (u[2] - exact).abs() <= 1e-12 * exact.abs(),
            "{} vs {exact}",
            u[2]
        );
        assert_eq!((u[0], u[1]), (0.0, 0.0));
    }
}

/// Two points on a floor under gravity settle at the penalty's static depth `m g / (w
/// lambda)`, `w = 1/2` each: with cell weights a node's penalty is its share of the
/// boundary (the one 5 cm cell's two ends hold half of it each).
#[test]
fn floor_holds_the_weight() {
    let s = scene(
        r#"
        [object]
        size = [0.05, 0.0, 0.0]
        divisions = [1, 0, 0]
        mass = 0.02
        [material]
        k = 10.0
        c1 = 0.1
        c2 = 1.0
        [floor]
        point = [0.0, 0.0, 0.0]
        lambda = 500.0
        mu = 0.5
        [simulation]
        dt = 1e-4
        duration = 2.0
        gravity = true
        "#,
    );
    let mut st = stepper(&s);
    st.advance(20_000).unwrap();
    let depth = 0.01 * 9.81 / (0.5 * 500.0);
    let vel = st.velocities_m_s().unwrap();
    for (u, v) in st.displacements_m().iter().zip(vel) {
        assert!(
            (u[2] + depth).abs() < 1e-9,
            "settled at {} m, expected {} m",
            u[2],
            -depth
        );
        assert!(v[2].abs() < 1e-9);
        assert_eq!(
            u[0], 0.0,
            "the floor is friction-free and pushes only along its normal"
        );
    }
}

/// A plate pressed onto a single point held by a fixed constraint: the tool reads
/// `lambda * depth` back, the constraint carries it, and the penetration is reported.
#[test]
fn plate_penalty_on_a_held_point() {
    let s = scene(
        r#"
        [object]
        size = [0.0, 0.0, 0.0]
        divisions = [0, 0, 0]
        mass = 0.01
        [material]
        k = 10.0
        c1 = 0.1
        c2 = 1.0
        [[constraint]]
        name = "pin"
        nodes = "all"
        kind = "fixed"
        [[tool]]
        name = "plate"
        shape = { kind = "plate", normal = [0.0, 0.0, -2.0] }
        keyframes = [[0.0, 0.0, 0.0, 0.01], [1.0, 0.0, 0.0, -0.002]]
        penalty = "nodes"
        lambda = 300.0
        mu = 2.0
        [simulation]
        dt = 1e-3
        duration = 1.0
        "#,
    );
    let mut st = stepper(&s);
    st.advance(1001).unwrap();
    let smp = st.sample().unwrap();
    assert!((smp.tool_penetration[0] - 0.002).abs() < 1e-12);
    // Plate at rest after t = 1 (the sample at 1.001 s sees the still step): only the
    // spring part; it is pushed back up (+z).
    assert!(
        (smp.tool_force_n[0][2] - 300.0 * 0.002).abs() < 1e-9,
        "{:?}",
        smp.tool_force_n
    );
    assert!((smp.constraint_force_n[0][2] + 300.0 * 0.002).abs() < 1e-9);
    // While moving at 12 mm/s the damper adds mu * v.
    let mut st = stepper(&s);
    st.advance(900).unwrap();
    let smp = st.sample().unwrap();
    let depth = 0.012 * 0.9 - 0.01;
    let expected = 300.0 * depth + 2.0 * 0.012;
    assert!(
        (smp.tool_force_n[0][2] - expected).abs() < 1e-9,
        "{:?} vs {expected}",
        smp.tool_force_n
    );
}

/// Quasi-static stretch of a cube between a fixed and a moving face, material given as
/// moduli: the reaction converges as the lattice is refined. With the same per-link k
/// instead, the object stiffens in proportion to the divisions.
fn stretch_reaction(n: u64, moduli: bool) -> f64 {
    let material = if moduli {
        "young = 1.0e4\neta1 = 10.0\neta2 = 1.0e6".to_string()
    } else {
        "k = 20.0\nc1 = 0.02\nc2 = 2000.0".to_string()
    };
    let s = scene(&format!(
        r#"
        [object]
        size = [0.04, 0.04, 0.04]
        divisions = [{n}, {n}, {n}]
        mass = 0.064
        mass_distribution = "volume"
        [material]
        {material}
        [[constraint]]
        name = "fixed"
        nodes = "-x"
        kind = "fixed"
        [[constraint]]
        name = "pull"
        nodes = "+x"
        kind = "moving"
        keyframes = [[0.0, 0.0, 0.0, 0.0], [0.5, 0.0004, 0.0, 0.0]]
        [simulation]
        dt = 2.5e-5
        duration = 0.5
        "#
    ));
    let mut st = stepper(&s);
    st.advance(20_000).unwrap();
    -st.sample().unwrap().constraint_force_n[1][0]
}

#[test]
fn moduli_converge_under_refinement() {
    let f: Vec<f64> = [2, 4, 8]
        .iter()
        .map(|&n| stretch_reaction(n, true))
        .collect();
    let g: Vec<f64> = [2, 4, 8]
        .iter()
        .map(|&n| stretch_reaction(n, false))
        .collect();
    eprintln!("stretch reaction (N) at n = 2, 4, 8: moduli {f:?}, per-link k {g:?}");
    // Bounds from elasticity: the faces are clamped, so the cube is held between uniaxial
    // stress (free sides: E A strain = 1e4 * 1.6e-3 * 0.01 = 0.16 N; clamping only
    // stiffens) and uniaxial strain (no lateral motion at all: E (1 - nu) / ((1 + nu)
    // (1 - 2 nu)) = 1.2 E for nu = 1/4, the Poisson ratio of a central-force lattice:
    // 0.192 N). Measured 0.2041, 0.1906, 0.1854 N at n = 2, 4, 8 (the coarsest lattice's
    // clamped faces hold most of its links and it overshoots).
    assert!(
        (0.16..0.192).contains(&f[2]),
        "reaction {} N outside uniaxial stress (0.16 N) to uniaxial strain (0.192 N)",
        f[2]
    );
    // Differences shrink at about first order in the spacing (measured ratio 0.45).
    assert!(
        (f[2] - f[1]).abs() < 0.6 * (f[1] - f[0]).abs(),
        "moduli do not converge: {f:?}"
    );
    assert!(
        g[2] / g[0] > 2.0,
        "per-link k should stiffen with refinement: {g:?}"
    );
}

/// The critical-step estimate on a long, nearly undamped chain, where its Gershgorin bound
/// is tight (with volume masses the chain's ends weigh m/2, and the highest mode of such a
/// free chain, alternating +1, -1, has w = 2 sqrt(k/m) exactly): stable just below the
/// estimate, diverging (and caught) just above.
#[test]
fn critical_step_estimate_separates_stable_from_unstable() {
    let chain = |dt: f64| {
        scene(&format!(
            r#"
            [object]
            size = [1.0, 0.0, 0.0]
            divisions = [100, 0, 0]
            mass = 0.1
            [material]
            k = 100.0
            c1 = 1e-4
            c2 = 1e3
            [simulation]
            dt = {dt:e}
            duration = 1.0
            "#
        ))
    };
    let probe = chain(1e-4);
    let hc = rheotouch::model::stability::critical_step_s(&Model::from_scene(&probe).unwrap());
    // 2 / (2 sqrt(k_hf / m)) with k_hf = k (c2 / (c1 + c2))^2 ~ k and m = 1 g.
    assert!(
        (hc / (1.0 / (100.0f64 / 1e-3).sqrt()) - 1.0).abs() < 1e-3,
        "{hc}"
    );
    let run = |dt: f64| {
        let s = chain(dt);
        let mut st = stepper(&s);
        let n = st.model().lattice.node_count();
        let v: Vec<[f64; 3]> = (0..n)
            .map(|i| [1e-3 * if i % 2 == 0 { 1.0 } else { -1.0 }, 0.0, 0.0])
            .collect();
        st.set_state(
            &vec![[0.0; 3]; n],
            &v,
            &vec![0.0; st.model().lattice.slot_count()],
        )
        .unwrap();
        st.advance(2000)
    };
    assert!(
        run(0.95 * hc).is_ok(),
        "unstable below the estimated critical step"
    );
    assert!(
        matches!(run(1.1 * hc), Err(rheotouch::Error::Diverged { .. })),
        "stable above it"
    );
}

#[test]
fn auto_substeps_keep_a_stiff_scene_stable_and_bad_values_are_refused() {
    // Stiff links on light points: dt = 1 ms is far over the critical step.
    let text = |sub: &str| {
        format!(
            r#"
[object]
size = [0.01, 0.01, 0.01]
divisions = [3, 3, 3]
mass = 0.0064
[material]
k = 1000.0
c1 = 0.01
c2 = 100.0
[simulation]
dt = 1e-3
duration = 0.05
substeps = {sub}
gravity = true
[[constraint]]
name = "base"
nodes = "-z"
kind = "fixed"
"#
        )
    };
    let s = common::scene(&text("\"auto\""));
    let model = rheotouch::Model::from_scene(&s).unwrap();
    assert!(model.substeps_auto);
    let crit = rheotouch::model::stability::critical_step_s(&model);
    let n = model.substeps;
    assert!(n > 1 && model.h_s <= 0.9 * crit && s.simulation.dt / (n - 1) as f64 > 0.9 * crit);
    assert_eq!(model.h_s, s.simulation.dt / n as f64);
    let mut st = common::stepper(&s);
    rheotouch::run::record_samples(&s, &mut st).unwrap();
    // The same scene with one substep diverges and is caught.
    let one = common::scene(&text("1"));
    let mut st = common::stepper(&one);
    let e = rheotouch::run::record_samples(&one, &mut st).unwrap_err();
    assert!(matches!(e, rheotouch::Error::Diverged { .. }), "{e}");
    // Anything but a count or "auto" is refused with the key named.
    let e = Scene::from_toml_str(&text("\"fast\""), "t")
        .unwrap_err()
        .to_string();
    assert!(e.contains("substeps") || e.contains("auto"), "{e}");
}
