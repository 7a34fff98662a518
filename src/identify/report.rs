//! The identification report: parameters with uncertainties, the paper's metric per phase,
//! and a plot of measured against simulated force.

use std::fmt::Write as _;
use std::path::Path;

use super::fit::{Fit, PARAM_NAMES, with_params};
use super::measured::Measured;
use super::problem::simulate_on;
use super::uncertainty::{FlagKind, MAX_CORRELATION, MAX_RELATIVE_SIGMA, relative};
use crate::error::{Error, Result};
use crate::scene::Scene;

/// A determined parameter whose relative one sigma exceeds this is called weak in the
/// report: the data bound it, but not to 10 %.
pub const WEAK_SIGMA: f64 = 0.1;

/// A relative one-sigma error in words.
fn sigma_text(sig: f64) -> String {
    if sig.is_nan() {
        "not computed (interrupted)".to_string()
    } else if sig == 0.0 {
        "held fixed".to_string()
    } else if sig.is_finite() && sig <= 1000f64.ln() {
        format!("x/ {:.3} ({:.1} %)", sig.exp(), 100.0 * relative(sig))
    } else if sig.is_finite() {
        "over x/ 1000: not determined by the data".into()
    } else {
        "not determined by the data".into()
    }
}

/// The report as Markdown.
pub fn markdown(fit: &Fit, source: &str, wall_s: f64) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# rheotouch identification of {source}\n");
    let _ = writeln!(
        s,
        "| parameter | start | fitted | 1 sigma (relative) | flag |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|");
    for (i, name) in PARAM_NAMES.iter().enumerate() {
        if !fit.present[i] {
            continue;
        }
        let flag = match fit.flags.iter().find(|f| f.param == i) {
            Some(f) => match f.kind {
                FlagKind::Undetermined => "**not determined**".to_string(),
                FlagKind::Correlated(o) => format!("**correlated with {}**", PARAM_NAMES[o]),
                FlagKind::InSeriesWithMachine => "**in series with the machine**".to_string(),
            },
            None if fit.free.contains(&i) && relative(fit.log_sigma[i]) > WEAK_SIGMA => {
                "weak (one sigma over 10 %)".to_string()
            }
            None => String::new(),
        };
        let _ = writeln!(
            s,
            "| {name} ({}) | {:.6e} | {:.6e} | {} | {flag} |",
            fit.units[i],
            fit.initial[i],
            fit.params[i],
            sigma_text(fit.log_sigma[i])
        );
    }
    if fit.interrupted {
        let _ = writeln!(
            s,
            "\n**Interrupted by a signal**: these are the best parameters found so far, not \
             converged; the uncertainties were not computed. Run again to finish the fit."
        );
    } else if !fit.flags.iter().any(|f| f.kind.by_the_data()) {
        let _ = writeln!(
            s,
            "\nEvery fitted parameter is determined by the data (relative one sigma at most \
             {:.0} %, no correlation above {MAX_CORRELATION}).",
            100.0 * MAX_RELATIVE_SIGMA
        );
    } else {
        let _ = writeln!(
            s,
            "\n**Not determined by this measurement** (relative one sigma over {:.0} %, or a \
             correlation above {MAX_CORRELATION} with another parameter); do not trust these \
             values:\n",
            100.0 * MAX_RELATIVE_SIGMA
        );
        for f in fit.flags.iter().filter(|f| f.kind.by_the_data()) {
            let _ = writeln!(s, "- {}", f.reason);
        }
    }
    for f in fit.flags.iter().filter(|f| !f.kind.by_the_data()) {
        let _ = writeln!(s, "\n**What the data cannot tell apart**: {}.", f.reason);
    }
    if fit.free.len() > 1 {
        let _ = writeln!(s, "\nCorrelations of the fitted log-parameters:\n");
        let _ = write!(s, "| |");
        for &j in &fit.free {
            let _ = write!(s, " {} |", PARAM_NAMES[j]);
        }
        let _ = write!(s, "\n|---|");
        for _ in &fit.free {
            let _ = write!(s, "---|");
        }
        let _ = writeln!(s);
        for &i in &fit.free {
            let _ = write!(s, "| {} |", PARAM_NAMES[i]);
            for &j in &fit.free {
                let c = fit.correlation[i][j];
                if c.is_finite() {
                    let _ = write!(s, " {c:+.3} |");
                } else {
                    let _ = write!(s, " - |");
                }
            }
            let _ = writeln!(s);
        }
    }
    let p = &fit.phases;
    let _ = writeln!(s, "\nMean absolute force error (the paper's metric):\n");
    let _ = writeln!(s, "| phase | window (s) | error (N) |");
    let _ = writeln!(s, "|---|---|---|");
    let _ = writeln!(
        s,
        "| loading | {:.3} - {:.3} | {:.4} |",
        p.loading.0, p.loading.1, fit.mae_loading_n
    );
    let _ = writeln!(
        s,
        "| holding | {:.3} - {:.3} | {:.4} |",
        p.holding.0, p.holding.1, fit.mae_holding_n
    );
    let _ = writeln!(
        s,
        "| loading + holding | {:.3} - {:.3} | {:.4} |",
        p.loading.0, p.holding.1, fit.mae_overall_n
    );
    let _ = writeln!(s, "| (before fitting) | | {:.4} |", fit.mae_initial_n);
    let _ = writeln!(
        s,
        "| noise floor of the data | | {:.4} |",
        fit.noise_floor_n
    );
    let ratio = if fit.noise_floor_n > 0.0 {
        format!(
            "{:.2} times the noise floor",
            fit.mae_overall_n / fit.noise_floor_n
        )
    } else {
        "the data show no noise".into()
    };
    let _ = writeln!(
        s,
        "\nThe noise floor is the error a perfect model leaves, `sigma sqrt(2/pi)`, with the \
         noise's sigma = {:.3e} N estimated from the data's third differences; the fit is at \
         {ratio}. The paper reports 4.21 N (distance penalty) and 3.18 N (volume penalty) \
         against its measurement.",
        fit.noise_sigma_n
    );
    if fit.compliance_m_per_n > 0.0 {
        let _ = writeln!(
            s,
            "\nThe testing machine's compliance, {:.3e} m/N, was simulated in series with \
             every tool (`--compliance`): `lambda` is the contact's own.",
            fit.compliance_m_per_n
        );
    }
    let _ = writeln!(
        s,
        "\nOptimiser: {}; {}. {} simulations in {wall_s:.1} s (CPU backend). Uncertainties \
         are one standard error of each parameter's logarithm, `s^2 (J^T J)^-1` with the \
         Jacobian at the optimum and `s^2` the residual variance.",
        fit.method.name(),
        fit.stop,
        fit.evaluations
    );
    if fit.starts.len() > 1 {
        let _ = writeln!(s, "\n| start | mean error (N) | iterations | stopped |");
        let _ = writeln!(s, "|---|---|---|---|");
        for (k, st) in fit.starts.iter().enumerate() {
            let _ = writeln!(
                s,
                "| {} | {:.4} | {} | {} |",
                if k == 0 { "chosen" } else { "other" },
                st.mae_n,
                st.iterations,
                st.stop
            );
        }
    }
    for pr in &fit.profiles {
        let name = PARAM_NAMES[pr.param];
        let range = match pr.one_sigma_range() {
            (Some(lo), Some(hi)) => format!("{lo:.4e} to {hi:.4e}"),
            (None, Some(hi)) => format!("below the profiled range to {hi:.4e}"),
            (Some(lo), None) => format!("{lo:.4e} to beyond the profiled range"),
            (None, None) => "the whole profiled range (a factor 16)".into(),
        };
        let verdict = if pr.undetermined() {
            "the data do not determine it"
        } else {
            "the data determine it"
        };
        let _ = writeln!(
            s,
            "\nProfile of {name} (the other parameters refitted at each value; `delta chi^2` is \
             the rise of the sum of squares in noise variances, 1 = one standard error): one \
             sigma spans {range}: {verdict}.\n"
        );
        let _ = writeln!(
            s,
            "| {name} ({}) | delta chi^2 | mean absolute error (N) |",
            fit.units[pr.param]
        );
        let _ = writeln!(s, "|---|---|---|");
        for (p, d) in pr.points.iter().zip(pr.delta_chi2()) {
            if p.ssr.is_finite() {
                let _ = writeln!(s, "| {:.4e} | {d:.2} | {:.5} |", p.value, p.mae_n);
            } else {
                let _ = writeln!(s, "| {:.4e} | does not simulate (unstable) | - |", p.value);
            }
        }
    }
    s
}

/// Writes `report.md` and `fit.svg` (measured, start and fitted force) into `dir` (only
/// `report.md` after a signal).
pub fn write(
    dir: &Path,
    scene: &Scene,
    m: &Measured,
    fit: &Fit,
    tool: usize,
    source: &str,
    wall_s: f64,
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let md = dir.join("report.md");
    crate::output::atomic::write(&md, markdown(fit, source, wall_s).as_bytes())?;
    if fit.interrupted {
        // The plot takes two simulations, which a stop request ends at once.
        return Ok(());
    }
    let end = *m.time_s.last().unwrap_or(&0.0);
    let c = fit.compliance_m_per_n;
    let (t0, f0) = simulate_on(scene, tool, end, c)?;
    let (t1, f1) = simulate_on(&with_params(scene, &fit.params), tool, end, c)?;
    let series = vec![
        (
            "measured".to_string(),
            m.time_s
                .iter()
                .copied()
                .zip(m.force_n.iter().copied())
                .collect(),
        ),
        ("start".to_string(), t0.into_iter().zip(f0).collect()),
        ("fitted".to_string(), t1.into_iter().zip(f1).collect()),
    ];
    crate::output::plot::force_plot(
        &dir.join("fit.svg"),
        &format!("identification: {source}"),
        &series,
    )
}
