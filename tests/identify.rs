//! Parameter identification: recovery of known parameters from synthetic waveforms, with
//! and without noise; phase split; the CLI end to end.

use rheotouch::Scene;
use rheotouch::identify::fit::{PARAM_NAMES, read_params, with_params};
use rheotouch::identify::synth::{SynthOptions, synthesize};
use rheotouch::identify::{FitOptions, identify, phases};

/// A coarse version of the paper's experiment (2 x 1 x 1 intervals, 1 ms steps) so that
/// each of the ~1500 simulations of a fit takes milliseconds. Softer penalties than the
/// default scene, so that the force depends on them measurably. The paper's literal
/// lattice (uniform link weights, equal masses): these tests are of the optimiser, on a
/// case where every parameter is known to be determined. With cell weights on 2 x 1 x 1
/// cells (every link a boundary link) the penalty's share of the compliance falls and
/// the staged Nelder-Mead does not find `lambda` and `mu` from these
/// starts; `tests/identify_lm.rs` fits the default model.
const SMALL: &str = r#"
[object]
size = [0.10, 0.05, 0.07]
divisions = [2, 1, 1]
mass = 0.510
mass_distribution = "equal"
[material]
k = 40.0
c1 = 0.5
c2 = 30.0
link_weights = "uniform"
[[tool]]
name = "left"
shape = { kind = "plate", normal = [1.0, 0.0, 0.0] }
keyframes = [[0.0, 0.0, 0.0, 0.0], [1.0, 0.02, 0.0, 0.0], [3.0, 0.02, 0.0, 0.0], [4.0, 0.0, 0.0, 0.0]]
penalty = "nodes"
lambda = 50.0
mu = 0.5
[[tool]]
name = "right"
shape = { kind = "plate", normal = [-1.0, 0.0, 0.0] }
keyframes = [[0.0, 0.1, 0.0, 0.0], [1.0, 0.08, 0.0, 0.0], [3.0, 0.08, 0.0, 0.0], [4.0, 0.1, 0.0, 0.0]]
penalty = "nodes"
lambda = 50.0
mu = 0.5
[simulation]
dt = 1e-3
duration = 3.0
[output]
every = 1e-2
"#;

fn recover(
    truth: [f64; 6],
    guess_factor: [f64; 6],
    noise: f64,
) -> (rheotouch::identify::Fit, [f64; 6]) {
    let base = Scene::from_toml_str(SMALL, "small").unwrap();
    let true_scene = with_params(&base, &truth);
    let m = synthesize(
        &true_scene,
        &SynthOptions {
            noise_n: noise,
            seed: 7,
            ..SynthOptions::default()
        },
    )
    .unwrap();
    let guess: [f64; 6] = std::array::from_fn(|i| truth[i] * guess_factor[i]);
    let start = with_params(&base, &guess);
    let ph = phases::from_scene(&start, 3.0).unwrap();
    let fit = identify(
        &start,
        &m,
        &ph,
        &FitOptions {
            max_iters: 250,
            ..FitOptions::default()
        },
    )
    .unwrap();
    (fit, truth)
}

const OFF: [f64; 6] = [1.6, 0.6, 0.625, 1.6, 1.67, 0.78];

#[test]
fn recovers_parameters_without_noise() {
    let sets = [
        [50.0, 0.5, 40.0, 0.5, 30.0, 0.51],
        [30.0, 0.8, 60.0, 0.3, 15.0, 0.6],
    ];
    for truth in sets {
        let (fit, truth) = recover(truth, OFF, 0.0);
        for i in 0..6 {
            let rel = (fit.params[i] / truth[i] - 1.0).abs();
            assert!(
                rel < 0.01,
                "{}: fitted {} vs true {} ({rel:.2e})",
                PARAM_NAMES[i],
                fit.params[i],
                truth[i]
            );
        }
        assert!(
            fit.mae_overall_n < 1e-3 && fit.mae_initial_n > 0.05,
            "{fit:?}"
        );
        eprintln!(
            "noise-free: {:?} from {:?}, error {:.2e} N",
            fit.params, fit.initial, fit.mae_overall_n
        );
    }
}

#[test]
fn recovers_parameters_within_their_uncertainty_under_noise() {
    let sigma = 0.01;
    let (fit, truth) = recover([50.0, 0.5, 40.0, 0.5, 30.0, 0.51], OFF, sigma);
    // Each parameter within 3 of its estimated standard errors (in log space), and those
    // errors small: the experiment determines every parameter.
    for i in 0..6 {
        let dev = (fit.params[i] / truth[i]).ln().abs();
        let s = fit.log_sigma[i];
        assert!(
            s < 0.3,
            "{}: uncertainty {s} too large to mean anything",
            PARAM_NAMES[i]
        );
        assert!(
            dev <= 3.0 * s,
            "{}: off by {dev:.3} in log, 3 sigma = {:.3}",
            PARAM_NAMES[i],
            3.0 * s
        );
    }
    // The fitted model's error is at the noise level: E|N(0, s)| = s sqrt(2 / pi).
    let floor = sigma * (2.0 / std::f64::consts::PI).sqrt();
    assert!(
        fit.mae_overall_n < 1.1 * floor && fit.mae_overall_n > 0.8 * floor,
        "{} vs noise {floor}",
        fit.mae_overall_n
    );
    eprintln!(
        "noisy: {:?} +- {:?} (log), error {:.4} N, noise floor {floor:.4} N",
        fit.params, fit.log_sigma, fit.mae_overall_n
    );
}

#[test]
fn synth_and_identify_round_trip_through_the_cli() {
    let d = std::env::temp_dir().join(format!("rheotouch-identify-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(d.join("truth.toml"), SMALL).unwrap();
    let guess = with_params(
        &Scene::from_toml_str(SMALL, "s").unwrap(),
        &[60.0, 0.4, 35.0, 0.6, 35.0, 0.55],
    );
    std::fs::write(d.join("guess.toml"), guess.to_toml()).unwrap();
    let bin = env!("CARGO_BIN_EXE_rheotouch");
    let out = std::process::Command::new(bin)
        .args(["synth", "--scene"])
        .arg(d.join("truth.toml"))
        .arg("--out")
        .arg(d.join("m.csv"))
        .args(["--noise", "0.005", "--rate", "50"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = std::process::Command::new(bin)
        .arg("identify")
        .arg(d.join("m.csv"))
        .arg("--scene")
        .arg(d.join("guess.toml"))
        .arg("--out")
        .arg(d.join("fitted.toml"))
        .arg("--report")
        .arg(d.join("report"))
        .args(["--iters", "80", "--fix", "mass"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("loading 0.000-1.000 s, holding 1.000-3.000 s"),
        "{stdout}"
    );
    // The fitted scene is a valid, runnable scene whose parameters moved towards the truth.
    let fitted = Scene::from_path(&d.join("fitted.toml")).unwrap();
    let p = read_params(&fitted);
    assert!((p[4] / 30.0 - 1.0).abs() < 0.1, "c2 {}", p[4]);
    assert_eq!(p[5], 0.55, "the mass was held at the scene's value");
    assert!(stdout.contains("held fixed"), "{stdout}");
    for text in [
        "Correlations of the fitted log-parameters",
        "noise floor of the data",
        "Optimiser: levenberg-marquardt; converged",
    ] {
        assert!(stdout.contains(text), "{text:?} missing: {stdout}");
    }
    assert!(
        std::fs::read_to_string(d.join("report/report.md"))
            .unwrap()
            .contains("Mean absolute force error")
    );
    assert!(
        std::fs::read_to_string(d.join("report/fit.svg"))
            .unwrap()
            .contains("fitted")
    );
    // The derivative-free optimiser on request, and a profile of a named parameter.
    let out = std::process::Command::new(bin)
        .arg("identify")
        .arg(d.join("m.csv"))
        .arg("--scene")
        .arg(d.join("guess.toml"))
        .arg("--out")
        .arg(d.join("nm.toml"))
        .args([
            "--method",
            "nelder-mead",
            "--iters",
            "3",
            "--fix",
            "mass,mu",
        ])
        .output()
        .unwrap();
    let nm = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && nm.contains("Optimiser: nelder-mead"),
        "{nm}"
    );
    let out = std::process::Command::new(bin)
        .arg("identify")
        .arg(d.join("m.csv"))
        .arg("--scene")
        .arg(d.join("guess.toml"))
        .arg("--out")
        .arg(d.join("pr.toml"))
        .args(["--fix", "mass", "--profile", "c2", "--starts", "1"])
        .output()
        .unwrap();
    let pr = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success()
            && pr.contains("Profile of c2")
            && pr.contains("the data determine it"),
        "{pr}"
    );
    let out = std::process::Command::new(bin)
        .args(["identify", "m.csv", "--profile", "spring"])
        .current_dir(&d)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("--profile \"spring\": not a parameter"),
        "{err}"
    );
    let out = std::process::Command::new(bin)
        .arg("run")
        .arg(d.join("fitted.toml"))
        .arg("-q")
        .output()
        .unwrap();
    assert!(out.status.success());
}
