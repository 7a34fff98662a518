//! Parameter identification (PAPER.md section 5): `[lambda, mu, k, c1, c2, mass]` fitted to
//! a measured force waveform over the loading and holding phases, by Levenberg-Marquardt
//! in log space from several starts (default) or by a staged Nelder-Mead; then the covariance, correlations and flags of what the data cannot
//! determine, and optionally the profile of the error along the flagged parameters. Each
//! evaluation is a full simulation on the CPU reference path.

use indicatif::ProgressBar;

use super::lm::{self, LmSettings, Stop};
use super::measured::Measured;
use super::nelder_mead;
pub use super::options::{FitOptions, LM_ITERATIONS, Method, NM_ITERATIONS, ProfileRequest};
use super::phases::Phases;
pub use super::problem::{
    BOUND_FACTOR, MIN_PHASE_SAMPLES, MODULI_UNITS, NP, PARAM_NAMES, PARAM_UNITS, mae,
    param_present, param_units, read_params, residuals, simulate, with_params,
};
use super::problem::{Objective, check_inputs, noise_floor_mae, noise_sigma};
use super::uncertainty::{self, Context, Covariance, Flag, Profile};
use crate::error::{Error, Result};
use crate::scene::Scene;

/// One start of a multi-start fit, for the report.
#[derive(Debug, Clone)]
pub struct StartResult {
    /// Where it started.
    pub start: [f64; NP],
    /// Where it ended.
    pub params: [f64; NP],
    /// Its mean absolute error over the fit, N.
    pub mae_n: f64,
    /// Its iterations.
    pub iterations: usize,
    /// Why it stopped, in words.
    pub stop: String,
}

/// The result of an identification.
#[derive(Debug, Clone)]
pub struct Fit {
    /// The optimiser used.
    pub method: Method,
    /// The parameters' units (moduli scenes fit Pa and Pa*s for `k`, `c1`, `c2`).
    pub units: [&'static str; NP],
    /// Starting parameters.
    pub initial: [f64; NP],
    /// Fitted parameters.
    pub params: [f64; NP],
    /// The parameters fitted (the others held), indices into [`PARAM_NAMES`].
    pub free: Vec<usize>,
    /// The testing machine's compliance the fit simulated, m/N (0: rigid).
    pub compliance_m_per_n: f64,
    /// Which parameters the scene has (the volume term's only where it gives them).
    pub present: [bool; NP],
    /// One standard error of each parameter's logarithm (a relative uncertainty), from the
    /// Jacobian of the residuals; infinite when the data do not determine it, 0 for a
    /// parameter held fixed.
    pub log_sigma: [f64; NP],
    /// Correlations of the free parameters (NaN for held or undetermined ones).
    pub correlation: [[f64; NP]; NP],
    /// The parameters the data cannot determine, with the reason.
    pub flags: Vec<Flag>,
    /// Profiles of the error, when asked for.
    pub profiles: Vec<Profile>,
    /// The phases used.
    pub phases: Phases,
    /// Mean absolute error on the loading phase, N.
    pub mae_loading_n: f64,
    /// Mean absolute error on the holding phase, N.
    pub mae_holding_n: f64,
    /// Mean absolute error over loading and holding, N.
    pub mae_overall_n: f64,
    /// The same before fitting, N.
    pub mae_initial_n: f64,
    /// Standard deviation of the measurement's noise, estimated from the data, N.
    pub noise_sigma_n: f64,
    /// The error a perfect model would leave on that noise, `sigma sqrt(2/pi)`, N.
    pub noise_floor_n: f64,
    /// Why the fit stopped, in words.
    pub stop: String,
    /// Every start tried (Levenberg-Marquardt), the chosen one first.
    pub starts: Vec<StartResult>,
    /// Simulations run (the fit, its Jacobian, the report's per-phase errors, profiles).
    pub evaluations: u64,
    /// A signal stopped the fit: `params` is the best point so far, not converged, and
    /// the uncertainties were not computed (NaN).
    pub interrupted: bool,
}

impl Fit {
    /// Whether the data flag parameter `i` (its error bar or a correlation; not the
    /// flag of a `lambda` in series with the machine, which the data cannot see).
    pub fn flagged(&self, i: usize) -> bool {
        self.flags
            .iter()
            .any(|f| f.param == i && f.kind.by_the_data())
    }
}

/// The deepest penetration of `tool` over the window, m (0 for a volume penalty, whose
/// measure is a volume), and the tool's travel, m, for the flags' reasons.
fn contact_context(scene: &Scene, tool: usize, window: (f64, f64)) -> (f64, f64) {
    let Some(t) = scene.tools.get(tool) else {
        return (0.0, 0.0);
    };
    let k = &t.keyframes;
    let travel = k
        .iter()
        .map(|a| {
            let d = [a[1] - k[0][1], a[2] - k[0][2], a[3] - k[0][3]];
            (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
        })
        .fold(0.0, f64::max);
    if t.penalty == crate::scene::PenaltyKind::Volume {
        return (0.0, travel);
    }
    let depth = super::problem::max_penetration(scene, tool, window.1).unwrap_or(0.0);
    (depth, travel)
}

/// Identifies `[lambda, mu, k, c1, c2, mass]` of `scene` from `measured`, and the volume
/// term's `bulk` and `bulk_viscosity` where the scene has them.
pub fn identify(
    scene: &Scene,
    measured: &Measured,
    phases: &Phases,
    opts: &FitOptions,
) -> Result<Fit> {
    check_inputs(scene, measured, phases)?;
    super::compliance::check(opts.compliance_m_per_n, "identify --compliance")?;
    let free: Vec<usize> = (0..NP)
        .filter(|&i| !opts.fixed.contains(&i) && param_present(scene, i))
        .collect();
    let start = read_params(scene);
    if let Some(&i) = free
        .iter()
        .find(|&&i| !(start[i] > 0.0 && start[i].is_finite()))
    {
        return Err(Error::invalid(
            format!("material.{}", PARAM_NAMES[i]),
            format!(
                "must start positive to be identified in log space (or hold it: --fix {})",
                PARAM_NAMES[i]
            ),
        ));
    }
    if free.is_empty() {
        return Err(Error::invalid(
            "identify",
            "every parameter is held fixed: nothing to fit",
        ));
    }
    let (l, h) = (phases.loading, phases.holding);
    let window = (l.0, h.1);
    let obj =
        Objective::new(scene, measured, opts.tool, window).with_compliance(opts.compliance_m_per_n);
    let initial = obj.initial;
    let r_init = match obj.residuals(&initial) {
        Some(r) => r,
        None => {
            // Say why: the simulation's own error.
            residuals(scene, opts.tool, measured, window, opts.compliance_m_per_n)?;
            return Err(Error::invalid(
                "identify",
                "the starting scene's simulation gives a non-finite force",
            ));
        }
    };
    let sigma = noise_sigma(measured);
    let bar = if opts.progress {
        let b = ProgressBar::new_spinner();
        b.set_style(
            indicatif::ProgressStyle::with_template("{spinner} {pos} simulations, {elapsed} {msg}")
                .expect("static template"),
        );
        b
    } else {
        ProgressBar::hidden()
    };
    let obj = obj.with_bar(bar.clone());
    let settings = LmSettings {
        max_iterations: opts.max_iters.max(1) as usize,
        noise_sigma_n: sigma,
        trace: opts.trace,
    };
    let (params, stop, starts, r_best, j_best) = match opts.method {
        Method::LevenbergMarquardt => {
            let runs = lm::fit(&obj, &free, opts.starts, settings);
            let starts = runs
                .iter()
                .map(|r| StartResult {
                    start: r.start,
                    params: r.params,
                    mae_n: r.mae(),
                    iterations: r.iterations,
                    stop: r.stop.describe(),
                })
                .collect();
            let best = runs.into_iter().next().expect("at least one start");
            (
                best.params,
                best.stop.describe(),
                starts,
                best.residuals,
                best.jacobian,
            )
        }
        Method::NelderMead => {
            let p = nelder_mead::fit(
                scene,
                measured,
                phases,
                opts,
                initial,
                &obj.evaluations,
                &bar,
            )?;
            let r = obj
                .residuals(&p)
                .ok_or_else(|| Error::invalid("identify", "the fitted scene does not simulate"))?;
            let x = nalgebra::DVector::zeros(free.len());
            let j = lm::jacobian(&obj, &p, &free, &x, &r)
                .unwrap_or_else(|| nalgebra::DMatrix::zeros(r.len(), free.len()));
            (p, Stop::Converged.describe(), Vec::new(), r, j)
        }
    };
    let interrupted = crate::run::stop_requested();
    if interrupted && r_best.is_empty() {
        return Err(Error::Interrupted { time_s: 0.0 });
    }
    let mut cov: Covariance = uncertainty::covariance(&j_best, &r_best, &free);
    if interrupted {
        for &i in &free {
            cov.log_sigma[i] = f64::NAN;
        }
        cov.correlation = [[f64::NAN; NP]; NP];
    }
    // The reasons quote the tool's penetration, which takes a simulation: only once the
    // penalty's stiffness is flagged for its error bar (the one reason that uses it).
    let mut ctx = Context {
        noise_sigma_n: sigma,
        penetration_m: 0.0,
        travel_m: 0.0,
    };
    let mut flags = if interrupted {
        Vec::new()
    } else {
        uncertainty::flags(&cov, &j_best, &free, &ctx)
    };
    if flags
        .iter()
        .any(|f| f.param == 0 && f.kind == uncertainty::FlagKind::Undetermined)
    {
        (ctx.penetration_m, ctx.travel_m) =
            contact_context(&with_params(scene, &params), opts.tool, window);
        flags = uncertainty::flags(&cov, &j_best, &free, &ctx);
    }
    // Profiles check what the data determine: a flag for the machine in series is not a
    // flag of the data's.
    let to_profile: Vec<usize> = (0..NP)
        .filter(|i| free.contains(i) && !interrupted)
        .filter(|i| {
            opts.profile.params.contains(i)
                || (opts.profile.flagged && flags.iter().any(|f| f.param == *i))
        })
        .collect();
    if !interrupted
        && opts.compliance_m_per_n == 0.0
        && free.contains(&0)
        && !flags
            .iter()
            .any(|f| f.param == 0 && f.kind == uncertainty::FlagKind::Undetermined)
    {
        flags.push(uncertainty::machine_flag());
    }
    let profiles = uncertainty::profiles(
        &obj,
        &free,
        &params,
        &to_profile,
        LmSettings {
            max_iterations: settings.max_iterations.min(15),
            trace: false,
            ..settings
        },
    );
    bar.finish_and_clear();
    // The residuals are at the measured samples inside the window, in order.
    let times: Vec<f64> = measured
        .time_s
        .iter()
        .copied()
        .filter(|t| *t >= window.0 && *t <= window.1)
        .collect();
    let phase_mae = |w: (f64, f64)| -> Result<f64> {
        let r: Vec<f64> = times
            .iter()
            .zip(&r_best)
            .filter(|(t, _)| **t >= w.0 && **t <= w.1)
            .map(|(_, r)| *r)
            .collect();
        Ok(mae(&r))
    };
    Ok(Fit {
        method: opts.method,
        units: param_units(scene),
        initial,
        params,
        free,
        compliance_m_per_n: opts.compliance_m_per_n,
        present: std::array::from_fn(|i| param_present(scene, i)),
        log_sigma: cov.log_sigma,
        correlation: cov.correlation,
        flags,
        profiles,
        phases: *phases,
        mae_loading_n: phase_mae(l)?,
        mae_holding_n: phase_mae(h)?,
        mae_overall_n: mae(&r_best),
        mae_initial_n: mae(&r_init),
        noise_sigma_n: sigma,
        noise_floor_n: noise_floor_mae(sigma),
        stop,
        starts,
        evaluations: obj.count(),
        interrupted,
    })
}
