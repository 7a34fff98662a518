//! `rheotouch run` (and the bare `rheotouch`): a scene on the chosen backend, its summary, table, CSV, plot, VTK snapshots and frames.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::Args;

use rheotouch::Scene;
use rheotouch::output::columns::{self, Column, Quantity};
use rheotouch::output::{ForceCsv, plot, vtk};
use rheotouch::run::{Progress, RunObserver, run_scene};
use rheotouch::view::Frames;

use super::*;

#[derive(Args, Debug, Default)]
pub struct RunArgs {
    /// Scene file (TOML). Default: the embedded paper experiment.
    pub scene: Option<PathBuf>,
    /// Write the force record as CSV (t, then <name>_fx,_fy,_fz[,_pen] in N and m).
    #[arg(long, value_name = "FILE.csv")]
    pub out: Option<PathBuf>,
    /// Write lattice snapshots as VTK files into this folder (created if missing).
    #[arg(long, value_name = "DIR")]
    pub vtk: Option<PathBuf>,
    /// Simulated time between VTK snapshots, s.
    #[arg(long, value_name = "S", default_value_t = 0.1)]
    pub vtk_every: f64,
    /// Draw the force waveform into an SVG file.
    #[arg(long, value_name = "FILE.svg")]
    pub plot: Option<PathBuf>,
    /// Render PNG frames of the run into this folder (offscreen, no window; needs a GPU
    /// adapter, lavapipe will do).
    #[arg(long, value_name = "DIR")]
    pub frames: Option<PathBuf>,
    /// Frames per simulated second for --frames.
    #[arg(long, value_name = "HZ", default_value_t = 30.0)]
    pub frame_rate: f64,
    /// Frame size for --frames, pixels.
    #[arg(long, value_name = "WxH", default_value = "960x540")]
    pub frame_size: String,
    /// Draw the links as a wireframe in the frames.
    #[arg(long)]
    pub wireframe: bool,
    /// The frames' camera: azimuth and elevation in degrees and optionally the distance
    /// in m (azimuth 0: the eye on the -y side, 90: on the +x side). Default: looking at
    /// the side the first distance or volume tool acts on.
    #[arg(long, value_name = "AZ,EL[,DIST]")]
    pub camera: Option<String>,
    /// What colours the object in the frames: displacement magnitude (m), penetration
    /// depth into a tool (m), the volume term's pressure (Pa), or plain.
    #[arg(long, value_name = "MAP", default_value = "displacement")]
    pub colour: String,
    /// Draw the viewer's panel into the frames: scene, time, backend, the first tool's
    /// force and its plot (N against s), the material and penalty with units.
    #[arg(long)]
    pub overlay: bool,
    /// Print only the summary line.
    #[arg(long, short)]
    pub quiet: bool,
    /// Which stepper: the GPU when a hardware adapter exists, else the CPU with a notice
    /// (auto); the GPU or fail, software adapters included (gpu); the f64 CPU reference
    /// (cpu).
    #[arg(long, value_enum, default_value_t = Backend::Auto)]
    pub backend: Backend,
}

pub fn run(args: RunArgs) -> Result<()> {
    let (scene, name) = match &args.scene {
        Some(p) => (Scene::from_path(p)?, p.display().to_string()),
        None => (
            Scene::default_scene(),
            "<default: paper experiment>".to_string(),
        ),
    };
    if !(args.vtk_every > 0.0 && args.vtk_every.is_finite()) {
        anyhow::bail!("--vtk-every must be a positive number of seconds");
    }
    let inputs: Vec<&Path> = args.scene.iter().map(|p| p.as_path()).collect();
    if let Some(p) = &args.out {
        check_output("--out", p, None, &inputs)?;
    }
    if let Some(p) = &args.plot {
        check_output("--plot", p, Some("svg"), &inputs)?;
    }
    let files: Vec<(&str, &Path)> = [("--out", &args.out), ("--plot", &args.plot)]
        .into_iter()
        .filter_map(|(f, p)| Some((f, p.as_deref()?)))
        .collect();
    check_distinct(&files)?;
    for (flag, d) in [("--vtk", &args.vtk), ("--frames", &args.frames)] {
        if let Some(d) = d {
            check_output_dir(flag, d)?;
        }
    }
    let stepper_result = make_stepper(args.backend, &scene);
    let mut stepper = stepper_result?;
    let lattice = &stepper.model().lattice;
    let (nodes, links) = (lattice.node_count(), lattice.link_count());
    outln!(
        "rheotouch: scene {name}: {nodes} nodes, {links} links ({:?}), step {:e} s, {} s simulated",
        scene.object.neighbours,
        stepper.step_s(),
        scene.simulation.duration
    );
    outln!("backend: {}", stepper.backend_name());
    if let Some(n) = rheotouch::run::long_run_notice(&scene, stepper.model()) {
        eprintln!("notice: {n}; Ctrl-C stops it with the rows so far kept");
    }

    if args.overlay && args.frames.is_none() {
        anyhow::bail!("--overlay draws into the frames: give --frames DIR as well");
    }
    let mut csv = match &args.out {
        Some(p) => Some(ForceCsv::create(p, &columns::columns(stepper.model()))?),
        None => None,
    };
    let mut vtk = match &args.vtk {
        Some(dir) => Some(vtk::Snapshots::new(dir, args.vtk_every, stepper.as_ref())?),
        None => None,
    };
    let mut frames = match &args.frames {
        Some(dir) => {
            if !(args.frame_rate > 0.0 && args.frame_rate.is_finite()) {
                anyhow::bail!("--frame-rate must be a positive number of frames per second");
            }
            let (w, h) = parse_size(&args.frame_size)?;
            let mut fw = rheotouch::view::FrameWriter::new(stepper.as_ref(), dir, w, h)?;
            fw.options.wireframe = args.wireframe;
            fw.options.colour = super::parse_colour(&args.colour, stepper.model())?;
            if let Some(c) = &args.camera {
                let angles = rheotouch::view::camera::CameraAngles::parse(c)
                    .map_err(|e| anyhow::anyhow!("--camera {e}"))?;
                fw.camera = angles.apply(fw.camera);
            }
            if args.overlay {
                fw.enable_overlay(&name, stepper.as_ref());
            }
            Some(Frames::new(fw, args.frame_rate))
        }
        None => None,
    };
    let cols = columns::columns(stepper.model());
    // A bounded copy for the table and the plot (the CSV streams every row).
    let mut record: rheotouch::output::Thinned = rheotouch::output::Thinned::default();
    let mut progress = Progress::new(&scene, std::io::stderr().is_terminal() && !args.quiet);
    let mut observers: Vec<&mut dyn RunObserver> = vec![&mut record, &mut progress];
    if let Some(c) = csv.as_mut() {
        observers.push(c);
    }
    if let Some(f) = frames.as_mut() {
        observers.push(f);
    }
    if let Some(v) = vtk.as_mut() {
        observers.push(v);
    }
    let outcome = run_scene(&scene, stepper.as_mut(), &mut observers);
    drop(observers);
    // The CSV goes into place whole (every row written), or after a failed write its whole
    // rows are kept beside the old file and that error is the one reported.
    let rows_written = csv.as_mut().map(|c| c.finish()).transpose()?;
    let summary = match outcome {
        Ok(s) => s,
        Err(e) => {
            if let (Some(p), Some(n)) = (&args.out, rows_written) {
                eprintln!(
                    "note: the {n} rows computed before the error are kept in {}",
                    p.display()
                );
            }
            return Err(e.into());
        }
    };

    outln!(
        "steps {}, wall {:.3} s, {:.0} steps/s ({:.1} M link-updates/s), peak force {:.4} N at t = {:.3} s",
        summary.steps,
        summary.wall_s,
        summary.steps_per_s(),
        summary.steps_per_s() * links as f64 / 1e6,
        summary.peak_force_n,
        summary.peak_time_s
    );
    for u in
        rheotouch::contact::resolution::under_resolved(stepper.model(), &summary.peak_penetration)
    {
        eprintln!("warning: {}", u.message());
    }
    if !args.quiet {
        if let Some(line) = chatter_line(&stepper.model().tool_names(), &summary.chatter) {
            outln!("{line}");
        }
        print_table(
            &cols,
            record.rows(),
            table_every_s(scene.simulation.duration),
        )?;
    }
    if let (Some(p), Some(n)) = (&args.out, rows_written) {
        outln!("wrote {n} rows to {}", p.display());
    } else if !args.quiet {
        outln!("(use `rheotouch run --out FILE.csv` to save the whole force record)");
    }
    if let (Some(v), Some(dir)) = (&vtk, &args.vtk) {
        outln!("wrote {} VTK snapshots to {}", v.written, dir.display());
    }
    if let (Some(Frames { writer: fw, .. }), Some(dir)) = (&frames, &args.frames) {
        outln!("wrote {} PNG frames to {}", fw.written, dir.display());
        if !fw.missing_glyphs().is_empty() {
            eprintln!(
                "warning: the overlay's fonts have no glyph for {:?} (drawn as boxes)",
                fw.missing_glyphs()
            );
        }
    }
    if let Some(p) = &args.plot {
        write_plot(p, &name, &cols, record.rows())?;
        if record.stride() > 1 {
            outln!(
                "wrote plot {} (every {}th of the {} rows)",
                p.display(),
                record.stride(),
                record.len()
            );
        } else {
            outln!("wrote plot {}", p.display());
        }
    }
    Ok(())
}

/// The table's interval, s: 0.5 s, or for a run longer than 20 s a round interval giving
/// about 40 lines.
pub fn table_every_s(duration_s: f64) -> f64 {
    if duration_s.is_nan() || duration_s <= 20.0 || !duration_s.is_finite() {
        return 0.5;
    }
    let raw = duration_s / 40.0;
    let decade = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * decade)
        .find(|v| *v >= raw)
        .unwrap_or(10.0 * decade)
}

/// Prints the magnitude of each tool and constraint force every `every_s` seconds.
pub fn print_table(cols: &[Column], record: &[Vec<f64>], every_s: f64) -> Result<()> {
    let groups = columns::force_groups(cols);
    if groups.is_empty() {
        return Ok(());
    }
    let mut line = format!("{:>8}", "t (s)");
    for (n, _) in &groups {
        line += &format!(" {:>16}", format!("|{n}| (N)"));
    }
    outln!("{line}");
    let mut next = 0.0;
    for r in record {
        if r[0] + 1e-9 < next {
            continue;
        }
        next += every_s;
        let mut line = format!("{:>8.3}", r[0]);
        for &(_, i) in &groups {
            let m = (r[i] * r[i] + r[i + 1] * r[i + 1] + r[i + 2] * r[i + 2]).sqrt();
            line += &format!(" {m:>16.5}");
        }
        outln!("{line}");
    }
    Ok(())
}

/// Draws every force component of the record that is not negligibly small.
pub fn write_plot(path: &Path, name: &str, cols: &[Column], record: &[Vec<f64>]) -> Result<()> {
    let force_cols: Vec<usize> = cols
        .iter()
        .enumerate()
        .filter(|(_, c)| c.quantity == Quantity::Force)
        .map(|(i, _)| i)
        .collect();
    let peak = |i: usize| record.iter().map(|r| r[i].abs()).fold(0.0, f64::max);
    let global = force_cols.iter().map(|&i| peak(i)).fold(0.0, f64::max);
    let series: Vec<(String, Vec<(f64, f64)>)> = force_cols
        .into_iter()
        .filter(|&i| peak(i) > 1e-6 * global && global > 0.0)
        .map(|i| {
            (
                cols[i].name(),
                record.iter().map(|r| (r[0], r[i])).collect(),
            )
        })
        .collect();
    plot::force_plot(path, &format!("rheotouch: {name}"), &series)?;
    Ok(())
}

/// The run's chatter per touching tool: the largest second difference of its force between
/// consecutive output samples as a percentage of its peak, and when (`None` when no tool
/// touched).
fn chatter_line(names: &[&str], chatter: &[rheotouch::Chatter]) -> Option<String> {
    let parts: Vec<String> = names
        .iter()
        .zip(chatter)
        .filter(|(_, c)| c.peak_n > 0.0)
        .map(|(n, c)| {
            format!(
                "{n} {:.2} % of {:.4} N at t = {:.3} s ({:.2} % off keyframe corners)",
                100.0 * c.relative(),
                c.peak_n,
                c.at_s,
                100.0 * c.relative_off_corners()
            )
        })
        .collect();
    (!parts.is_empty()).then(|| {
        format!(
            "chatter (largest second difference of force between samples, of the peak): {}",
            parts.join("; ")
        )
    })
}
