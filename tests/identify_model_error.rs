//! Fits of data the fitted model was not made with. Every other identification test fits
//! data synthesised by the same model, lattice and step it fits with; a real measurement
//! comes from a continuum on a machine that gives way. Here:
//! - a measurement simulated on a lattice twice as fine (20 x 10 x 14, symplectic at
//!   5e-5 s) fitted on the default lattice (10 x 5 x 7, implicit at 1 ms): the moduli come
//!   back within the coarse lattice's own error, and the flags say what the data cannot
//!   give (the stiff plates' `lambda` and `mu`);
//! - a measurement on a testing machine of compliance C (m/N) fitted as if the machine
//!   were rigid: the material comes back, `lambda` comes back as the contact and the
//!   machine in series, and the flag on `lambda` says so; fitted with the compliance
//!   given (`--compliance`), `lambda` is the contact's own.

use rheotouch::Scene;
use rheotouch::identify::fit::{PARAM_NAMES, with_params};
use rheotouch::identify::synth::{SynthOptions, synthesize};
use rheotouch::identify::uncertainty::FlagKind;
use rheotouch::identify::{Fit, FitOptions, Measured, identify, phases};
use rheotouch::scene::IntegratorKind;

/// Standard deviation of the added noise, N.
const SIGMA: f64 = 0.01;
const MASS: usize = 5;
/// How far the start is from the truth: 30-50 % off, in both directions.
const OFF: [f64; 6] = [0.6, 1.4, 1.4, 0.6, 1.5, 1.0];

fn flag(fit: &Fit, i: usize) -> Option<FlagKind> {
    fit.flags.iter().find(|f| f.param == i).map(|f| f.kind)
}

fn fit_from_off(base: &Scene, truth: &[f64; 6], m: &Measured, compliance_m_per_n: f64) -> Fit {
    let guess: [f64; 6] = std::array::from_fn(|i| truth[i] * OFF[i]);
    let start = with_params(base, &guess);
    let ph = phases::from_scene(&start, 3.0).unwrap();
    let fit = identify(
        &start,
        m,
        &ph,
        &FitOptions {
            fixed: vec![MASS],
            compliance_m_per_n,
            ..FitOptions::default()
        },
    )
    .unwrap();
    eprintln!(
        "truth {truth:?}, compliance {compliance_m_per_n} m/N\n  fit {:?}\n  sigma {:?}\n  \
         error {:.4} N (floor {:.4} N), {} simulations, flags {:?}",
        &fit.params[..6],
        &fit.log_sigma[..6],
        fit.mae_overall_n,
        fit.noise_floor_n,
        fit.evaluations,
        fit.flags.iter().map(|f| f.kind).collect::<Vec<_>>()
    );
    fit
}

/// The paper's experiment with the material as moduli (young 10 800 Pa, eta1 54 Pa*s,
/// eta2 8 100 Pa*s: the default's k, c1, c2 on 1 cm links), which keep their meaning
/// under refinement, and the plates' per-node penalty scaled with the face's node
/// spacing squared, so that the penalty per area is the same at every resolution.
fn experiment(divisions: [u64; 3], dt_s: f64, integrator: IntegratorKind) -> (Scene, [f64; 6]) {
    let mut s = Scene::default_scene();
    let refine = divisions[0] as f64 / 10.0;
    s.object.divisions = divisions;
    s.simulation.dt = dt_s;
    s.simulation.duration = 3.0;
    s.simulation.integrator = integrator;
    s.output.every = Some(1e-3);
    let m = &mut s.material;
    (m.k, m.c1, m.c2) = (None, None, None);
    (m.young, m.eta1, m.eta2) = (Some(10_800.0), Some(54.0), Some(8_100.0));
    let per_area = 1.0 / (refine * refine);
    let truth = [
        2000.0 * per_area,
        1.0 * per_area,
        10_800.0,
        54.0,
        8_100.0,
        0.510,
    ];
    (with_params(&s, &truth), truth)
}

#[test]
fn the_default_lattice_fits_the_moduli_of_a_measurement_simulated_twice_as_fine() {
    let (fine, _) = experiment([20, 10, 14], 5e-5, IntegratorKind::Symplectic);
    let (coarse, truth) = experiment([10, 5, 7], 1e-3, IntegratorKind::Implicit);
    let synth = |s: &Scene, noise_n: f64| {
        synthesize(
            s,
            &SynthOptions {
                noise_n,
                seed: 13,
                ..SynthOptions::default()
            },
        )
        .unwrap()
    };
    let m = synth(&fine, SIGMA);
    // The coarse model's own error: its force with the true parameters against the fine
    // lattice's, noise-free: its largest (e, relative to the peak) and its RMS, which must
    // be under the noise for a fit at the noise floor to be possible.
    let clean = synth(&fine, 0.0);
    let model = synth(&coarse, 0.0);
    let peak = clean.force_n.iter().copied().fold(0.0, f64::max);
    let diff: Vec<f64> = clean
        .force_n
        .iter()
        .zip(&model.force_n)
        .map(|(a, b)| a - b)
        .collect();
    let largest = diff.iter().fold(0.0f64, |m, d| m.max(d.abs()));
    let rms = (diff.iter().map(|d| d * d).sum::<f64>() / diff.len() as f64).sqrt();
    eprintln!(
        "coarse against fine at the truth: largest {largest:.2e} N, RMS {rms:.2e} N, peak \
         {peak:.3} N"
    );
    assert!(
        rms < 0.5 * SIGMA,
        "the coarse lattice is {rms} N RMS off the fine one: over the noise, this test no \
         longer tests a fit at the noise floor"
    );
    let e = largest / peak;
    let fit = fit_from_off(&coarse, &truth, &m, 0.0);
    // What the data determine: the modulus and the series viscosity, each within three
    // standard errors plus the coarse lattice's own error (a force off by a fraction e
    // moves a parameter that scales the force by about e).
    for i in [2, 4] {
        let off = (fit.params[i] / truth[i]).ln().abs();
        let bound = 3.0 * fit.log_sigma[i] + e;
        assert!(
            off <= bound && fit.log_sigma[i] < 0.01,
            "{}: {} for {} (log {off:.2e}, bound {bound:.2e}, sigma {:.2e})",
            PARAM_NAMES[i],
            fit.params[i],
            truth[i],
            fit.log_sigma[i]
        );
    }
    // c2 unflagged; k may be flagged as correlated with lambda (measured r = -0.985), and
    // is determined (one sigma under 1 %, asserted above) with lambda at its value.
    assert_eq!(flag(&fit, 4), None, "eta2: {:?}", fit.flags);
    assert!(
        matches!(flag(&fit, 2), None | Some(FlagKind::Correlated(0))),
        "young: {:?}",
        fit.flags
    );
    // eta1 is seen only through the loading's small viscous share: right within its
    // (larger) error bar, or flagged.
    let off = (fit.params[3] / truth[3]).ln().abs();
    assert!(
        off <= 3.0 * fit.log_sigma[3] + e || flag(&fit, 3).is_some(),
        "eta1: {} for {} (sigma {:.2e}), flags {:?}",
        fit.params[3],
        truth[3],
        fit.log_sigma[3],
        fit.flags
    );
    // What they cannot: the plates sink hundredths of a millimetre into the block, so its
    // force hardly depends on their penalty: mu not at all, lambda only to tens of per cent
    // (measured 36 %), each flagged by the data.
    assert_eq!(
        flag(&fit, 1),
        Some(FlagKind::Undetermined),
        "mu: {:?}",
        fit.flags
    );
    assert!(
        matches!(
            flag(&fit, 0),
            Some(FlagKind::Undetermined | FlagKind::Correlated(_))
        ) && fit.log_sigma[0] > 0.1,
        "lambda: sigma {}, {:?}",
        fit.log_sigma[0],
        fit.flags
    );
    // The model's error is under the noise: the fit is at the noise floor.
    assert!(
        fit.mae_overall_n < 1.2 * fit.noise_floor_n,
        "error {} N against a floor of {} N",
        fit.mae_overall_n,
        fit.noise_floor_n
    );
}

/// The coarse experiment of `tests/identify_lm.rs` (4 x 2 x 3 intervals, 0.5 ms steps).
fn coarse() -> Scene {
    let mut s = Scene::default_scene();
    s.object.divisions = [4, 2, 3];
    s.simulation.dt = 5e-4;
    s.simulation.duration = 3.0;
    s
}

/// The penalty's stiffness in series with a machine of compliance `c` (m/N): the pressed
/// face has `cells` cells, so the plate's whole penalty is `cells * lambda` (N/m) and the
/// pair's `1 / (1 / (cells lambda) + c)`, per node `lambda / (1 + c cells lambda)`. Exact
/// where every face node sinks equally; the block's edges bulge, so only near.
fn in_series(lambda: f64, c: f64, cells: f64) -> f64 {
    lambda / (1.0 + c * cells * lambda)
}

#[test]
fn a_machine_compliance_the_model_lacks_goes_into_lambda_and_its_flag_says_so() {
    let base = coarse();
    let cells = (base.object.divisions[1] * base.object.divisions[2]) as f64;
    let c = 2e-4;
    // Soft plates (the block's 2 x 3 face: 1800 N/m in all, against the machine's
    // 5000 N/m), and stiff ones (12 000 N/m): both materials of `tests/identify_lm.rs`.
    for (truth, near) in [
        ([300.0, 0.3, 25.0, 0.5, 45.0, 0.510], 0.05),
        ([2000.0, 1.0, 60.0, 1.5, 20.0, 0.510], 0.10),
    ] {
        let m = synthesize(
            &with_params(&base, &truth),
            &SynthOptions {
                noise_n: SIGMA,
                seed: 11,
                compliance_m_per_n: c,
                ..SynthOptions::default()
            },
        )
        .unwrap();
        let rigid = fit_from_off(&base, &truth, &m, 0.0);
        // The material comes back: k and c2 within 3 of their standard errors and 2 %,
        // c1 within 3 of its (measured: 0.05 %, 0.4 %, 1-2 % off).
        for i in [2, 3, 4] {
            let off = (rigid.params[i] / truth[i]).ln().abs();
            assert!(
                off <= 3.0 * rigid.log_sigma[i] + 0.02,
                "{}: {} for {} ({off:.2e}, sigma {:.2e})",
                PARAM_NAMES[i],
                rigid.params[i],
                truth[i],
                rigid.log_sigma[i]
            );
        }
        // lambda comes back as the pair in series, far from the contact's own (measured
        // 1.6 % and 5.0 % off the equal-sinking formula; the stiff plates are further,
        // their edges sinking less than the middle), and the flag says what it is.
        let pair = in_series(truth[0], c, cells);
        let fitted = rigid.params[0];
        assert!(
            (fitted / pair - 1.0).abs() < near && fitted < 0.8 * truth[0],
            "lambda {fitted} N/m: the pair in series is {pair}, the contact {}",
            truth[0]
        );
        assert_eq!(flag(&rigid, 0), Some(FlagKind::InSeriesWithMachine));
        assert!(rigid.mae_overall_n < 1.2 * rigid.noise_floor_n);
        let reason = &rigid.flags.iter().find(|f| f.param == 0).unwrap().reason;
        assert!(reason.contains("--compliance"), "{reason}");
    }
    // With the machine's compliance given, the fit simulates it and lambda is the
    // contact's own, within 3 standard errors; no flag for the machine.
    let truth = [300.0, 0.3, 25.0, 0.5, 45.0, 0.510];
    let m = synthesize(
        &with_params(&base, &truth),
        &SynthOptions {
            noise_n: SIGMA,
            seed: 11,
            compliance_m_per_n: c,
            ..SynthOptions::default()
        },
    )
    .unwrap();
    let given = fit_from_off(&base, &truth, &m, c);
    for i in [0, 2, 3, 4] {
        let off = (given.params[i] / truth[i]).ln().abs();
        assert!(
            off <= 3.0 * given.log_sigma[i],
            "{}: {} for {} ({off:.2e}, sigma {:.2e})",
            PARAM_NAMES[i],
            given.params[i],
            truth[i],
            given.log_sigma[i]
        );
    }
    assert!(given.log_sigma[0] < 0.1, "lambda determined");
    assert!(
        !given
            .flags
            .iter()
            .any(|f| f.kind == FlagKind::InSeriesWithMachine),
        "{:?}",
        given.flags
    );
    let md = rheotouch::identify::report::markdown(&given, "test", 1.0);
    assert!(
        md.contains("compliance, 2.000e-4 m/N, was simulated"),
        "{md}"
    );
}

#[test]
fn the_compliant_machine_is_a_spring_in_series() {
    // An elastic block (the series damper c2 at 1e6 N*s/m, so the links relax only over
    // 25 000 s, and the Voigt damper settles in c1 / k = 5 ms) pressed 1 mm by each plate
    // and held: at rest the plate stops where the block's force F and the machine's give
    // C F add up to the commanded travel d. With the rigid machine's F_r = k d (k the
    // stiffness the plate sees, N/m, the penalty in series included), the compliant
    // one's is F_c = k (d - C F_c) = F_r / (1 + C k). Linear statics: exact up to the
    // block's geometric stiffening over 2 % strain.
    let mut s = coarse();
    s.material.c2 = Some(1e6);
    for (tool, x0, dir) in [(0, 0.0, 1.0), (1, 0.1, -1.0)] {
        s.tools[tool].keyframes = vec![
            [0.0, x0, 0.025, 0.035],
            [1.0, x0 + dir * 1e-3, 0.025, 0.035],
            [3.0, x0 + dir * 1e-3, 0.025, 0.035],
        ];
    }
    let rigid = synthesize(&s, &SynthOptions::default()).unwrap();
    let c = 1e-3;
    let soft = synthesize(
        &s,
        &SynthOptions {
            compliance_m_per_n: c,
            ..SynthOptions::default()
        },
    )
    .unwrap();
    let end = rigid.force_n.len() - 1;
    let travel = rigid.displacement_m.as_ref().unwrap()[end];
    assert_eq!(
        travel,
        soft.displacement_m.as_ref().unwrap()[end],
        "the distance column is the crosshead's travel"
    );
    assert!((travel - 1e-3).abs() < 1e-12);
    let k = rigid.force_n[end] / travel;
    let got = soft.force_n[end];
    assert!(c * k > 0.2, "the machine's give matters: C k = {}", c * k);
    // The linear estimate, within the block's stiffening over the strain (measured 0.33 %).
    let linear = rigid.force_n[end] / (1.0 + c * k);
    assert!(
        (got / linear - 1.0).abs() < 5e-3,
        "{got} N against {linear} N"
    );
    // Exactly: a rigid machine that puts the plates where the compliant one left them,
    // d - C F_c, meets the same force (the history differs only in the Voigt damper,
    // settled 400 time constants before the end, and the series damper's 1e-4 of a
    // relaxation).
    let back = travel - c * got;
    for (tool, x0, dir) in [(0, 0.0, 1.0), (1, 0.1, -1.0)] {
        s.tools[tool].keyframes = vec![
            [0.0, x0, 0.025, 0.035],
            [1.0, x0 + dir * back, 0.025, 0.035],
            [3.0, x0 + dir * back, 0.025, 0.035],
        ];
    }
    let same = synthesize(&s, &SynthOptions::default()).unwrap().force_n[end];
    eprintln!(
        "hold: rigid {} N (k = {k:.1} N/m), compliant {got} N, linear estimate {linear} N, \
         rigid at the compliant plates' place {same} N",
        rigid.force_n[end]
    );
    assert!((same / got - 1.0).abs() < 1e-3, "{same} N against {got} N");
}
