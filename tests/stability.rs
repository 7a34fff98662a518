//! Stability and accuracy hard cases, on every backend (`common::variants` and
//! `common::gpu`: the GPU half fails in CI without an adapter): stiff links on light
//! points, steps over the explicit critical step, extreme dampers, and the convergence
//! order of both integrators.

mod common;

use rheotouch::model::stability::{critical_step_s, guard};
use rheotouch::scene::IntegratorKind;
use rheotouch::{CpuStepper, Error, Model, Sample, Scene, Stepper};

/// A 4 cm block on 4 x 4 x 4 cells, held at its base, pressed 2 mm by a plate from above
/// over 0.05 s and held there until 0.15 s.
fn press(k: f64, c1: f64, c2: f64, mass: f64, dt: &str, integrator: &str) -> Scene {
    common::scene(&press_text(k, c1, c2, mass, dt, integrator))
}

/// The text of [`press`].
fn press_text(k: f64, c1: f64, c2: f64, mass: f64, dt: &str, integrator: &str) -> String {
    format!(
        r#"
[object]
size = [0.04, 0.04, 0.04]
divisions = [4, 4, 4]
mass = {mass}
[material]
k = {k}
c1 = {c1}
c2 = {c2}
[[constraint]]
name = "base"
nodes = "-z"
kind = "fixed"
[[tool]]
name = "plate"
shape = {{ kind = "plate", normal = [0.0, 0.0, -1.0] }}
keyframes = [[0.0, 0.0, 0.0, 0.04], [0.05, 0.0, 0.0, 0.038], [0.15, 0.0, 0.0, 0.038]]
penalty = "nodes"
lambda = 2000.0
mu = 0.1
[simulation]
dt = {dt}
duration = 0.15
integrator = "{integrator}"
"#
    )
}

/// Steppers for `scene` on the CPU and, when there is an adapter, the GPU.
fn backends(scene: &Scene) -> Vec<(String, Box<dyn Stepper>)> {
    let model = Model::from_scene(scene).unwrap_or_else(|e| panic!("{e}"));
    let mut out: Vec<(String, Box<dyn Stepper>)> =
        vec![("cpu".into(), Box::new(CpuStepper::new(model.clone())))];
    if let Some(ctx) = common::gpu() {
        let st = rheotouch::gpu::GpuStepper::new(ctx, model).unwrap_or_else(|e| panic!("{e}"));
        out.push(("gpu".into(), Box::new(st)));
    }
    out
}

fn record(scene: &Scene, st: &mut dyn Stepper) -> Result<Vec<Sample>, Error> {
    rheotouch::run::record_samples(scene, st).map(|(s, _)| s)
}

/// The plate's force (z, N) at each sample time, keyed by time in microseconds.
fn plate_force(samples: &[Sample]) -> Vec<(i64, f64)> {
    samples
        .iter()
        .map(|s| ((s.time_s * 1e6).round() as i64, s.tool_force_n[0][2]))
        .collect()
}

/// Root-mean-square difference of `a` from `reference` over the times both have, N.
fn rms_deviation(a: &[(i64, f64)], reference: &[(i64, f64)]) -> f64 {
    let r: std::collections::HashMap<i64, f64> = reference.iter().copied().collect();
    let d: Vec<f64> = a
        .iter()
        .filter_map(|(t, f)| r.get(t).map(|g| (f - g).powi(2)))
        .collect();
    (d.iter().sum::<f64>() / d.len().max(1) as f64).sqrt()
}

/// Largest difference of `a` from `reference` at the times both have, N.
fn max_deviation(a: &[(i64, f64)], reference: &[(i64, f64)]) -> f64 {
    let r: std::collections::HashMap<i64, f64> = reference.iter().copied().collect();
    a.iter()
        .filter_map(|(t, f)| r.get(t).map(|g| (f - g).abs()))
        .fold(0.0, f64::max)
}

fn peak(a: &[(i64, f64)]) -> f64 {
    a.iter().map(|x| x.1.abs()).fold(0.0, f64::max)
}

#[test]
fn stiff_links_on_light_points_at_one_millisecond() {
    // k = 1e6 N/m on 80 mg points: the explicit critical step is about a microsecond.
    let sym = press(1e6, 0.1, 10.0, 0.01, "1e-3", "symplectic");
    let model = Model::from_scene(&sym).unwrap();
    let crit = critical_step_s(&model);
    assert!(crit < 1e-4, "critical step {crit}");
    let warning = guard(&model, sym.simulation.dt).expect("the guard must warn");
    assert!(warning.contains("critical step") && warning.contains("implicit"));
    for (name, mut st) in backends(&sym) {
        match record(&sym, st.as_mut()) {
            Err(Error::Diverged { .. }) => {}
            other => panic!("{name}: symplectic at 1 ms should diverge and be caught: {other:?}"),
        }
    }
    let imp = press(1e6, 0.1, 10.0, 0.01, "1e-3", "implicit");
    assert!(guard(&Model::from_scene(&imp).unwrap(), 1e-3).is_none());
    for (name, mut st) in backends(&imp) {
        let samples = record(&imp, st.as_mut()).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(samples.iter().all(|s| s.is_finite()), "{name}");
        let last = samples.last().unwrap();
        // Bounded: nothing moved further than the plate's 2 mm travel (plus a little).
        assert!(last.max_displacement_m < 3e-3, "{name}: {last:?}");
        // Quasi-static at the end of the press: the base carries the plate's push.
        let end = samples
            .iter()
            .find(|s| (s.time_s - 0.05).abs() < 1e-9)
            .unwrap();
        let (tool, base) = (end.tool_force_n[0][2], end.constraint_force_n[0][2]);
        assert!(tool > 0.1, "{name}: the plate feels {tool} N");
        assert!(
            (tool + base).abs() < 0.05 * tool,
            "{name}: plate {tool} N, base {base} N"
        );
        // On the series damper's time scale a spring this stiff is rigid: the links are
        // dampers C2 and the block flows, so the held force relaxes away.
        let held = last.tool_force_n[0][2];
        assert!(
            held.abs() < 0.01 * tool,
            "{name}: {held} N left of {tool} N"
        );
    }
}

#[test]
fn steps_at_two_and_ten_times_the_critical_step() {
    let material = (100.0, 0.1, 10.0, 0.1);
    let (k, c1, c2, m) = material;
    let crit =
        critical_step_s(&Model::from_scene(&press(k, c1, c2, m, "1e-4", "symplectic")).unwrap());
    // Reference: symplectic, CPU, f64, at a quarter of the critical step, sampled at the
    // coarse runs' sample times (every 10 critical steps).
    let every = 10.0 * crit;
    let with = |dt: f64, integrator: &str| {
        let mut s = press(k, c1, c2, m, &format!("{dt:e}"), integrator);
        s.output.every = Some(every);
        s.validate().unwrap();
        s
    };
    let reference = with(crit / 4.0, "symplectic");
    let mut st = common::stepper(&reference);
    let fref = plate_force(&record(&reference, &mut st).unwrap());
    let fpeak = peak(&fref);
    // RMS bounds at about twice the measured errors (2.35 % and 6.47 % of the 1.653 N peak
    // at 2 and 10 x, CPU and GPU alike); and backward Euler is first order, so 5 times the
    // step gives at most 5 times the error (measured 2.75 times).
    let mut rms_at = Vec::new();
    for (factor, tolerance) in [(2.0, 0.05), (10.0, 0.15)] {
        let sym = with(factor * crit, "symplectic");
        assert!(
            guard(&Model::from_scene(&sym).unwrap(), sym.simulation.dt).is_some(),
            "no warning at {factor} x the critical step"
        );
        for (name, mut st) in backends(&sym) {
            match record(&sym, st.as_mut()) {
                Err(Error::Diverged { .. }) => {}
                // The estimate is an upper bound: a run over it may survive, finite.
                Ok(s) if factor < 5.0 => assert!(s.iter().all(|x| x.is_finite()), "{name}"),
                other => panic!("{name}: symplectic at {factor} x critical: {other:?}"),
            }
        }
        let imp = with(factor * crit, "implicit");
        for (name, mut st) in backends(&imp) {
            let f =
                plate_force(&record(&imp, st.as_mut()).unwrap_or_else(|e| panic!("{name}: {e}")));
            // Backward Euler damps the block's ringing after the plate's impact and stop,
            // which the reference resolves: the largest error sits in those transients, so
            // the bound is on the RMS error.
            let (rms, max) = (rms_deviation(&f, &fref), max_deviation(&f, &fref));
            eprintln!(
                "{name} implicit at {factor} x critical ({:.3e} s): force error RMS {rms:.4} N, \
                 max {max:.4} N, of {fpeak:.4} N",
                factor * crit
            );
            assert!(rms < tolerance * fpeak, "{name}: {rms} N at {factor} x");
            rms_at.push((name, factor, rms));
        }
    }
    for (name, f, rms) in rms_at.iter().filter(|r| r.1 == 10.0) {
        let (_, _, at_2) = rms_at
            .iter()
            .find(|r| r.0 == *name && r.1 == 2.0)
            .expect("both factors ran");
        assert!(
            *rms <= f / 2.0 * at_2,
            "{name}: error {rms} N at {f} x, more than first order from {at_2} N at 2 x"
        );
    }
}

#[test]
fn extreme_dampers_stay_bounded_on_both_integrators() {
    // (c1, c2) N*s/m: near-fluid (c2 ~ 0), almost pure Voigt (c2 huge), c1 ~ 0, c1 huge.
    let cases = [(0.1, 1e-6), (0.1, 1e6), (1e-6, 10.0), (1e4, 10.0)];
    let mut hold = Vec::new();
    for (c1, c2) in cases.iter().copied().chain([(0.1, 10.0)]) {
        let mut ratios = Vec::new();
        for integrator in ["symplectic", "implicit"] {
            // Symplectic takes the substeps the guard picks; implicit takes 1 ms steps.
            let text = press_text(100.0, c1, c2, 0.1, "1e-3", integrator)
                .replace("[simulation]\n", "[simulation]\nsubsteps = \"auto\"\n");
            let s = Scene::from_toml_str(&text, "t").unwrap_or_else(|e| panic!("{e}"));
            if integrator == "implicit" {
                assert_eq!(rheotouch::Model::from_scene(&s).unwrap().substeps, 1);
            }
            for (name, mut st) in backends(&s) {
                let samples = record(&s, st.as_mut())
                    .unwrap_or_else(|e| panic!("{name} {integrator} c1 {c1} c2 {c2}: {e}"));
                assert!(samples.iter().all(|x| x.is_finite()));
                let f = plate_force(&samples);
                let at = |t: i64| f.iter().find(|x| x.0 == t).unwrap().1;
                let last = samples.last().unwrap();
                // Bounded by the object's size (a near-fluid one lets the pushed nodes
                // drift on through it).
                assert!(
                    last.max_displacement_m < 0.04,
                    "{name} {integrator}: {last:?}"
                );
                ratios.push((at(50_000), at(150_000)));
            }
        }
        hold.push(((c1, c2), ratios));
    }
    let normal = &hold[4].1;
    for ((c1, c2), r) in &hold {
        eprintln!("c1 {c1} c2 {c2}: plate force at 0.05 s and 0.15 s per run: {r:?}");
    }
    for (i, &(f05, f15)) in normal.iter().enumerate() {
        // The usual material relaxes through its series damper during the hold ...
        assert!(f15 < 0.5 * f05, "run {i}: {f05} -> {f15}");
        // ... a near-fluid one hardly resists at all ...
        let (fl05, _) = hold[0].1[i];
        assert!(
            fl05.abs() < 0.05 * f05,
            "near-fluid run {i}: {fl05} vs {f05}"
        );
        // ... and an almost pure Voigt solid keeps its force.
        let (v05, v15) = hold[1].1[i];
        assert!(
            v15 > 0.95 * v05 && v05 > 0.0,
            "Voigt run {i}: {v05} -> {v15}"
        );
    }
}

#[test]
fn both_integrators_converge_to_the_same_answer_at_first_order() {
    // The block's top face is driven down 1 mm over 20 ms and held; the base reaction
    // (N) is compared at every 2 ms with a symplectic run at a 64th of the coarsest step.
    let scene = |dt: f64, integrator: &str| {
        common::scene(&format!(
            r#"
[object]
size = [0.04, 0.04, 0.04]
divisions = [4, 4, 4]
mass = 0.1
[material]
k = 100.0
c1 = 0.1
c2 = 10.0
[[constraint]]
name = "base"
nodes = "-z"
kind = "fixed"
[[constraint]]
name = "top"
nodes = "+z"
kind = "moving"
keyframes = [[0.0, 0.0, 0.0, 0.0], [0.02, 0.0, 0.0, -0.001], [0.04, 0.0, 0.0, -0.001]]
[simulation]
dt = {dt:e}
duration = 0.04
integrator = "{integrator}"
[output]
every = 2e-3
"#
        ))
    };
    let reaction = |s: &Scene, st: &mut dyn Stepper| -> Vec<(i64, f64)> {
        record(s, st)
            .unwrap()
            .iter()
            .map(|x| ((x.time_s * 1e6).round() as i64, x.constraint_force_n[0][2]))
            .collect()
    };
    let coarse = 2e-4;
    let r = scene(coarse / 64.0, "symplectic");
    let fref = reaction(&r, &mut common::stepper(&r));
    let fpeak = peak(&fref);
    for integrator in ["symplectic", "implicit"] {
        let errors: Vec<f64> = [1.0, 2.0, 4.0]
            .iter()
            .map(|d| {
                let s = scene(coarse / d, integrator);
                max_deviation(&reaction(&s, &mut common::stepper(&s)), &fref)
            })
            .collect();
        let orders: Vec<f64> = errors.windows(2).map(|w| (w[0] / w[1]).log2()).collect();
        eprintln!(
            "{integrator}: errors {errors:?} N (peak {fpeak:.3} N) at dt {coarse:e}, /2, /4: orders {orders:.2?}"
        );
        // First order, both (the reference's own error is 1/64 of the coarsest run's).
        for p in &orders {
            assert!((0.8..1.3).contains(p), "{integrator}: order {p}");
        }
        assert!(errors[2] < 0.01 * fpeak, "{integrator}: {errors:?}");
    }
    // The GPU's implicit run agrees with the CPU's at the finest step.
    if let Some(ctx) = common::gpu() {
        let s = scene(coarse / 4.0, "implicit");
        let cpu = reaction(&s, &mut common::stepper(&s));
        let mut g = rheotouch::gpu::GpuStepper::new(ctx, Model::from_scene(&s).unwrap()).unwrap();
        let gpu = reaction(&s, &mut g);
        let d = max_deviation(&gpu, &cpu);
        assert!(d < 1e-3 * fpeak, "GPU vs CPU implicit: {d} N of {fpeak} N");
    }
}

#[test]
fn implicit_settings_are_validated() {
    let text = press_text(100.0, 0.1, 10.0, 0.1, "1e-3", "implicit");
    for (extra, key) in [
        ("tolerance = 0.0\n", "simulation.tolerance"),
        ("tolerance = 2.0\n", "simulation.tolerance"),
        ("max_iterations = 0\n", "simulation.max_iterations"),
    ] {
        let t = text.replace("[simulation]\n", &format!("[simulation]\n{extra}"));
        let e = Scene::from_toml_str(&t, "t").unwrap_err().to_string();
        assert!(e.contains(key), "{e}");
    }
    let t = text.replace("integrator = \"implicit\"", "integrator = \"rk4\"");
    let e = Scene::from_toml_str(&t, "t").unwrap_err().to_string();
    assert!(e.contains("integrator") && e.contains("symplectic"), "{e}");
    // An iteration cap that is too small still gives a bounded (if less accurate) step.
    let t = text.replace("[simulation]\n", "[simulation]\nmax_iterations = 2\n");
    let s = Scene::from_toml_str(&t, "t").unwrap();
    assert_eq!(s.simulation.integrator, IntegratorKind::Implicit);
    let mut st = common::stepper(&s);
    let samples = record(&s, &mut st).unwrap();
    assert!(samples.iter().all(|x| x.is_finite()));
    let stats = st.solve_stats().unwrap();
    assert!(
        stats.unconverged_steps > 0 && stats.iterations <= 2,
        "{stats:?}"
    );
}
