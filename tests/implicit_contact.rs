//! A stiff tool inside the implicit step: a sphere (radius 5 mm, 0.5 mm voxels, `mu` 0.5
//! N*s/m) pressed 3 mm into the middle of the default block's top face over 0.3 s and
//! held, the `-z` face fixed, implicit at 1 ms with the f32 solve at a tolerance of 1e-3.
//! With the volume penalty linearised in the system (each pushed node's share of
//! `lambda` times the overlap's footprint along the force, the force's predicted change
//! in the right-hand side) the force holds still during the hold and follows a
//! converged explicit run; with the penalty explicit in the implicit step (before) it
//! chattered on 20 x 10 x 14 (the largest second difference 105 % of the peak during the
//! hold, the peak 1.34 N against 0.245 N). The explicit reference runs at 0.9 of the
//! estimated critical step of the symplectic integrator (or less: a whole number of
//! steps per millisecond).

mod common;

use rheotouch::model::stability;
use rheotouch::{CpuStepper, Model, Scene, record_samples};

fn sphere(divisions: [u64; 3], lambda: f64, integrator: &str, dt: f64) -> Scene {
    let solve = if integrator == "implicit" {
        "solve_precision = \"f32\"\ntolerance = 1e-3"
    } else {
        ""
    };
    common::sphere_press(
        divisions,
        lambda,
        &format!("dt = {dt}\nduration = 0.6\nintegrator = \"{integrator}\"\n{solve}"),
    )
}

/// The sphere's force magnitude at every millisecond, N.
fn forces(s: &Scene) -> Vec<f64> {
    let mut st = CpuStepper::new(Model::from_scene(s).unwrap());
    let (samples, _) = record_samples(s, &mut st).unwrap();
    samples
        .iter()
        .map(|x| {
            let f = x.tool_force_n[0];
            (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt()
        })
        .collect()
}

/// The largest second difference of `f` over samples `range` (1 ms apart), N.
fn chatter(f: &[f64], range: std::ops::Range<usize>) -> f64 {
    range
        .map(|i| (f[i + 1] - 2.0 * f[i] + f[i - 1]).abs())
        .fold(0.0, f64::max)
}

fn check(divisions: [u64; 3], lambda: f64) {
    let implicit = sphere(divisions, lambda, "implicit", 1e-3);
    let model = Model::from_scene(&implicit).unwrap();
    assert_eq!(
        stability::guard(&model, 1e-3),
        None,
        "nothing in this scene stays explicit in the implicit step"
    );
    let probe = Model::from_scene(&sphere(divisions, lambda, "symplectic", 1e-4)).unwrap();
    // A whole number of steps per millisecond, each under 0.9 of the critical step.
    let dt = 1e-3 / (1e-3 / (0.9 * stability::critical_step_s(&probe))).ceil();
    let f = forces(&implicit);
    let r = forces(&sphere(divisions, lambda, "symplectic", dt));
    assert_eq!(f.len(), r.len());
    let peak = r.iter().copied().fold(0.0, f64::max);
    // The hold (after the corner's first 20 ms).
    let hold = chatter(&f, 320..f.len() - 1) / peak;
    let rms = (f.iter().zip(&r).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / f.len() as f64).sqrt()
        / peak;
    eprintln!(
        "{divisions:?}, lambda {lambda:.0e}: reference at {dt:.3e} s peak {peak:.4} N; implicit \
         peak {:.4} N, hold chatter {:.3} % of the peak, {:.2} % RMS off the reference",
        f.iter().copied().fold(0.0, f64::max),
        100.0 * hold,
        100.0 * rms
    );
    assert!(
        hold <= 5e-3,
        "hold chatter {:.3} % of the peak",
        100.0 * hold
    );
    assert!(rms <= 0.02, "{:.2} % RMS off the explicit run", 100.0 * rms);
}

#[test]
fn a_stiff_sphere_on_the_real_time_lattice_holds_still_and_follows_the_explicit_run() {
    for lambda in [1e9, 1e10] {
        check([10, 5, 7], lambda);
    }
}

#[test]
fn a_stiff_sphere_on_a_lattice_twice_as_fine_holds_still_and_follows_the_explicit_run() {
    check([20, 10, 14], 1e9);
}

#[test]
fn sticky_plates_at_1_ms_follow_their_three_substep_run_without_substeps() {
    // scenes/dough.toml (sticky plates, 2000 N/m per node, the volume term at 100 times
    // the links' modulus), implicit at 1 ms, through the loading and into the hold: a
    // sticking node's anchor spring in the system keeps the step stable where its
    // explicit spring set a critical step of 0.49 ms (the scene needed 3 substeps).
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/dough.toml")).unwrap();
    let mut s = Scene::from_toml_str(&text, "dough").unwrap();
    s.simulation.dt = 1e-3;
    s.simulation.duration = 1.5;
    s.simulation.integrator = rheotouch::scene::IntegratorKind::Implicit;
    let model = Model::from_scene(&s).unwrap();
    assert_eq!(stability::guard(&model, 1e-3), None);
    let left = |s: &Scene| -> Vec<f64> {
        let mut st = CpuStepper::new(Model::from_scene(s).unwrap());
        let (samples, _) = record_samples(s, &mut st).unwrap();
        samples.iter().map(|x| x.tool_force_n[0][0].abs()).collect()
    };
    let f = left(&s);
    let mut fine = s.clone();
    fine.simulation.substeps = rheotouch::scene::Substeps::Count(3);
    let r = left(&fine);
    let peak = r.iter().copied().fold(0.0, f64::max);
    let rms = (f.iter().zip(&r).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / f.len() as f64).sqrt()
        / peak;
    eprintln!(
        "dough at 1 ms: {:.3} % RMS off 3 substeps, peak {peak:.3} N",
        100.0 * rms
    );
    assert!(peak > 30.0, "the plates press: {peak} N");
    assert!(rms <= 0.02, "{:.3} % RMS", 100.0 * rms);
}
