//! The identification report: parameters with uncertainties, the paper's metric per phase,
//! and a plot of measured against simulated force.

use std::fmt::Write as _;
use std::path::Path;

use super::fit::{Fit, PARAM_NAMES, PARAM_UNITS, simulate, with_params};
use super::measured::Measured;
use crate::error::{Error, Result};
use crate::scene::Scene;

/// The report as Markdown.
pub fn markdown(fit: &Fit, source: &str, wall_s: f64) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# rheotouch identification of {source}\n");
    let _ = writeln!(s, "| parameter | start | fitted | 1 sigma (relative) |");
    let _ = writeln!(s, "|---|---|---|---|");
    for i in 0..6 {
        let sig = fit.log_sigma[i];
        let rel = if sig == 0.0 {
            "held fixed".to_string()
        } else if sig.is_finite() {
            format!("x/ {:.3} ({:.1} %)", sig.exp(), 100.0 * sig)
        } else {
            "not determined by the data".into()
        };
        let _ = writeln!(
            s,
            "| {} ({}) | {:.6e} | {:.6e} | {rel} |",
            PARAM_NAMES[i], PARAM_UNITS[i], fit.initial[i], fit.params[i]
        );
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
        "\nThe paper reports 4.21 N (distance penalty) and 3.18 N (volume penalty) against its \
         measurement. {} simulations in {wall_s:.1} s (CPU backend). Uncertainties are one \
         standard error of each parameter's logarithm from the Jacobian of the residuals \
         (`s^2 (J^T J)^-1`); a parameter the force hardly depends on shows a large one.",
        fit.evaluations
    );
    s
}

/// Writes `report.md` and `fit.svg` (measured, start and fitted force) into `dir`.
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
    std::fs::write(&md, markdown(fit, source, wall_s)).map_err(|e| Error::io(&md, e))?;
    let end = *m.time_s.last().unwrap_or(&0.0);
    let (t0, f0) = simulate(scene, tool, end)?;
    let (t1, f1) = simulate(&with_params(scene, &fit.params), tool, end)?;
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
