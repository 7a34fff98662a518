//! The force waveform as an SVG line plot (plotters).

use std::path::Path;

use plotters::prelude::*;

use crate::error::{Error, Result};

/// Draws `series` (label, points of time s and force N) into an SVG file.
pub fn force_plot(path: &Path, title: &str, series: &[(String, Vec<(f64, f64)>)]) -> Result<()> {
    let err = |m: String| Error::Output {
        path: path.display().to_string(),
        message: m,
    };
    match path.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("svg") => {}
        _ => {
            return Err(err(
                "plots are written as SVG: give a file name ending in .svg".into(),
            ));
        }
    }
    let (mut t0, mut t1, mut f0, mut f1) = (f64::MAX, f64::MIN, 0.0f64, 0.0f64);
    for (_, pts) in series {
        for &(t, f) in pts {
            t0 = t0.min(t);
            t1 = t1.max(t);
            f0 = f0.min(f);
            f1 = f1.max(f);
        }
    }
    if t0 >= t1 {
        t0 = 0.0;
        t1 = 1.0;
    }
    let pad = 0.05 * (f1 - f0).max(1e-9);
    // Drawn into memory, then written whole (crate::output::atomic).
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (960, 540)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(t0..t1, (f0 - pad)..(f1 + pad))
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc("force (N)")
            .draw()
            .map_err(|e| err(e.to_string()))?;
        for (i, (label, pts)) in series.iter().enumerate() {
            let colour = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(2)))
                .map_err(|e| err(e.to_string()))?
                .label(label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
        }
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    crate::output::atomic::write(path, svg.as_bytes())
}
