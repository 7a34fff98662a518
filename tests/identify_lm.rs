//! Identification as a user meets it: a coarse version of the paper's
//! experiment with the default model (cell link weights, masses by volume), materials that
//! appear nowhere else in the tests, 0.01 N of noise, the mass held (weighed), a start
//! 30-50 % off. Levenberg-Marquardt must put every parameter it does not flag within 10 %
//! of the truth and the error within 1.5 times the noise floor; the staged Nelder-Mead
//! (`--method nelder-mead`) fails the same check on one of them; flags are confirmed by profiles.

use rheotouch::Scene;
use rheotouch::identify::fit::{PARAM_NAMES, with_params};
use rheotouch::identify::synth::{SynthOptions, synthesize};
use rheotouch::identify::uncertainty::FlagKind;
use rheotouch::identify::{
    Fit, FitOptions, Measured, Method, Phases, ProfileRequest, identify, phases,
};

const SIGMA: f64 = 0.01;
const MASS: usize = 5;

/// The paper's experiment on 4 x 2 x 3 intervals with 0.5 ms steps, loading and holding.
fn coarse() -> Scene {
    let mut s = Scene::default_scene();
    s.object.divisions = [4, 2, 3];
    s.simulation.dt = 5e-4;
    s.simulation.duration = 3.0;
    s
}

/// `[lambda, mu, k, c1, c2]` of a material, with the default's mass.
fn params(v: [f64; 5]) -> [f64; 6] {
    [v[0], v[1], v[2], v[3], v[4], 0.510]
}

/// How far the start is from the truth: 30-50 % off, in both directions.
const OFF: [f64; 6] = [0.6, 1.4, 1.4, 0.6, 1.5, 1.0];

/// A noisy measurement of `truth` on the coarse experiment, the scene started [`OFF`]
/// from it, and its phases.
fn measure(truth: &[f64; 6]) -> (Scene, Measured, Phases) {
    let base = coarse();
    let m = synthesize(
        &with_params(&base, truth),
        &SynthOptions {
            noise_n: SIGMA,
            seed: 11,
            ..SynthOptions::default()
        },
    )
    .unwrap();
    let guess: [f64; 6] = std::array::from_fn(|i| truth[i] * OFF[i]);
    let start = with_params(&base, &guess);
    let ph = phases::from_scene(&start, 3.0).unwrap();
    (start, m, ph)
}

fn fit_case(truth: [f64; 6], method: Method, opts: FitOptions) -> Fit {
    let (start, m, ph) = measure(&truth);
    identify(
        &start,
        &m,
        &ph,
        &FitOptions {
            method,
            fixed: vec![MASS],
            ..opts
        },
    )
    .unwrap()
}

/// The acceptance check: every parameter the data determine to 10 % (one sigma under
/// 10/3 %, so that 3 sigma is 10 %) within 10 % of the truth, every other parameter
/// either flagged or within 3 of its standard errors (its error bar is honest), and the
/// error within 1.5 times the noise floor `sigma sqrt(2/pi)`.
fn check(fit: &Fit, truth: &[f64; 6]) -> Result<(), String> {
    let floor = SIGMA * (2.0 / std::f64::consts::PI).sqrt();
    let mut bad = Vec::new();
    for &i in &fit.free {
        let off = fit.params[i] / truth[i] - 1.0;
        let s = fit.log_sigma[i];
        let determined = s.exp() - 1.0 < 0.1 / 3.0;
        let honest = (fit.params[i] / truth[i]).ln().abs() <= 3.0 * s;
        if (determined && off.abs() > 0.10) || (!fit.flagged(i) && !honest) {
            bad.push(format!(
                "{} {:.4e} for {:.4e} ({:+.0} %), flagged {}, 1 sigma {:.1} %",
                PARAM_NAMES[i],
                fit.params[i],
                truth[i],
                100.0 * off,
                fit.flagged(i),
                100.0 * (s.exp() - 1.0)
            ));
        }
    }
    if fit.mae_overall_n > 1.5 * floor {
        bad.push(format!(
            "error {:.4} N, {:.2} times the noise floor {floor:.4} N",
            fit.mae_overall_n,
            fit.mae_overall_n / floor
        ));
    }
    if bad.is_empty() {
        Ok(())
    } else {
        Err(bad.join("; "))
    }
}

/// A high Voigt damper (c1 7.5 times the default's), a soft penalty, and a stiff
/// material with stiff plates (whose damper `mu` the data do not determine).
const MATERIALS: [[f64; 5]; 3] = [
    [2000.0, 1.0, 60.0, 1.5, 20.0],
    [300.0, 0.3, 25.0, 0.5, 45.0],
    [4000.0, 1.5, 120.0, 0.4, 60.0],
];

#[test]
fn levenberg_marquardt_recovers_three_unseen_materials_at_the_noise_floor() {
    for v in MATERIALS {
        let truth = params(v);
        let fit = fit_case(truth, Method::LevenbergMarquardt, FitOptions::default());
        eprintln!(
            "truth {truth:?}\n  fit {:?}\n  sigma {:?}\n  error {:.4} N (floor {:.4}, \
             estimated noise {:.4} N), {} simulations, flags {:?}",
            fit.params,
            fit.log_sigma,
            fit.mae_overall_n,
            fit.noise_floor_n,
            fit.noise_sigma_n,
            fit.evaluations,
            fit.flags
        );
        check(&fit, &truth).unwrap_or_else(|e| panic!("{v:?}: {e}"));
        // The spring and the series damper set the force: determined to 10 % here.
        for i in [2, 4] {
            assert!(
                !fit.flagged(i),
                "{} flagged: {:?}",
                PARAM_NAMES[i],
                fit.flags
            );
            assert!((fit.params[i] / truth[i] - 1.0).abs() < 0.1);
        }
        assert_eq!(fit.params[MASS], truth[MASS], "the mass was held");
        assert!(
            (fit.noise_sigma_n / SIGMA - 1.0).abs() < 0.2,
            "noise estimated from the data: {} N",
            fit.noise_sigma_n
        );
    }
}

#[test]
fn the_staged_nelder_mead_fails_the_same_check_on_the_high_damper_material() {
    let truth = params(MATERIALS[0]);
    let nm = fit_case(
        truth,
        Method::NelderMead,
        FitOptions {
            max_iters: 100,
            ..FitOptions::default()
        },
    );
    let failed = check(&nm, &truth);
    eprintln!("nelder-mead: {failed:?} ({} simulations)", nm.evaluations);
    assert!(
        failed.is_err(),
        "Nelder-Mead passed: {:?}, error {}",
        nm.params,
        nm.mae_overall_n
    );
}

#[test]
fn an_undetermined_parameter_is_flagged_and_its_profile_is_flat() {
    // The mass free as well: on this slow test its inertia trades off with the penalty's
    // stiffness (both flagged for that correlation), and the penalty's damper is hardly
    // seen (flagged for its error bar). The profile (the others refitted) is the check:
    // wide for mu, narrow for the spring k, which the data pin down even where a
    // correlation flags it.
    let truth = params(MATERIALS[0]);
    let (start, m, ph) = measure(&truth);
    let fit = identify(
        &start,
        &m,
        &ph,
        &FitOptions {
            profile: ProfileRequest {
                flagged: true,
                params: vec![2],
            },
            ..FitOptions::default()
        },
    )
    .unwrap();
    eprintln!("flags {:#?}", fit.flags);
    check(&fit, &truth).unwrap();
    assert!(fit.flagged(1), "mu: {:?}", fit.flags);
    assert!(fit.flagged(5), "mass: {:?}", fit.flags);
    let reason = &fit.flags.iter().find(|f| f.param == 1).unwrap().reason;
    assert!(
        reason.starts_with("mu: ") && reason.contains("fix it"),
        "{reason}"
    );
    for pr in &fit.profiles {
        eprintln!(
            "{}: {:?}, one sigma {:?}",
            PARAM_NAMES[pr.param],
            pr.delta_chi2(),
            pr.one_sigma_range()
        );
        if pr.param == 2 {
            let (lo, hi) = pr.one_sigma_range();
            let (lo, hi) = (lo.unwrap(), hi.unwrap());
            assert!(!pr.undetermined() && lo < truth[2] * 1.1 && hi > truth[2] * 0.9);
        } else {
            // A parameter flagged for its error bar has a flat profile; one flagged for a
            // correlation may still be bounded (lambda here, against the mass).
            let flag = fit.flags.iter().find(|f| f.param == pr.param).unwrap();
            if flag.kind == FlagKind::Undetermined {
                assert!(pr.undetermined(), "the profile confirms the flag");
            }
        }
    }
    assert!(fit.profiles.iter().any(|p| p.param == 1));
    assert!(fit.profiles.iter().any(|p| p.param == 5));
    let md = rheotouch::identify::report::markdown(&fit, "test", 1.0);
    for text in [
        "**not determined**",
        "Correlations of the fitted log-parameters",
        "Profile of mu",
        "the data do not determine it",
        "Profile of k",
        "noise floor of the data",
    ] {
        assert!(md.contains(text), "{text:?} missing from the report:\n{md}");
    }
}
