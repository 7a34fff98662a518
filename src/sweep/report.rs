//! A sweep's outputs: the Markdown table with its real-time summary, the CSV and the plot
//! of wall time against error with the Pareto front.

use std::path::Path;

use super::{CORNER_WINDOW_S, SweepRow};
use crate::error::{Error, Result};

fn opt(v: Option<f64>, f: impl Fn(f64) -> String) -> String {
    v.map(f).unwrap_or_else(|| "-".into())
}

/// The Markdown table of `rows`, with the summary lines: per backend, the settings that
/// keep 1 kHz real time under `max_error`, and the finest lattice that does.
pub fn markdown(rows: &[SweepRow], max_error: f64, machine: &str) -> String {
    let mut s = String::new();
    s.push_str(&format!("Sweep on {machine}. Error: largest force difference from the reference over the run, relative to its peak (RMS in brackets); `off corners`: the largest outside the {:.0} ms after each keyframe corner; `chatter`: the largest second difference of a tool's force between samples, of its peak, off corners. `*`: on the Pareto front. `RT`: 1 kHz force updates (dt <= 1 ms) in real time with error under {:.0} %.\n\n", CORNER_WINDOW_S * 1e3, 100.0 * max_error));
    s.push_str("| scene | penalty | weights | divisions | nodes | integrator | dt (ms) | voxel (mm) | backend | s per sim s | error % (RMS) | off corners % | chatter % | CG it/step | status | |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {}x{}x{} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {}{} |\n",
            r.scene,
            r.penalty,
            r.link_weights,
            r.divisions[0],
            r.divisions[1],
            r.divisions[2],
            r.nodes,
            r.integrator,
            r.dt_s * 1e3,
            opt(r.voxel_m, |v| format!("{}", v * 1e3)),
            r.backend,
            opt(r.wall_per_sim_s, |w| format!("{w:.3}")),
            match (r.max_error, r.rms_error) {
                (Some(m), Some(q)) => format!("{:.2} ({:.2})", 100.0 * m, 100.0 * q),
                _ => "-".into(),
            },
            opt(r.max_error_smooth, |e| format!("{:.2}", 100.0 * e)),
            opt(r.chatter, |e| format!("{:.2}", 100.0 * e)),
            opt(r.cg_iterations, |c| format!("{c:.1}")),
            r.status,
            if r.pareto { "*" } else { "" },
            if r.meets(max_error) { " RT" } else { "" },
        ));
    }
    s.push('\n');
    let mut backends: Vec<&str> = rows.iter().map(|r| r.backend.as_str()).collect();
    backends.dedup();
    backends.sort();
    backends.dedup();
    for b in backends {
        let ok: Vec<&SweepRow> = rows
            .iter()
            .filter(|r| r.backend == b && r.meets(max_error))
            .collect();
        match ok.iter().max_by_key(|r| r.nodes) {
            Some(best) => {
                let fastest = ok
                    .iter()
                    .filter(|r| r.nodes == best.nodes)
                    .min_by(|a, c| a.wall_per_sim_s.partial_cmp(&c.wall_per_sim_s).unwrap())
                    .unwrap();
                s.push_str(&format!(
                    "- {b}: {} of {} runs keep 1 kHz real time under {:.0} % error; the finest lattice that does is {}x{}x{} ({} nodes), {} at dt = {} ms: {:.3} s per simulated second, {:.2} % error.\n",
                    ok.len(),
                    rows.iter().filter(|r| r.backend == b).count(),
                    100.0 * max_error,
                    best.divisions[0],
                    best.divisions[1],
                    best.divisions[2],
                    best.nodes,
                    fastest.integrator,
                    fastest.dt_s * 1e3,
                    fastest.wall_per_sim_s.unwrap(),
                    100.0 * fastest.max_error.unwrap()
                ));
            }
            None => s.push_str(&format!(
                "- {b}: no run keeps 1 kHz real time under {:.0} % error.\n",
                100.0 * max_error
            )),
        }
    }
    s
}

/// Writes `rows` as CSV.
pub fn write_csv(path: &Path, rows: &[SweepRow]) -> Result<()> {
    let err = |m: String| Error::Output {
        path: path.display().to_string(),
        message: m,
    };
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "scene",
        "penalty",
        "refinement",
        "nx",
        "ny",
        "nz",
        "nodes",
        "integrator",
        "dt_s",
        "voxel_m",
        "backend",
        "status",
        "wall_per_sim_s",
        "max_error",
        "rms_error",
        "max_error_off_corners",
        "link_weights",
        "cg_iterations",
        "chatter",
        "pareto",
    ])
    .map_err(|e| err(e.to_string()))?;
    let o = |v: Option<f64>| v.map(|x| format!("{x:e}")).unwrap_or_default();
    for r in rows {
        w.write_record([
            r.scene.clone(),
            r.penalty.clone(),
            r.refinement.to_string(),
            r.divisions[0].to_string(),
            r.divisions[1].to_string(),
            r.divisions[2].to_string(),
            r.nodes.to_string(),
            r.integrator.clone(),
            format!("{:e}", r.dt_s),
            o(r.voxel_m),
            r.backend.clone(),
            r.status.clone(),
            o(r.wall_per_sim_s),
            o(r.max_error),
            o(r.rms_error),
            o(r.max_error_smooth),
            r.link_weights.clone(),
            o(r.cg_iterations),
            o(r.chatter),
            r.pareto.to_string(),
        ])
        .map_err(|e| err(e.to_string()))?;
    }
    let bytes = w.into_inner().map_err(|e| err(e.to_string()))?;
    crate::output::atomic::write(path, &bytes)
}

/// Draws wall time per simulated second against the largest error (log-log), one colour
/// per backend and integrator, the Pareto front as a line, into an SVG file.
pub fn plot(path: &Path, rows: &[SweepRow], title: &str) -> Result<()> {
    use plotters::prelude::*;
    let err = |m: String| Error::Output {
        path: path.display().to_string(),
        message: m,
    };
    let pts: Vec<(&SweepRow, f64, f64)> = rows
        .iter()
        .filter_map(|r| {
            let (w, e) = r.wall_per_sim_s.zip(r.max_error)?;
            Some((r, w.max(1e-6), (100.0 * e).max(1e-4)))
        })
        .collect();
    let (mut w0, mut w1, mut e0, mut e1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(_, w, e) in &pts {
        w0 = w0.min(w);
        w1 = w1.max(w);
        e0 = e0.min(e);
        e1 = e1.max(e);
    }
    if pts.is_empty() {
        (w0, w1, e0, e1) = (1e-3, 1.0, 1e-2, 100.0);
    }
    // Drawn into memory, then written whole (crate::output::atomic).
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (960, 640)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(64)
            .build_cartesian_2d(
                (e0 / 2.0..e1 * 2.0).log_scale(),
                (w0 / 2.0..w1 * 2.0).log_scale(),
            )
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("largest force error, % of the reference peak")
            .y_desc("wall time per simulated second, s")
            .draw()
            .map_err(|e| err(e.to_string()))?;
        // One colour per backend and integrator, and per weighting when the rows compare them.
        let mut weightings: Vec<&str> = pts
            .iter()
            .map(|(r, _, _)| r.link_weights.as_str())
            .collect();
        weightings.sort();
        weightings.dedup();
        let key = |r: &SweepRow| {
            if weightings.len() > 1 {
                format!("{} {}, {} links", r.backend, r.integrator, r.link_weights)
            } else {
                format!("{} {}", r.backend, r.integrator)
            }
        };
        let mut groups: Vec<String> = pts.iter().map(|(r, _, _)| key(r)).collect();
        groups.sort();
        groups.dedup();
        for (gi, g) in groups.iter().enumerate() {
            let colour = Palette99::pick(gi).to_rgba();
            let series: Vec<(f64, f64)> = pts
                .iter()
                .filter(|(r, _, _)| &key(r) == g)
                .map(|&(_, w, e)| (e, w))
                .collect();
            chart
                .draw_series(series.iter().map(|&p| Circle::new(p, 5, colour.filled())))
                .map_err(|e| err(e.to_string()))?
                .label(g.clone())
                .legend(move |(x, y)| Circle::new((x, y), 5, colour.filled()));
        }
        let mut front: Vec<(f64, f64)> = pts
            .iter()
            .filter(|(r, _, _)| r.pareto)
            .map(|&(_, w, e)| (e, w))
            .collect();
        front.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap());
        chart
            .draw_series(LineSeries::new(front.clone(), BLACK.stroke_width(2)))
            .map_err(|e| err(e.to_string()))?
            .label("Pareto front")
            .legend(|(x, y)| {
                PathElement::new(vec![(x - 10, y), (x + 10, y)], BLACK.stroke_width(2))
            });
        chart
            .draw_series(
                front
                    .iter()
                    .map(|&p| Circle::new(p, 8, BLACK.stroke_width(1))),
            )
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(e.to_string()))?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    crate::output::atomic::write(path, svg.as_bytes())
}
