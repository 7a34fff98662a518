//! The CPU's f32 solve (`simulation.solve_precision = "f32"`): the implicit
//! solve's products in f32 on the f64 state. Its rounding (about 1e-7 of the system's
//! terms) is far under the tolerances it accepts (1e-5 and coarser), so what a hand feels
//! must be what the f64 solve at the same tolerance gives: the same deviation from a
//! converged solve, the same iterations, on the paper's experiment and on a stiff hard
//! case; and a tolerance it cannot honour is refused with a message naming both settings.

mod common;

use rheotouch::scene::{IntegratorKind, SolvePrecision};
use rheotouch::{CpuStepper, Model, Scene, Stepper};

/// The first plate's force magnitude (N) every 10 steps up to `end_s`, and the CG
/// iterations per step, of `scene` solved at `tolerance` in `precision`.
fn plate_forces(
    scene: &Scene,
    tolerance: f64,
    precision: SolvePrecision,
    end_s: f64,
) -> (Vec<f64>, f64) {
    let mut sc = scene.clone();
    sc.simulation.integrator = IntegratorKind::Implicit;
    sc.simulation.tolerance = Some(tolerance);
    sc.simulation.solve_precision = precision;
    sc.validate().unwrap_or_else(|e| panic!("{e}"));
    let mut st = CpuStepper::new(Model::from_scene(&sc).unwrap_or_else(|e| panic!("{e}")));
    let mut out = Vec::new();
    while st.time_s() < end_s {
        st.advance_sampled(10).unwrap_or_else(|e| panic!("{e}"));
        for s in st.poll_samples().unwrap() {
            let f = s.tool_force_n[0];
            assert!(f.iter().all(|x| x.is_finite()));
            out.push((f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt());
        }
    }
    let stats = st.solve_stats().unwrap();
    (out, stats.total_iterations as f64 / st.step_count() as f64)
}

/// The largest difference of `a` from `reference`, N.
fn deviation(a: &[f64], reference: &[f64]) -> f64 {
    assert_eq!(a.len(), reference.len());
    a.iter()
        .zip(reference)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// The f32 solve's force deviates from a converged f64 solve (1e-10) by what the f64
/// solve at the same tolerance does, not more, at the haptic tolerance 1e-3 and at 1e-4.
fn same_force_as_the_f64_solve(scene: &Scene, end_s: f64) {
    let (reference, _) = plate_forces(scene, 1e-10, SolvePrecision::F64, end_s);
    let peak = reference.iter().fold(0.0f64, |a, &b| a.max(b));
    assert!(peak > 0.1, "the plate must press: {peak} N");
    for tol in [1e-3, 1e-4] {
        let (f64_run, it64) = plate_forces(scene, tol, SolvePrecision::F64, end_s);
        let (f32_run, it32) = plate_forces(scene, tol, SolvePrecision::F32, end_s);
        let (d64, d32) = (
            deviation(&f64_run, &reference),
            deviation(&f32_run, &reference),
        );
        eprintln!(
            "tolerance {tol:e}: deviation from the converged solve f64 {:.2e}, f32 {:.2e} of {peak:.3} N; \
             iterations per step {it64:.2} and {it32:.2}; f32 from f64 {:.2e}",
            d64 / peak,
            d32 / peak,
            deviation(&f32_run, &f64_run) / peak
        );
        // The tolerance's own deviation, plus f32's floor: its rounding, 1e-7 of the
        // system's terms, ten times over.
        assert!(
            d32 <= 1.5 * d64 + 1e-6 * peak,
            "tolerance {tol:e}: f32 {d32} N, f64 {d64} N"
        );
        assert!(
            (it32 - it64).abs() <= 0.25 * it64,
            "iterations {it32} against {it64}"
        );
    }
}

#[test]
fn f32_solve_gives_the_f64_solves_force_on_the_papers_experiment() {
    // The paper's experiment at 1 ms, through loading into the hold.
    let mut scene = Scene::default_scene();
    scene.simulation.dt = 1e-3;
    same_force_as_the_f64_solve(&scene, 1.2);
}

#[test]
fn f32_solve_gives_the_f64_solves_force_on_stiff_links_with_light_points() {
    // Links a thousand times stiffer than the paper's on points of 1 g: explicit would
    // need a step of microseconds; the implicit system is then stiff (K h^2 / m ~ 1e3).
    let scene = common::scene(
        r#"
[object]
size = [0.04, 0.04, 0.04]
divisions = [4, 4, 4]
mass = 0.125
[material]
k = 1e5
c1 = 1.0
c2 = 100.0
[[constraint]]
name = "base"
nodes = "-z"
kind = "fixed"
[[tool]]
name = "plate"
shape = { kind = "plate", normal = [0.0, 0.0, -1.0] }
keyframes = [[0.0, 0.0, 0.0, 0.04], [0.05, 0.0, 0.0, 0.038], [0.15, 0.0, 0.0, 0.038]]
penalty = "nodes"
lambda = 20000.0
mu = 1.0
[simulation]
dt = 1e-3
duration = 0.15
integrator = "implicit"
tolerance = 1e-3
"#,
    );
    same_force_as_the_f64_solve(&scene, 0.15);
}

#[test]
fn f32_solve_refuses_a_tolerance_it_cannot_honour() {
    let base = "[object]\nsize = [0.04, 0.04, 0.04]\ndivisions = [2, 2, 2]\nmass = 0.1\n\
                [material]\nk = 100.0\nc1 = 0.1\nc2 = 10.0\n\
                [simulation]\ndt = 1e-3\nduration = 0.01\nintegrator = \"implicit\"\n";
    for (extra, words) in [
        // The default tolerance, 1e-6, is under the f32 solve's 1e-5.
        (
            "solve_precision = \"f32\"\n",
            &["simulation.solve_precision", "1e-5", "(the default)"][..],
        ),
        (
            "solve_precision = \"f32\"\ntolerance = 1e-6\n",
            &["simulation.solve_precision", "1e-6"][..],
        ),
        (
            "solve_precision = \"f16\"\n",
            &["solve_precision", "f32"][..],
        ),
    ] {
        let e = Scene::from_toml_str(&format!("{base}{extra}"), "t")
            .unwrap_err()
            .to_string();
        for w in words {
            assert!(e.contains(w), "{extra:?}: {e}");
        }
    }
    let s = Scene::from_toml_str(
        &format!("{base}solve_precision = \"f32\"\ntolerance = 1e-4\n"),
        "t",
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.simulation.solve_precision, SolvePrecision::F32);
    let st = CpuStepper::new(Model::from_scene(&s).unwrap());
    assert!(
        st.backend_name().contains("f32 solve"),
        "{}",
        st.backend_name()
    );
    // A saved scene keeps the f32 solve; the f64 default is not written out.
    let again = Scene::from_toml_str(&s.to_toml(), "t").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(again.simulation.solve_precision, SolvePrecision::F32);
    let d = Scene::from_toml_str(base, "t").unwrap();
    assert_eq!(d.simulation.solve_precision, SolvePrecision::F64);
    assert!(!d.to_toml().contains("solve_precision"), "{}", d.to_toml());
}
