//! What the data determine: the covariance of the fitted log-parameters from the Jacobian
//! at the optimum, `s^2 (J^T J)^-1` with `s^2 = SSR / (n - free)`, their correlations, a
//! flag with a reason in words for every parameter the data cannot determine, and the
//! profile of the error along a parameter (the others refitted at each point), which is
//! the check that proves a flag.

use crate::identify::problem::NP;
use nalgebra::DMatrix;
use rayon::prelude::*;

use super::lm::{self, LmSettings};
use super::problem::{Objective, PARAM_NAMES, mae, ssr};
use std::sync::atomic::AtomicBool;

/// A parameter is flagged when its relative one-sigma error exceeds this (50 %)...
pub const MAX_RELATIVE_SIGMA: f64 = 0.5;
/// ...or when its correlation with another free parameter exceeds this in magnitude.
pub const MAX_CORRELATION: f64 = 0.95;
/// Profile points: factors of the fitted value.
pub const PROFILE_FACTORS: [f64; 7] = [
    0.25,
    0.5,
    std::f64::consts::FRAC_1_SQRT_2,
    1.0,
    std::f64::consts::SQRT_2,
    2.0,
    4.0,
];

/// The covariance in log space, as standard errors and correlations.
#[derive(Debug, Clone)]
pub struct Covariance {
    /// One standard error of each parameter's logarithm; 0 for a held parameter, infinite
    /// where the data do not determine it at all.
    pub log_sigma: [f64; NP],
    /// Correlation of each pair of free parameters (1 on the diagonal; NaN where one is
    /// held or undetermined).
    pub correlation: [[f64; NP]; NP],
}

/// The covariance from the Jacobian `j` (columns: the log of `free`'s parameters) and the
/// residuals `r` at the optimum. Computed on the correlation-scaled `J^T J` by its
/// eigen-decomposition, so that a direction the data do not constrain (an eigenvalue
/// under 1e-12 of the largest) gives infinite variance to every parameter in it rather
/// than a meaningless number.
pub fn covariance(j: &DMatrix<f64>, r: &[f64], free: &[usize]) -> Covariance {
    let mut out = Covariance {
        log_sigma: [0.0; NP],
        correlation: [[f64::NAN; NP]; NP],
    };
    let (n, k) = (r.len(), free.len());
    if k == 0 {
        return out;
    }
    let s2 = if n > k {
        ssr(r) / (n - k) as f64
    } else {
        f64::NAN
    };
    let jtj = j.transpose() * j;
    let d: Vec<f64> = (0..k).map(|c| jtj[(c, c)].sqrt()).collect();
    let a = DMatrix::from_fn(k, k, |p, q| {
        if d[p] > 0.0 && d[q] > 0.0 {
            jtj[(p, q)] / (d[p] * d[q])
        } else {
            (p == q) as u8 as f64
        }
    });
    let eig = a.symmetric_eigen();
    let top = eig.eigenvalues.max().max(0.0);
    let mut inv = DMatrix::<f64>::zeros(k, k);
    let mut undetermined = vec![false; k];
    for e in 0..k {
        let v = eig.eigenvectors.column(e);
        let lam = eig.eigenvalues[e];
        if lam.is_nan() || lam <= 1e-12 * top {
            for p in 0..k {
                if v[p].abs() > 1e-3 {
                    undetermined[p] = true;
                }
            }
            continue;
        }
        inv += (v * v.transpose()) / lam;
    }
    for p in 0..k {
        if d[p] == 0.0 {
            undetermined[p] = true;
        }
    }
    for (p, &i) in free.iter().enumerate() {
        let var = s2 * inv[(p, p)] / (d[p] * d[p]);
        out.log_sigma[i] = if undetermined[p] || !(var.is_finite() && var >= 0.0) {
            f64::INFINITY
        } else {
            var.sqrt()
        };
    }
    for (p, &i) in free.iter().enumerate() {
        for (q, &jx) in free.iter().enumerate() {
            if !undetermined[p] && !undetermined[q] {
                out.correlation[i][jx] = inv[(p, q)] / (inv[(p, p)] * inv[(q, q)]).sqrt();
            }
        }
    }
    out
}

/// The relative one-sigma error `exp(sigma) - 1` of a log standard error.
pub fn relative(log_sigma: f64) -> f64 {
    log_sigma.exp() - 1.0
}

/// Why a parameter is flagged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlagKind {
    /// Its relative one-sigma error is over [`MAX_RELATIVE_SIGMA`].
    Undetermined,
    /// Its correlation with this parameter is over [`MAX_CORRELATION`].
    Correlated(usize),
    /// Determined by the data, but as part of a combination the fitted model cannot
    /// take apart: the penalty's stiffness in series with the testing machine's
    /// compliance, which no measurement of force against crosshead travel separates.
    InSeriesWithMachine,
}

impl FlagKind {
    /// Whether the data flag it (its error bar or a correlation), rather than the fitted
    /// model's structure.
    pub fn by_the_data(self) -> bool {
        !matches!(self, FlagKind::InSeriesWithMachine)
    }
}

/// The flag on a determined `lambda` where the fit assumed a rigid machine: the data fix
/// the stiffness of the contact and the machine in series, not the contact's.
pub fn machine_flag() -> Flag {
    Flag {
        param: 0,
        kind: FlagKind::InSeriesWithMachine,
        reason: "lambda: the data determine the stiffness between the crosshead and the \
                 object, the contact in series with the testing machine (frame, load cell, \
                 fixtures), and the fit took the machine as rigid: a machine compliance C \
                 shows as a softer contact (for plates, lambda / (1 + C S lambda) with S the \
                 pressed face's cells); give the machine's compliance (--compliance, in m/N, \
                 measured by pressing the plates together without a sample) to fit the \
                 contact's own, or read lambda as the pair's"
            .into(),
    }
}

/// A parameter the data cannot determine, with the reason.
#[derive(Debug, Clone, PartialEq)]
pub struct Flag {
    /// Index into [`PARAM_NAMES`].
    pub param: usize,
    /// Which test flagged it.
    pub kind: FlagKind,
    /// Why, in words, and what to do.
    pub reason: String,
}

/// What the reasons can say about the experiment.
#[derive(Debug, Clone, Copy)]
pub struct Context {
    /// Standard deviation of the measurement noise, N.
    pub noise_sigma_n: f64,
    /// The deepest penetration of the tool into the object over the fit, m (0 when the
    /// penalty measures a volume).
    pub penetration_m: f64,
    /// The tool's travel over the fit, m.
    pub travel_m: f64,
}

fn physics(i: usize, ctx: &Context) -> String {
    match PARAM_NAMES[i] {
        "lambda" if ctx.penetration_m > 0.0 && ctx.penetration_m < 0.05 * ctx.travel_m => {
            format!(
                "the tool is much stiffer than the object (it sinks {:.3} mm into it against \
                 {:.1} mm of travel), so the force is set by the object, not by the penalty; \
                 measure the displacement in the contact or fix it (--fix lambda)",
                1e3 * ctx.penetration_m,
                1e3 * ctx.travel_m
            )
        }
        "lambda" => "the force hardly depends on the penalty's stiffness here; measure the \
                     displacement in the contact or fix it (--fix lambda)"
            .into(),
        "mu" => "the penalty's damper acts on the speed at which the tool sinks into the \
                 object, which is small here; fix it (--fix mu) unless the contact itself is \
                 measured"
            .into(),
        "k" => "the relaxed force the spring k sets is not reached in the holding phase; a \
                longer hold determines it"
            .into(),
        "c1" => "the Voigt damper c1 acts only while the links' springs change length, and at \
                 this test's speed its force is small against the spring's; a faster loading \
                 determines it, or fix it (--fix c1)"
            .into(),
        "c2" => "the series damper c2 sets the relaxation while holding; a longer hold \
                 determines it"
            .into(),
        "bulk" => "the bulk modulus resists a change of volume, and a block free to widen \
                   between frictionless plates hardly changes its volume once bulk is well \
                   above the links' modulus; a confined test (sticky plates or side walls) \
                   determines it, or fix it (--fix bulk)"
            .into(),
        "bulk_viscosity" => "the bulk viscosity acts only while the volume changes, which it \
                             hardly does here; fix it (--fix bulk_viscosity)"
            .into(),
        _ => "the inertial force is far below the measured force at this test's \
              accelerations; weigh the object and fix it (--fix mass)"
            .into(),
    }
}

/// A flag for every free parameter with a relative one-sigma error over 50 % or a
/// correlation over 0.95 with another free parameter; `j` gives the force's sensitivity
/// to each (the reason quotes it against the noise).
pub fn flags(cov: &Covariance, j: &DMatrix<f64>, free: &[usize], ctx: &Context) -> Vec<Flag> {
    let n = j.nrows().max(1) as f64;
    let mut out = Vec::new();
    for (p, &i) in free.iter().enumerate() {
        let s = cov.log_sigma[i];
        let name = PARAM_NAMES[i];
        if s.is_nan() || relative(s) > MAX_RELATIVE_SIGMA {
            // RMS change of the force for a 10 % change of the parameter, N.
            let rms = j.column(p).norm() / n.sqrt() * 1.1f64.ln();
            let size = if s.is_finite() && s <= 1000f64.ln() {
                format!(
                    "one sigma is x/ {:.2} ({:.0} %)",
                    s.exp(),
                    100.0 * relative(s)
                )
            } else {
                "the data do not determine it at all".into()
            };
            out.push(Flag {
                param: i,
                kind: FlagKind::Undetermined,
                reason: format!(
                    "{name}: {size}; a 10 % change moves the force by {rms:.2e} N RMS against \
                     {:.2e} N of noise: {}",
                    ctx.noise_sigma_n,
                    physics(i, ctx)
                ),
            });
            continue;
        }
        let worst = free
            .iter()
            .filter(|&&o| o != i)
            .map(|&o| (o, cov.correlation[i][o]))
            .filter(|(_, c)| c.abs() > MAX_CORRELATION)
            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()));
        if let Some((o, c)) = worst {
            let other = PARAM_NAMES[o];
            let reason = if relative(cov.log_sigma[o]) <= MAX_RELATIVE_SIGMA {
                format!(
                    "{name}: correlated with {other} (r = {c:+.3}): the data determine a \
                     combination of the two, not each; fix one of them, or add a test that \
                     separates them (a second loading speed)"
                )
            } else {
                format!(
                    "{name}: correlated with {other} (r = {c:+.3}), which the data do not \
                     determine: its one sigma ({:.1} %) holds with {other} at its fitted \
                     value; fix {other} at a known value and refit, or measure what \
                     determines it",
                    100.0 * relative(s)
                )
            };
            out.push(Flag {
                param: i,
                kind: FlagKind::Correlated(o),
                reason,
            });
        }
    }
    out
}

/// The error along one parameter: at each of [`PROFILE_FACTORS`] times its fitted value,
/// the other free parameters refitted (Levenberg-Marquardt from the optimum). Its
/// one-sigma range is where the sum of squares is within one noise variance of its
/// smallest value (`delta chi^2 <= 1`), which holds also where the model is not linear in
/// the parameter.
#[derive(Debug, Clone)]
pub struct Profile {
    /// Index into [`PARAM_NAMES`].
    pub param: usize,
    /// The points, in increasing value.
    pub points: Vec<ProfilePoint>,
    /// The noise variance the sums of squares are measured against, N^2.
    pub noise_var: f64,
}

/// One point of a [`Profile`].
#[derive(Debug, Clone, Copy)]
pub struct ProfilePoint {
    /// The parameter's value (its unit).
    pub value: f64,
    /// The sum of squared residuals with the others refitted, N^2; infinite where the
    /// scene does not simulate (an unstable step).
    pub ssr: f64,
    /// The mean absolute error there, N.
    pub mae_n: f64,
}

impl Profile {
    /// `delta chi^2` of each point: its sum of squares over the smallest, in noise
    /// variances.
    pub fn delta_chi2(&self) -> Vec<f64> {
        let lo = self
            .points
            .iter()
            .map(|p| p.ssr)
            .fold(f64::INFINITY, f64::min);
        self.points
            .iter()
            .map(|p| (p.ssr - lo) / self.noise_var)
            .collect()
    }

    /// The one-sigma range `(low, high)` from the profile: the hull of the points within
    /// one noise variance of the smallest sum of squares, each end interpolated to the
    /// neighbouring point outside (linearly in `sqrt(delta chi^2)`, which is linear in
    /// the distance where the model is), and `None` where the profile stays within one
    /// noise variance to the end of the profiled range (a factor 4 from the fit): the data
    /// do not bound it on that side.
    pub fn one_sigma_range(&self) -> (Option<f64>, Option<f64>) {
        let d = self.delta_chi2();
        let inside: Vec<usize> = (0..d.len()).filter(|&i| d[i] <= 1.0).collect();
        let (Some(&first), Some(&last)) = (inside.first(), inside.last()) else {
            return (None, None);
        };
        let cross = |i: usize, j: usize| {
            // Between point i (inside) and j (outside), in log value.
            let (a, b) = (self.points[i].value.ln(), self.points[j].value.ln());
            let t = if d[j].is_finite() {
                (1.0 - d[i].sqrt()) / (d[j].sqrt() - d[i].sqrt())
            } else {
                0.0
            };
            (a + t * (b - a)).exp()
        };
        let lo = (first > 0).then(|| cross(first, first - 1));
        let hi = (last + 1 < d.len()).then(|| cross(last, last + 1));
        (lo, hi)
    }

    /// Whether the profile confirms that the data do not determine the parameter: its
    /// one-sigma range spans more than the 50 % flag (a factor 1.5 either way), or is
    /// unbounded on a side.
    pub fn undetermined(&self) -> bool {
        match self.one_sigma_range() {
            (Some(lo), Some(hi)) => hi / lo > (1.0 + MAX_RELATIVE_SIGMA).powi(2),
            _ => true,
        }
    }
}

/// Profiles of `params` about the optimum `best` (the points in parallel).
pub fn profiles(
    obj: &Objective,
    free: &[usize],
    best: &[f64; NP],
    params: &[usize],
    settings: LmSettings,
) -> Vec<Profile> {
    params
        .iter()
        .map(|&i| {
            let rest: Vec<usize> = free.iter().copied().filter(|&o| o != i).collect();
            let points = PROFILE_FACTORS
                .par_iter()
                .map(|f| {
                    let mut p = *best;
                    p[i] *= f;
                    let r = if rest.is_empty() {
                        obj.residuals(&p)
                    } else {
                        let cancel = AtomicBool::new(false);
                        let run = lm::run(obj, &rest, p, settings, &cancel);
                        run.simulated.then_some(run.residuals)
                    };
                    match r {
                        Some(r) => ProfilePoint {
                            value: p[i],
                            ssr: ssr(&r),
                            mae_n: mae(&r),
                        },
                        None => ProfilePoint {
                            value: p[i],
                            ssr: f64::INFINITY,
                            mae_n: f64::INFINITY,
                        },
                    }
                })
                .collect();
            Profile {
                param: i,
                points,
                noise_var: settings.noise_sigma_n.powi(2).max(f64::MIN_POSITIVE),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn covariance_of_a_linear_model_matches_the_closed_form() {
        // r = J x - y with J's columns orthogonal: var_i = s^2 / |J_i|^2, no correlation;
        // a third column equal to the first is undetermined.
        let n = 10;
        let j = DMatrix::from_fn(n, 2, |i, c| if c == 0 { 1.0 } else { i as f64 - 4.5 });
        let r: Vec<f64> = (0..n)
            .map(|i| if i % 2 == 0 { 0.1 } else { -0.1 })
            .collect();
        let cov = covariance(&j, &r, &[2, 4]);
        let s2 = 0.1f64 * 0.1 * n as f64 / (n - 2) as f64;
        let c1: f64 = (0..n).map(|i| (i as f64 - 4.5).powi(2)).sum();
        assert!((cov.log_sigma[2] - (s2 / n as f64).sqrt()).abs() < 1e-12);
        assert!((cov.log_sigma[4] - (s2 / c1).sqrt()).abs() < 1e-12);
        assert!(cov.correlation[2][4].abs() < 1e-12);
        assert_eq!(cov.log_sigma[0], 0.0);
        let j3 = DMatrix::from_fn(n, 3, |i, c| if c == 1 { i as f64 - 4.5 } else { 1.0 });
        let cov = covariance(&j3, &r, &[0, 1, 2]);
        assert!(cov.log_sigma[0].is_infinite() && cov.log_sigma[2].is_infinite());
        assert!(cov.log_sigma[1].is_finite());
        let ctx = Context {
            noise_sigma_n: 0.1,
            penetration_m: 1e-5,
            travel_m: 0.02,
        };
        let f = flags(&cov, &j3, &[0, 1, 2], &ctx);
        assert_eq!(f.iter().map(|f| f.param).collect::<Vec<_>>(), vec![0, 2]);
        assert!(
            f[0].reason.contains("much stiffer than the object"),
            "{f:?}"
        );
    }

    #[test]
    fn strongly_correlated_parameters_are_flagged_by_correlation() {
        let n = 50;
        let j = DMatrix::from_fn(n, 2, |i, c| {
            let t = i as f64 / n as f64;
            if c == 0 { 1.0 + t } else { 1.0 + 1.02 * t }
        });
        let r: Vec<f64> = (0..n).map(|i| 1e-4 * ((i * 7) % 5) as f64 - 2e-4).collect();
        let cov = covariance(&j, &r, &[2, 3]);
        assert!(cov.correlation[2][3] < -0.95 || cov.correlation[2][3] > 0.95);
        let ctx = Context {
            noise_sigma_n: 1e-4,
            penetration_m: 0.0,
            travel_m: 0.02,
        };
        let f = flags(&cov, &j, &[2, 3], &ctx);
        assert_eq!(f.len(), 2, "{f:?}");
        assert!(
            f.iter()
                .all(|f| f.reason.contains("correlated with") || f.reason.contains("one sigma")),
            "{f:?}"
        );
    }
}
