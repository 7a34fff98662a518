//! The `rheotouch` command line.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};

use rheotouch::gpu::{GpuContext, GpuStepper, check_scene};
use rheotouch::output::{ForceCsv, csv_out, plot, vtk};
use rheotouch::run::run_scene;
use rheotouch::scene::DEFAULT_SCENE_TOML;
use rheotouch::{CpuStepper, Model, Scene, Stepper};
use std::sync::Arc;

/// Simulate soft rheological objects (dough, clay) pressed by rigid tools. With no
/// command, runs the embedded default scene (the paper's compression experiment).
#[derive(Parser, Debug)]
#[command(name = "rheotouch", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run a scene (the embedded default when none is given) and report its forces.
    Run(RunArgs),
    /// Print the default scene as commented TOML, a starting point for your own.
    Scene,
    /// Step bench lattices on each backend and print throughput.
    Bench(BenchArgs),
    /// Run a scene on both backends and compare positions and forces against tolerances.
    Check(CheckArgs),
    /// Watch the object deform live and drive a tool with the mouse (or a haptic device).
    View(ViewArgs),
    /// Speed against error: run scenes over lattice refinements, steps, integrators, voxel
    /// sizes and backends; write a Markdown and CSV table and a plot with the Pareto front.
    Sweep(SweepArgs),
    /// Fit lambda, mu, k, c1, c2 and the mass to a measured force waveform (CSV).
    Identify(IdentifyArgs),
    /// Write a synthetic measurement (CSV) from a scene, optionally with noise.
    Synth(SynthArgs),
    /// Drive a tool with a haptic device (1 kHz servo loop) and feel the contact force.
    Haptic(HapticArgs),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum DeviceArg {
    /// Replays the driven tool's keyframes (or --trajectory) in real time.
    Scripted,
    /// A PHANToM / Geomagic Touch through OpenHaptics (libHD.so, loaded at run time).
    Openhaptics,
}

#[derive(Args, Debug)]
struct HapticArgs {
    /// Scene file. Default: the paper's experiment (the device drives plate_left).
    scene: Option<PathBuf>,
    /// The haptic device.
    #[arg(long, value_enum, default_value_t = DeviceArg::Scripted)]
    device: DeviceArg,
    /// Servo rate, Hz (overrides the scene's haptic.rate).
    #[arg(long)]
    rate: Option<f64>,
    /// Stop after this many seconds (default: the scene's duration for a scripted device,
    /// until Ctrl-C for a real one).
    #[arg(long)]
    duration: Option<f64>,
    /// Write the loop statistics here as one JSON object.
    #[arg(long, value_name = "FILE.json")]
    stats: Option<PathBuf>,
    /// Write the per-tick record (time, device and scene position, force sent) here.
    #[arg(long, value_name = "FILE.csv")]
    ticks: Option<PathBuf>,
    /// Scripted device: a trajectory CSV (t, x, y, z in s and m, device frame) instead of
    /// the tool's keyframes.
    #[arg(long, value_name = "FILE.csv")]
    trajectory: Option<PathBuf>,
    /// OpenHaptics: the HD library to load (default libHD.so, or RHEOTOUCH_LIBHD).
    #[arg(long, value_name = "PATH")]
    libhd: Option<String>,
    /// Where the physics runs.
    #[arg(long, value_enum, default_value_t = Backend::Auto)]
    backend: Backend,
}

#[derive(Args, Debug)]
struct IdentifyArgs {
    /// The measured waveform: CSV with a header row (time, force, optionally distance).
    measured: PathBuf,
    /// The experiment's scene. Default: the paper's experiment.
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Write the fitted scene here (runnable with `rheotouch run`).
    #[arg(long, default_value = "fitted.toml")]
    out: PathBuf,
    /// Write report.md and fit.svg into this folder.
    #[arg(long, value_name = "DIR")]
    report: Option<PathBuf>,
    /// Time column (header name or 0-based index).
    #[arg(long)]
    time_col: Option<String>,
    /// Force column (header name or 0-based index).
    #[arg(long)]
    force_col: Option<String>,
    /// Displacement column (header name or 0-based index).
    #[arg(long)]
    disp_col: Option<String>,
    /// The tool whose force was measured (name). Default: the first tool.
    #[arg(long)]
    tool: Option<String>,
    /// Nelder-Mead iterations per stage and start.
    #[arg(long, default_value_t = 200)]
    iters: u64,
    /// Take the phases from the data (displacement or force) instead of the scene's motion.
    #[arg(long)]
    phases_from_data: bool,
    /// Hold these parameters at the scene's values (comma-separated: lambda, mu, k, c1,
    /// c2, mass), e.g. `--fix mass` for a weighed object.
    #[arg(long, value_delimiter = ',')]
    fix: Vec<String>,
}

#[derive(Args, Debug)]
struct SynthArgs {
    /// Scene to simulate. Default: the paper's experiment.
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Output CSV (`Time (s),Force (N),Distance (mm)`).
    #[arg(long)]
    out: PathBuf,
    /// Standard deviation of added Gaussian noise, N.
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
    /// Sample rate, Hz.
    #[arg(long, default_value_t = 100.0)]
    rate: f64,
    /// Seed of the noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Record until this time, s (default: the scene's duration).
    #[arg(long)]
    until: Option<f64>,
}

#[derive(Args, Debug)]
struct BenchArgs {
    /// Lattice divisions as NX,NY,NZ (repeatable). Default: 15,15,15, 31,31,31 and
    /// 63,63,63 (16^3, 32^3 and 64^3 points).
    #[arg(long, value_name = "NX,NY,NZ")]
    divisions: Vec<String>,
    /// Neighbourhood of the bench lattices.
    #[arg(long, value_enum, default_value_t = NeighboursArg::Full)]
    neighbours: NeighboursArg,
    /// Which backends to time.
    #[arg(long, value_enum, default_value_t = BenchBackend::Both)]
    backend: BenchBackend,
    /// Least wall time per row, s.
    #[arg(long, default_value_t = 1.0)]
    min_time: f64,
    /// Print one JSON object per row instead of the table.
    #[arg(long)]
    json: bool,
    /// Instead of step throughput: the contact report (PAPER.md Table 1): time per
    /// contact evaluation and force error of the distance and volume penalties.
    #[arg(long)]
    contact: bool,
    /// With --contact: how many times the reference refines the default lattice per axis.
    #[arg(long, default_value_t = 2, value_name = "N")]
    reference_refine: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum NeighboursArg {
    Axis,
    Face,
    Full,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum BenchBackend {
    Both,
    Cpu,
    Gpu,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum ViewDeviceArg {
    /// Drag the tool with the mouse; the force is shown, not felt.
    Mouse,
    /// Replays the driven tool's keyframes in real time.
    Scripted,
    /// A PHANToM / Geomagic Touch through OpenHaptics (libHD.so, loaded at run time).
    Openhaptics,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum ViewBackend {
    /// The CPU stepper (f64); positions uploaded once per frame.
    Cpu,
    /// The GPU stepper on the window's adapter; the vertex stage reads its buffer.
    Gpu,
}

#[derive(Args, Debug)]
struct ViewArgs {
    /// Scene file. Default: the paper's experiment (the device drives plate_left).
    scene: Option<PathBuf>,
    /// The device driving the scene's `[haptic]` tool.
    #[arg(long, value_enum, default_value_t = ViewDeviceArg::Mouse)]
    device: ViewDeviceArg,
    /// Physics backend.
    #[arg(long, value_enum, default_value_t = ViewBackend::Cpu)]
    backend: ViewBackend,
    /// OpenHaptics: path of libHD (default: RHEOTOUCH_LIBHD or libHD.so).
    #[arg(long)]
    libhd: Option<PathBuf>,
    /// Close the window after this many frames (smoke tests, frame-rate measurements).
    #[arg(long, value_name = "N")]
    frames_limit: Option<u64>,
    /// Where the overlay's CSV button writes the force record.
    #[arg(long, default_value = "view_forces.csv")]
    csv: PathBuf,
    /// Window size in logical pixels, WxH.
    #[arg(long, default_value = "1280x800")]
    size: String,
    /// Write the frame rate and loop rates as JSON here when the window closes.
    #[arg(long, value_name = "FILE.json")]
    stats: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct SweepArgs {
    /// Scene files (TOML); each is one row group (compare penalties by giving one scene
    /// per penalty). Default: the embedded paper experiment.
    scenes: Vec<PathBuf>,
    /// Lattice refinements over each scene's own divisions.
    #[arg(long, value_delimiter = ',', default_values_t = [0.5, 1.0, 1.5, 2.0])]
    refine: Vec<f64>,
    /// Integrator steps, s (each must divide the scene's output interval).
    #[arg(long, value_delimiter = ',', default_values_t = [1e-4, 2.5e-4, 5e-4, 1e-3])]
    dt: Vec<f64>,
    /// Integrators.
    #[arg(long, value_delimiter = ',', default_values_t = [String::from("symplectic"), String::from("implicit")])]
    integrator: Vec<String>,
    /// Voxel edges of the volume tools, m (default: each scene's own).
    #[arg(long, value_delimiter = ',')]
    voxel: Vec<f64>,
    /// Backends: cpu, gpu (skipped with a notice when there is no adapter).
    #[arg(long, value_delimiter = ',', default_values_t = [String::from("cpu"), String::from("gpu")])]
    backend: Vec<String>,
    /// Simulated time per run, s (default: each scene's duration).
    #[arg(long)]
    duration: Option<f64>,
    /// The reference's refinement over the finest lattice of the grid.
    #[arg(long, default_value_t = 1.0)]
    reference_refine: f64,
    /// Error bound of the real-time summary, relative.
    #[arg(long, default_value_t = 0.05)]
    max_error: f64,
    /// Output folder: sweep.md, sweep.csv, sweep.svg (created if missing).
    #[arg(long, default_value = "sweep")]
    out: PathBuf,
}

#[derive(Args, Debug)]
struct CheckArgs {
    /// Scene file (TOML). Default: the embedded paper experiment.
    scene: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug, Default)]
struct RunArgs {
    /// Scene file (TOML). Default: the embedded paper experiment.
    scene: Option<PathBuf>,
    /// Write the force record as CSV (t, then <name>_fx,_fy,_fz[,_pen] in N and m).
    #[arg(long, value_name = "FILE.csv")]
    out: Option<PathBuf>,
    /// Write lattice snapshots as VTK files into this folder (created if missing).
    #[arg(long, value_name = "DIR")]
    vtk: Option<PathBuf>,
    /// Simulated time between VTK snapshots, s.
    #[arg(long, value_name = "S", default_value_t = 0.1)]
    vtk_every: f64,
    /// Draw the force waveform into an SVG file.
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
    /// Render PNG frames of the run into this folder (offscreen, no window; needs a GPU
    /// adapter, lavapipe will do).
    #[arg(long, value_name = "DIR")]
    frames: Option<PathBuf>,
    /// Frames per simulated second for --frames.
    #[arg(long, value_name = "HZ", default_value_t = 30.0)]
    frame_rate: f64,
    /// Frame size for --frames, pixels.
    #[arg(long, value_name = "WxH", default_value = "960x540")]
    frame_size: String,
    /// Draw the links as a wireframe in the frames.
    #[arg(long)]
    wireframe: bool,
    /// Print only the summary line.
    #[arg(long, short)]
    quiet: bool,
    /// Which stepper: the GPU when a hardware adapter exists, else the CPU with a notice
    /// (auto); the GPU or fail, software adapters included (gpu); the f64 CPU reference
    /// (cpu).
    #[arg(long, value_enum, default_value_t = Backend::Auto)]
    backend: Backend,
}

/// Stepper backends.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ValueEnum)]
enum Backend {
    /// GPU when an adapter exists, else CPU with a notice.
    #[default]
    Auto,
    /// GPU (f32, wgpu); fails when there is no adapter.
    Gpu,
    /// CPU reference (f64, rayon).
    Cpu,
}

/// Builds the stepper for `backend`, printing the adapter chosen or the fallback notice,
/// and a warning when the step exceeds the explicit integrator's estimated critical step.
/// A lattice too large for the adapter is refused before its model is built.
fn make_stepper(backend: Backend, scene: &Scene) -> Result<Box<dyn Stepper>> {
    let gpu = match backend {
        Backend::Cpu => None,
        _ => match GpuContext::new() {
            Ok(ctx)
                if backend == Backend::Auto && ctx.info.device_type == wgpu::DeviceType::Cpu =>
            {
                eprintln!(
                    "notice: only a software GPU adapter was found ({}); running on the CPU \
                     backend, which is faster there (--backend gpu uses it anyway)",
                    ctx.describe()
                );
                None
            }
            Ok(ctx) => {
                eprintln!("GPU adapter: {}", ctx.describe());
                check_scene(&ctx, scene)?;
                Some(ctx)
            }
            Err(e) if backend == Backend::Auto => {
                eprintln!("notice: {e}; running on the CPU backend instead");
                None
            }
            Err(e) => return Err(e.into()),
        },
    };
    let model = Model::from_scene(scene)?;
    let critical = rheotouch::model::stability::critical_step_s(&model);
    if let Some(w) = rheotouch::model::stability::guard(&model, scene.simulation.dt) {
        eprintln!("warning: {w}");
    }
    if scene.simulation.substeps_auto {
        eprintln!(
            "substeps = \"auto\": {} per dt (step {:.3e} s, estimated critical step {critical:.3e} s)",
            scene.simulation.substeps.count(),
            scene.step_s()
        );
    }
    Ok(match gpu {
        Some(ctx) => Box::new(GpuStepper::new(Arc::new(ctx), model)?),
        None => Box::new(CpuStepper::new(model)),
    })
}

fn main() -> ExitCode {
    // Piping into `head` closes stdout early: end quietly, as other Unix tools do, instead
    // of panicking on the broken pipe.
    #[cfg(unix)]
    // SAFETY: restoring the default SIGPIPE disposition before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    let result = match cli.command {
        None => run(RunArgs {
            vtk_every: 0.1,
            ..RunArgs::default()
        }),
        Some(Command::Run(args)) => run(args),
        Some(Command::Scene) => {
            print!("{DEFAULT_SCENE_TOML}");
            Ok(())
        }
        Some(Command::Bench(args)) => bench(args),
        Some(Command::Check(args)) => check(args),
        Some(Command::Sweep(args)) => sweep(args),
        Some(Command::View(args)) => view(args),
        Some(Command::Identify(args)) => identify(args),
        Some(Command::Synth(args)) => synth(args),
        Some(Command::Haptic(args)) => haptic(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: RunArgs) -> Result<()> {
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
    let stepper_result = make_stepper(args.backend, &scene);
    let mut stepper = stepper_result?;
    let lattice = &stepper.model().lattice;
    let (nodes, links) = (lattice.node_count(), lattice.link_count());
    let rest = lattice.rest_m.clone();
    println!(
        "rheotouch: scene {name}: {nodes} nodes, {links} links ({:?}), step {:e} s, {} s simulated",
        scene.object.neighbours,
        scene.step_s(),
        scene.simulation.duration
    );
    println!("backend: {}", stepper.backend_name());

    let mut csv = match &args.out {
        Some(p) => Some(ForceCsv::create(p, &scene)?),
        None => None,
    };
    if let Some(dir) = &args.vtk {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the VTK folder {}", dir.display()))?;
    }
    let columns = csv_out::header(&scene);
    let mut record: Vec<Vec<f64>> = Vec::new();
    let mut vtk_index = 0u32;
    let points = scene.points_per_axis();
    let progress = std::io::stderr().is_terminal() && !args.quiet;

    let vtk_dir = args.vtk.clone();
    let mut frames = match &args.frames {
        Some(dir) => {
            if !(args.frame_rate > 0.0 && args.frame_rate.is_finite()) {
                anyhow::bail!("--frame-rate must be a positive number of frames per second");
            }
            let (w, h) = parse_size(&args.frame_size)?;
            let mut fw = rheotouch::view::FrameWriter::new(stepper.as_ref(), dir, w, h)?;
            fw.options.wireframe = args.wireframe;
            Some(fw)
        }
        None => None,
    };
    let frame_every = 1.0 / args.frame_rate;
    let snapshot_every = match (&vtk_dir, &frames) {
        (Some(_), Some(_)) => Some(args.vtk_every.min(frame_every)),
        (Some(_), None) => Some(args.vtk_every),
        (None, Some(_)) => Some(frame_every),
        (None, None) => None,
    };
    let (mut next_vtk, mut next_frame) = (0.0f64, 0.0f64);
    let last_sample: std::cell::RefCell<Option<rheotouch::Sample>> = Default::default();
    let outcome = run_scene(
        &scene,
        stepper.as_mut(),
        progress,
        snapshot_every,
        |t, st| {
            if let Some(fw) = frames.as_mut()
                && t + 1e-9 >= next_frame
            {
                fw.write(st, last_sample.borrow().as_ref())?;
                while next_frame <= t + 1e-9 {
                    next_frame += frame_every;
                }
            }
            if let Some(dir) = &vtk_dir
                && t + 1e-9 >= next_vtk
            {
                while next_vtk <= t + 1e-9 {
                    next_vtk += args.vtk_every;
                }
                let path = dir.join(format!("lattice_{vtk_index:05}.vtk"));
                vtk::write_snapshot(
                    &path,
                    t,
                    points,
                    &st.positions_m()?,
                    &rest,
                    &st.velocities_m_s()?,
                )?;
                vtk_index += 1;
            }
            Ok(())
        },
        |s| {
            *last_sample.borrow_mut() = Some(s.clone());
            if let Some(c) = csv.as_mut() {
                c.write(s)?;
            }
            record.push(csv_out::row(&scene, s));
            Ok(())
        },
    );
    if let Some(c) = csv.as_mut() {
        c.flush()?;
    }
    let summary = match outcome {
        Ok(s) => s,
        Err(e) => {
            if let Some(p) = &args.out {
                eprintln!(
                    "note: the {} rows computed before the error are kept in {}",
                    record.len(),
                    p.display()
                );
            }
            return Err(e.into());
        }
    };

    println!(
        "steps {}, wall {:.3} s, {:.0} steps/s ({:.1} M link-updates/s), peak force {:.4} N at t = {:.3} s",
        summary.steps,
        summary.wall_s,
        summary.steps_per_s(),
        summary.steps_per_s() * links as f64 / 1e6,
        summary.peak_force_n,
        summary.peak_time_s
    );
    if !args.quiet {
        print_table(&columns, &record, 0.5);
    }
    if let Some(p) = &args.out {
        println!("wrote {} rows to {}", record.len(), p.display());
    } else if !args.quiet {
        println!("(use `rheotouch run --out FILE.csv` to save the whole force record)");
    }
    if let Some(dir) = &args.vtk {
        println!("wrote {vtk_index} VTK snapshots to {}", dir.display());
    }
    if let (Some(fw), Some(dir)) = (&frames, &args.frames) {
        println!("wrote {} PNG frames to {}", fw.written, dir.display());
    }
    if let Some(p) = &args.plot {
        write_plot(p, &name, &columns, &record)?;
        println!("wrote plot {}", p.display());
    }
    Ok(())
}

fn parse_size(s: &str) -> Result<(u32, u32)> {
    let bad =
        || anyhow::anyhow!("--frame-size {s:?}: expected WIDTHxHEIGHT in pixels, e.g. 960x540");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    Ok((
        w.trim().parse().map_err(|_| bad())?,
        h.trim().parse().map_err(|_| bad())?,
    ))
}

fn parse_divisions(s: &str) -> Result<[u64; 3]> {
    let v: Vec<u64> = s
        .split(',')
        .map(|p| p.trim().parse::<u64>())
        .collect::<std::result::Result<_, _>>()
        .with_context(|| format!("--divisions {s:?}: expected three integers NX,NY,NZ"))?;
    match v.as_slice() {
        [a, b, c] => Ok([*a, *b, *c]),
        _ => anyhow::bail!("--divisions {s:?}: expected three integers NX,NY,NZ"),
    }
}

fn bench(args: BenchArgs) -> Result<()> {
    use rheotouch::bench::{
        BenchRow, bench_scene, cpu_bench_stepper, gpu_bench_stepper, row, time_steps,
    };
    if !(args.min_time > 0.0 && args.min_time.is_finite()) {
        anyhow::bail!("--min-time must be a positive number of seconds");
    }
    if args.contact {
        return contact_report(&args);
    }
    let sizes: Vec<[u64; 3]> = if args.divisions.is_empty() {
        vec![[15; 3], [31; 3], [63; 3]]
    } else {
        args.divisions
            .iter()
            .map(|s| parse_divisions(s))
            .collect::<Result<_>>()?
    };
    let neighbours = match args.neighbours {
        NeighboursArg::Axis => rheotouch::scene::Neighbourhood::Axis,
        NeighboursArg::Face => rheotouch::scene::Neighbourhood::Face,
        NeighboursArg::Full => rheotouch::scene::Neighbourhood::Full,
    };
    let ctx = if args.backend != BenchBackend::Cpu {
        match GpuContext::new() {
            Ok(c) => Some(Arc::new(c)),
            Err(e) if args.backend == BenchBackend::Both => {
                eprintln!("notice: {e}; timing the CPU backend only");
                None
            }
            Err(e) => return Err(e.into()),
        }
    } else {
        None
    };
    if !args.json {
        println!(
            "{:>14} {:>9} {:>10}  {:<44} {:>9} {:>11} {:>8} {:>7} {:>7} {:>8}",
            "divisions",
            "nodes",
            "links",
            "backend",
            "steps/s",
            "Mlinks/s",
            "ns/link",
            "B/node",
            "B/link",
            "GB/s"
        );
    }
    let print = |r: &BenchRow| -> Result<()> {
        if args.json {
            println!("{}", serde_json::to_string(r)?);
        } else {
            let d = r.divisions;
            println!(
                "{:>14} {:>9} {:>10}  {:<44} {:>9.1} {:>11.2} {:>8.2} {:>7.0} {:>7.1} {:>8.2}",
                format!("{}x{}x{}", d[0], d[1], d[2]),
                r.nodes,
                r.links,
                r.backend.chars().take(44).collect::<String>(),
                r.steps_per_s,
                r.link_updates_per_s / 1e6,
                r.ns_per_link,
                r.bytes_per_node,
                r.bytes_per_link,
                r.bandwidth_gb_s
            );
        }
        Ok(())
    };
    for div in sizes {
        let scene = bench_scene(div, neighbours)?;
        if args.backend != BenchBackend::Gpu {
            let mut st = cpu_bench_stepper(&scene)?;
            let (steps, wall) = time_steps(&mut st, 10, args.min_time)?;
            print(&row(&scene, st.backend_name(), false, steps, wall))?;
        }
        if let Some(ctx) = &ctx {
            match gpu_bench_stepper(ctx.clone(), &scene) {
                Ok(mut st) => {
                    let (steps, wall) = time_steps(&mut st, 10, args.min_time)?;
                    print(&row(&scene, st.backend_name(), true, steps, wall))?;
                }
                Err(e @ rheotouch::Error::TooLargeForGpu { .. }) => eprintln!("gpu: {e}"),
                Err(e) => return Err(e.into()),
            }
        }
    }
    Ok(())
}

/// Set by Ctrl-C during a haptic session.
static INTERRUPTED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

extern "C" fn on_sigint(_: libc::c_int) {
    INTERRUPTED.store(true, std::sync::atomic::Ordering::SeqCst);
}

fn haptic(args: HapticArgs) -> Result<()> {
    use rheotouch::haptics::{
        DeviceSpecs, HapticDevice, HapticSetup, OpenHapticsDevice, ScriptedDevice, run_session,
    };
    use std::sync::atomic::{AtomicBool, Ordering};
    let (mut scene, name) = load_scene(&args.scene)?;
    if let Some(r) = args.rate {
        scene.haptic.get_or_insert_with(Default::default).rate = Some(r);
        scene.validate()?;
    }
    if let Some(d) = args.duration
        && !(d > 0.0 && d.is_finite())
    {
        anyhow::bail!("--duration must be a positive number of seconds");
    }
    let mut device: Box<dyn HapticDevice> = match args.device {
        DeviceArg::Openhaptics => {
            let mut d = OpenHapticsDevice::new(args.libhd.clone());
            // Open now to learn the specs (the session opens it again for its clock).
            d.open()?;
            d.close()?;
            Box::new(d)
        }
        DeviceArg::Scripted => Box::new(ScriptedDevice::new(
            rheotouch::keyframes::Track::constant([0.0; 3]),
            DeviceSpecs::phantom_touch(),
        )),
    };
    let setup = HapticSetup::new(&scene, &device.specs())?;
    if args.device == DeviceArg::Scripted {
        let specs = device.specs();
        device = Box::new(match &args.trajectory {
            Some(p) => ScriptedDevice::from_csv(p, specs)?,
            None => ScriptedDevice::replaying_tool(&scene, &setup, specs),
        });
    }
    let duration = args.duration.or(match args.device {
        DeviceArg::Scripted => Some(scene.simulation.duration),
        DeviceArg::Openhaptics => None,
    });
    let stepper = make_stepper(args.backend, &scene)?;
    println!("scene: {name}");
    println!(
        "device: {} driving tool {:?}; backend: {}; servo {} Hz; press Ctrl-C to stop",
        device.specs().name,
        scene.tools[setup.tool].name,
        stepper.backend_name(),
        setup.settings.rate_hz
    );
    // SAFETY: the handler only stores to an atomic.
    unsafe {
        libc::signal(libc::SIGINT, on_sigint as *const () as libc::sighandler_t);
    }
    let stop = Arc::new(AtomicBool::new(false));
    let watcher_stop = stop.clone();
    let watcher = std::thread::spawn(move || {
        while !watcher_stop.load(Ordering::Relaxed) {
            if INTERRUPTED.load(Ordering::Relaxed) {
                watcher_stop.store(true, Ordering::Relaxed);
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
    });
    let report = run_session(
        &scene,
        stepper,
        device,
        &setup,
        duration,
        stop.clone(),
        args.ticks.is_some(),
    );
    stop.store(true, Ordering::Relaxed);
    let _ = watcher.join();
    let report = report?;
    let st = &report.stats;
    println!(
        "servo: {:.1} Hz achieved of {:.0} Hz over {:.2} s, {} ticks; period jitter p50 {:.1} us, \
         p99 {:.1} us, max {:.1} us; {} overruns ({:.1} per minute)",
        st.achieved_rate_hz,
        st.target_rate_hz,
        st.duration_s,
        st.ticks,
        st.jitter_p50_us,
        st.jitter_p99_us,
        st.jitter_max_us,
        st.overruns,
        st.overruns_per_min
    );
    println!(
        "physics: {:.0} steps/s, {:.0} force updates/s; pose-to-force lag p50 {:.2} ms, p99 \
         {:.2} ms, max {:.2} ms; {} clamped, {} rate-limited ticks",
        st.physics_steps_per_s,
        st.physics_updates_per_s,
        st.lag_p50_ms,
        st.lag_p99_ms,
        st.lag_max_ms,
        st.clamp_events,
        st.rate_limit_events
    );
    if let Some(p) = &args.stats {
        std::fs::write(p, serde_json::to_string_pretty(st)? + "\n")
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    if let Some(p) = &args.ticks {
        let mut w =
            csv::Writer::from_path(p).with_context(|| format!("cannot write {}", p.display()))?;
        w.write_record([
            "t", "dev_x", "dev_y", "dev_z", "x", "y", "z", "fx", "fy", "fz",
        ])?;
        for t in &report.ticks {
            let mut r = vec![t.time_s];
            r.extend(t.device_position_m);
            r.extend(t.scene_position_m);
            r.extend(t.force_n);
            w.write_record(r.iter().map(|v| format!("{v:e}")))?;
        }
        w.flush()?;
    }
    match &st.fault {
        Some(f) => {
            if INTERRUPTED.load(Ordering::Relaxed) {
                println!("stopped by Ctrl-C; force zeroed");
            }
            anyhow::bail!("the session stopped the force: {f}")
        }
        None => {
            if INTERRUPTED.load(Ordering::Relaxed) {
                println!("stopped by Ctrl-C; force zeroed");
            }
            Ok(())
        }
    }
}

fn contact_report(args: &BenchArgs) -> Result<()> {
    use rheotouch::bench::contact::{
        Table1Row, cpu_contact_eval_s, eval_us_at, force_error, press_force, table1_scene,
    };
    use rheotouch::bench::time_steps;
    use rheotouch::scene::PenaltyKind;
    if !(1..=4).contains(&args.reference_refine) {
        anyhow::bail!("--reference-refine must be 1 to 4");
    }
    let ctx = if args.backend != BenchBackend::Cpu {
        match GpuContext::new() {
            Ok(c) => Some(Arc::new(c)),
            Err(e) if args.backend == BenchBackend::Both => {
                eprintln!("notice: {e}; the CPU backend only");
                None
            }
            Err(e) => return Err(e.into()),
        }
    } else {
        None
    };
    let rr = args.reference_refine;
    let ref_scene = table1_scene(PenaltyKind::Volume, rr, 5e-4, None)?;
    eprintln!(
        "reference: prism, {:?} divisions, 0.5 mm voxels, {} substeps (CPU f64) ...",
        ref_scene.object.divisions,
        ref_scene.simulation.substeps.count()
    );
    let mut st = CpuStepper::new(Model::from_scene(&ref_scene)?);
    let (reference, _) = press_force(&ref_scene, &mut st)?;
    let name = |p: PenaltyKind| {
        if p == PenaltyKind::Volume {
            "volume"
        } else {
            "distance"
        }
    };
    let cases = [
        (PenaltyKind::Distance, 1, 1e-3),
        (PenaltyKind::Volume, 1, 1e-3),
        (PenaltyKind::Volume, 1, 5e-4),
        (PenaltyKind::Distance, rr, 1e-3),
        (PenaltyKind::Volume, rr, 1e-3),
    ];
    let mut rows = Vec::new();
    for (pen, refine, voxel) in cases {
        let scene = table1_scene(pen, refine, voxel, None)?;
        let mut st = CpuStepper::new(Model::from_scene(&scene)?);
        let (f, wall) = press_force(&scene, &mut st)?;
        let (mean, max) = force_error(&f, &reference);
        let eval = cpu_contact_eval_s(&mut st, 0.2 * args.min_time) * 1e6;
        let peak = f.iter().copied().fold(0.0, f64::max);
        let voxel_m = (pen == PenaltyKind::Volume).then_some(voxel);
        rows.push(Table1Row {
            penalty: name(pen).into(),
            divisions: scene.object.divisions,
            voxel_m,
            backend: st.backend_name(),
            contact_eval_us: eval,
            wall_per_sim_s: wall / scene.simulation.duration,
            mean_error_n: mean,
            max_error_n: max,
            peak_n: peak,
        });
        if let Some(ctx) = &ctx
            && refine == 1
        {
            let mut g = GpuStepper::new(ctx.clone(), Model::from_scene(&scene)?)?;
            let (fg, wall_g) = press_force(&scene, &mut g)?;
            let (mean, max) = force_error(&fg, &reference);
            // The contact's share of a step: with the tool held 5 mm deep, minus without.
            let held = table1_scene(pen, refine, voxel, Some(0.005))?;
            let mut bare = held.clone();
            bare.tools.clear();
            let mut with = GpuStepper::new(ctx.clone(), Model::from_scene(&held)?)?;
            let mut without = GpuStepper::new(ctx.clone(), Model::from_scene(&bare)?)?;
            let (n1, t1) = time_steps(&mut with, 64, args.min_time)?;
            let (n0, t0) = time_steps(&mut without, 64, args.min_time)?;
            rows.push(Table1Row {
                penalty: name(pen).into(),
                divisions: scene.object.divisions,
                voxel_m,
                backend: g.backend_name(),
                contact_eval_us: ((t1 / n1 as f64) - (t0 / n0 as f64)).max(0.0) * 1e6,
                wall_per_sim_s: wall_g / scene.simulation.duration,
                mean_error_n: mean,
                max_error_n: max,
                peak_n: fg.iter().copied().fold(0.0, f64::max),
            });
        }
    }
    let ref_peak = reference.iter().copied().fold(0.0, f64::max);
    if args.json {
        for r in &rows {
            println!("{}", serde_json::to_string(r)?);
        }
    } else {
        println!(
            "reference peak force {ref_peak:.4} N (prism, {:?} divisions, 0.5 mm voxels)\n",
            ref_scene.object.divisions
        );
        println!(
            "| penalty | divisions | voxel (mm) | backend | us per contact evaluation | wall s per sim s | mean error (N) | max error (N) | peak (N) |"
        );
        println!("|---|---|---|---|---|---|---|---|---|");
        for r in &rows {
            let d = r.divisions;
            println!(
                "| {} | {}x{}x{} | {} | {} | {:.2} | {:.3} | {:.4} | {:.4} | {:.4} |",
                r.penalty,
                d[0],
                d[1],
                d[2],
                r.voxel_m
                    .map(|v| format!("{}", v * 1e3))
                    .unwrap_or("-".into()),
                r.backend.split(" (").next().unwrap_or(""),
                r.contact_eval_us,
                r.wall_per_sim_s,
                r.mean_error_n,
                r.max_error_n,
                r.peak_n
            );
        }
    }
    // Cost of one evaluation as the lattice grows around the same tool (CPU).
    let mut growth = Vec::new();
    for refine in [1, 2, 4] {
        let d = eval_us_at(PenaltyKind::Distance, refine, 1e-3, 0.2 * args.min_time)?;
        let v = eval_us_at(PenaltyKind::Volume, refine, 1e-3, 0.2 * args.min_time)?;
        let nodes: u64 = Scene::default_scene()
            .object
            .divisions
            .iter()
            .map(|x| x * refine + 1)
            .product();
        growth.push((refine, nodes, d, v));
    }
    if args.json {
        for (refine, nodes, d, v) in &growth {
            println!(
                "{}",
                serde_json::json!({"refine": refine, "nodes": nodes, "distance_eval_us": d, "volume_eval_us": v})
            );
        }
    } else {
        println!("\n| lattice | nodes | distance us/eval | volume us/eval (1 mm voxels) | ratio |");
        println!("|---|---|---|---|---|");
        for (refine, nodes, d, v) in growth {
            println!(
                "| default x{refine} | {nodes} | {d:.2} | {v:.2} | {:.1} |",
                v / d.max(1e-9)
            );
        }
    }
    Ok(())
}

fn load_scene(p: &Option<PathBuf>) -> Result<(Scene, String)> {
    Ok(match p {
        Some(p) => (Scene::from_path(p)?, p.display().to_string()),
        None => (
            Scene::default_scene(),
            "<default: paper experiment>".to_string(),
        ),
    })
}

fn tool_index(scene: &Scene, name: &Option<String>) -> Result<usize> {
    match name {
        None => Ok(0),
        Some(n) => scene
            .tools
            .iter()
            .position(|t| &t.name == n)
            .ok_or_else(|| {
                let names: Vec<&str> = scene.tools.iter().map(|t| t.name.as_str()).collect();
                anyhow::anyhow!("no tool named {n:?} in the scene; its tools are {names:?}")
            }),
    }
}

fn identify(args: IdentifyArgs) -> Result<()> {
    use rheotouch::identify::{Columns, FitOptions, Measured, fit, phases, report};
    let (scene, _) = load_scene(&args.scene)?;
    let cols = Columns {
        time: args.time_col.clone(),
        force: args.force_col.clone(),
        displacement: args.disp_col.clone(),
    };
    let m = Measured::from_path(&args.measured, &cols)?;
    let end = *m.time_s.last().expect("at least two samples");
    let ph = if args.phases_from_data {
        phases::from_data(&m)
    } else {
        phases::from_scene(&scene, end).unwrap_or_else(|| phases::from_data(&m))
    };
    println!(
        "phases: loading {:.3}-{:.3} s, holding {:.3}-{:.3} s ({} samples)",
        ph.loading.0,
        ph.loading.1,
        ph.holding.0,
        ph.holding.1,
        m.time_s.len()
    );
    let fixed = args
        .fix
        .iter()
        .map(|n| {
            fit::PARAM_NAMES
                .iter()
                .position(|p| p.eq_ignore_ascii_case(n.trim()))
                .ok_or_else(|| {
                    anyhow::anyhow!("--fix {n:?}: not a parameter; use {:?}", fit::PARAM_NAMES)
                })
        })
        .collect::<Result<Vec<usize>>>()?;
    let opts = FitOptions {
        tool: tool_index(&scene, &args.tool)?,
        max_iters: args.iters,
        progress: std::io::stderr().is_terminal(),
        fixed,
    };
    let start = std::time::Instant::now();
    let f = rheotouch::identify::identify(&scene, &m, &ph, &opts)?;
    let wall = start.elapsed().as_secs_f64();
    let fitted = fit::with_params(&scene, &f.params);
    let name = args.measured.display().to_string();
    let header = format!(
        "# Fitted by `rheotouch identify` to {name}: mean absolute force error {:.4} N over \
         loading and holding.\n",
        f.mae_overall_n
    );
    std::fs::write(&args.out, header + &fitted.to_toml())
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    print!("{}", report::markdown(&f, &name, wall));
    println!("\nwrote the fitted scene to {}", args.out.display());
    if let Some(dir) = &args.report {
        report::write(dir, &scene, &m, &f, opts.tool, &name, wall)?;
        println!(
            "wrote {} and {}",
            dir.join("report.md").display(),
            dir.join("fit.svg").display()
        );
    }
    Ok(())
}

fn synth(args: SynthArgs) -> Result<()> {
    use rheotouch::identify::synth::{SynthOptions, synthesize, write_csv};
    let (scene, name) = load_scene(&args.scene)?;
    let m = synthesize(
        &scene,
        &SynthOptions {
            rate_hz: args.rate,
            noise_n: args.noise,
            seed: args.seed,
            tool: 0,
            until_s: args.until,
        },
    )?;
    write_csv(&m, &args.out)?;
    println!(
        "wrote {} samples of {name} to {}",
        m.time_s.len(),
        args.out.display()
    );
    Ok(())
}

fn view(args: ViewArgs) -> Result<()> {
    use rheotouch::view::window::{ViewerDevice, ViewerOptions, run_viewer};
    let (scene, _) = load_scene(&args.scene)?;
    let size = parse_size(&args.size)?;
    let device = match args.device {
        ViewDeviceArg::Mouse => ViewerDevice::Mouse,
        ViewDeviceArg::Scripted => ViewerDevice::Scripted,
        ViewDeviceArg::Openhaptics => ViewerDevice::OpenHaptics(args.libhd.clone()),
    };
    let report = run_viewer(ViewerOptions {
        scene,
        device,
        gpu_physics: args.backend == ViewBackend::Gpu,
        frames_limit: args.frames_limit,
        csv_path: args.csv.clone(),
        size,
    })?;
    println!(
        "view: {} frames in {:.1} s ({:.1} fps) on {}; physics {} at {:.0} samples/s, servo {:.0} Hz{}",
        report.frames,
        report.wall_s,
        report.fps,
        report.adapter,
        report.backend,
        report.physics_hz,
        report.servo_hz,
        report
            .fault
            .as_ref()
            .map(|f| format!("; stopped: {f}"))
            .unwrap_or_default()
    );
    if let Some(p) = &args.stats {
        std::fs::write(p, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    Ok(())
}

fn sweep(args: SweepArgs) -> Result<()> {
    use rheotouch::scene::IntegratorKind;
    use rheotouch::sweep::{SweepBackend, SweepGrid, markdown, plot, write_csv};
    let integrators = args
        .integrator
        .iter()
        .map(|i| match i.as_str() {
            "symplectic" => Ok(IntegratorKind::Symplectic),
            "implicit" => Ok(IntegratorKind::Implicit),
            other => anyhow::bail!("--integrator {other:?}: expected symplectic or implicit"),
        })
        .collect::<Result<Vec<_>>>()?;
    let backends = args
        .backend
        .iter()
        .map(|b| match b.as_str() {
            "cpu" => Ok(SweepBackend::Cpu),
            "gpu" => Ok(SweepBackend::Gpu),
            other => anyhow::bail!("--backend {other:?}: expected cpu or gpu"),
        })
        .collect::<Result<Vec<_>>>()?;
    if !(args.max_error > 0.0 && args.max_error.is_finite()) {
        anyhow::bail!("--max-error must be a positive fraction (0.05 = 5 %)");
    }
    let scenes = if args.scenes.is_empty() {
        vec![("default".to_string(), Scene::default_scene())]
    } else {
        args.scenes
            .iter()
            .map(|p| {
                let name = p
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_else(|| p.display().to_string());
                Ok((name, Scene::from_path(p)?))
            })
            .collect::<Result<Vec<_>>>()?
    };
    let gpu = if backends.contains(&SweepBackend::Gpu) {
        match GpuContext::new() {
            Ok(c) => {
                eprintln!("GPU adapter: {}", c.describe());
                Some(Arc::new(c))
            }
            Err(e) => {
                eprintln!("notice: {e}; sweeping the CPU backend only");
                None
            }
        }
    } else {
        None
    };
    let grid = SweepGrid {
        refinements: args.refine.clone(),
        steps_s: args.dt.clone(),
        integrators,
        voxels_m: args.voxel.clone(),
        backends,
        duration_s: args.duration,
        reference_refine: args.reference_refine,
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create the folder {}", args.out.display()))?;
    let rows = rheotouch::sweep::sweep(&scenes, &grid, gpu, |line| eprintln!("{line}"))?;
    let machine = format!(
        "{} CPU threads{}",
        std::thread::available_parallelism().map_or(1, |n| n.get()),
        rows.iter()
            .find(|r| r.backend.starts_with("gpu"))
            .map(|r| format!(", {}", r.backend))
            .unwrap_or_default()
    );
    let md = markdown(&rows, args.max_error, &machine);
    let md_path = args.out.join("sweep.md");
    std::fs::write(&md_path, &md).with_context(|| format!("cannot write {}", md_path.display()))?;
    write_csv(&args.out.join("sweep.csv"), &rows)?;
    plot(
        &args.out.join("sweep.svg"),
        &rows,
        "rheotouch sweep: wall time per simulated second against force error",
    )?;
    print!("{md}");
    eprintln!(
        "wrote {}, sweep.csv and sweep.svg ({} runs)",
        md_path.display(),
        rows.len()
    );
    Ok(())
}

fn check(args: CheckArgs) -> Result<()> {
    let (scene, name) = match &args.scene {
        Some(p) => (Scene::from_path(p)?, p.display().to_string()),
        None => (
            Scene::default_scene(),
            "<default: paper experiment>".to_string(),
        ),
    };
    let ctx = Arc::new(GpuContext::new()?);
    let r = rheotouch::check::compare_backends(&scene, ctx)?;
    if args.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!("check {name} on {} ({} steps)", r.adapter, r.steps);
        println!(
            "  node positions: max deviation {:.3e} m, tolerance {:.3e} m",
            r.max_position_dev_m, r.position_tol_m
        );
        println!(
            "  forces: max deviation {:.3e} N, tolerance {:.3e} N (1e-3 of the {:.4} N peak, plus two contact flips)",
            r.max_force_dev_n, r.force_tol_n, r.peak_force_n
        );
        println!("  {}", if r.pass() { "PASS" } else { "FAIL" });
    }
    if r.pass() {
        Ok(())
    } else {
        anyhow::bail!("GPU and CPU results differ beyond the tolerances")
    }
}

/// Prints the magnitude of each tool and constraint force every `every_s` seconds.
fn print_table(columns: &[String], record: &[Vec<f64>], every_s: f64) {
    let groups: Vec<(String, usize)> = columns
        .iter()
        .enumerate()
        .filter_map(|(i, c)| c.strip_suffix("_fx").map(|n| (n.to_string(), i)))
        .collect();
    if groups.is_empty() {
        return;
    }
    let mut line = format!("{:>8}", "t (s)");
    for (n, _) in &groups {
        line += &format!(" {:>16}", format!("|{n}| (N)"));
    }
    println!("{line}");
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
        println!("{line}");
    }
}

fn write_plot(path: &Path, name: &str, columns: &[String], record: &[Vec<f64>]) -> Result<()> {
    let force_cols: Vec<usize> = columns
        .iter()
        .enumerate()
        .filter(|(_, c)| c.ends_with("_fx") || c.ends_with("_fy") || c.ends_with("_fz"))
        .map(|(i, _)| i)
        .collect();
    let peak = |i: usize| record.iter().map(|r| r[i].abs()).fold(0.0, f64::max);
    let global = force_cols.iter().map(|&i| peak(i)).fold(0.0, f64::max);
    let series: Vec<(String, Vec<(f64, f64)>)> = force_cols
        .into_iter()
        .filter(|&i| peak(i) > 1e-6 * global && global > 0.0)
        .map(|i| {
            (
                columns[i].clone(),
                record.iter().map(|r| (r[0], r[i])).collect(),
            )
        })
        .collect();
    plot::force_plot(path, &format!("rheotouch: {name}"), &series)?;
    Ok(())
}
