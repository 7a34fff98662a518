//! `rheotouch bench`: the throughput table; `--contact` runs the Table-1 report of [`rheotouch::bench::contact`].

use anyhow::Result;
use clap::{Args, ValueEnum};

use rheotouch::Stepper;

use super::*;

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Lattice divisions as NX,NY,NZ (repeatable). Default: 15,15,15, 31,31,31 and
    /// 63,63,63 (16^3, 32^3 and 64^3 points).
    #[arg(long, value_name = "NX,NY,NZ")]
    pub divisions: Vec<String>,
    /// Neighbourhood of the bench lattices.
    #[arg(long, value_enum, default_value_t = NeighboursArg::Full)]
    pub neighbours: NeighboursArg,
    /// Which backends to time.
    #[arg(long, value_enum, default_value_t = BenchBackend::Both)]
    pub backend: BenchBackend,
    /// Least wall time per row, s.
    #[arg(long, default_value_t = 1.0)]
    pub min_time: f64,
    /// Print one JSON object per row instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Instead of step throughput: the contact report (PAPER.md Table 1): time per
    /// contact evaluation and force error of the distance and volume penalties.
    #[arg(long)]
    pub contact: bool,
    /// Instead of step throughput: the implicit integrator on the paper's experiment at
    /// dt = 1 ms, refined 1, 2 and 4 times: wall time per simulated second and CG
    /// iterations per step.
    #[arg(long, conflicts_with = "contact")]
    pub implicit: bool,
    /// Instead of step throughput: the GPU's memory bandwidth as a 256 MiB buffer copy
    /// (capped at the adapter's buffer limit) moves it, GB/s read plus written.
    #[arg(long, conflicts_with_all = ["contact", "implicit"])]
    pub copy: bool,
    /// Instead of step throughput: the servo loop's timing against the machine's: a bare
    /// pacing loop and a haptic session's servo loop (default scene, CPU, scripted
    /// device) in turn, round by round (overruns per minute, period jitter).
    #[arg(long, conflicts_with_all = ["contact", "implicit", "copy"])]
    pub pacing: bool,
    /// Instead of step throughput: the default scene, symplectic at 0.1 ms and implicit
    /// at 1 ms, on the CPU and on the GPU's per-phase and fused kernels: wall time per
    /// simulated second and dispatches per simulated second; then (with a GPU) the
    /// implicit solve per lattice (--lattice) and tolerance (--tolerance) gated and with
    /// every iteration dispatched: iterations, dispatches and the solve's bytes per step.
    #[arg(long, conflicts_with_all = ["contact", "implicit", "copy", "pacing"])]
    pub dispatch: bool,
    /// With --pacing: seconds per loop and round.
    #[arg(long, default_value_t = 5.0, value_name = "S")]
    pub seconds: f64,
    /// With --pacing: rounds (each runs both loops).
    #[arg(long, default_value_t = 3, value_name = "N")]
    pub rounds: usize,
    /// With --pacing: busy threads to run beside the loops (other load on the machine).
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub load: usize,
    /// With --dispatch and --implicit: refine the default lattice this many times per axis
    /// (repeatable; default 1 with --dispatch, 1, 2 and 4 with --implicit).
    #[arg(long, value_name = "F")]
    pub refine: Vec<f64>,
    /// With --dispatch: a lattice of the solve table, NXxNYxNZ intervals (repeatable;
    /// default 20x10x14, 40x20x28 and 64x64x64).
    #[arg(long, value_name = "NXxNYxNZ", value_parser = parse_lattice)]
    pub lattice: Vec<[u64; 3]>,
    /// With --contact: how many times the reference refines the default lattice per axis.
    #[arg(long, default_value_t = 2, value_name = "N")]
    pub reference_refine: u64,
    /// With --implicit: the solve's relative tolerance (repeatable: one row each; default
    /// the scene's, 1e-6). With --dispatch: the solve table's (default 1e-3 and 1e-6). Given, the CPU rows also report the force's deviation from a
    /// solve to 1e-10 (two more runs per row, up to the timed window's end).
    #[arg(long, value_name = "T")]
    pub tolerance: Vec<f64>,
    /// With --implicit: the CPU solve's product arithmetic (repeatable: rows for each;
    /// default f64). f32 rows are CPU rows (the GPU's solve is f32 already) and need a
    /// tolerance of at least 1e-5 (rows below it are left out, with a notice).
    #[arg(long, value_name = "P")]
    pub solve_precision: Vec<PrecisionArg>,
    /// With --implicit: time exactly this many simulated seconds from 0.3 s (the same
    /// steps on every row and run, so that they compare) instead of at least --min-time of
    /// wall time.
    #[arg(long, value_name = "S")]
    pub window: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PrecisionArg {
    F64,
    F32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum NeighboursArg {
    Axis,
    Face,
    Full,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BenchBackend {
    Both,
    Cpu,
    Gpu,
}

/// The most busy threads `--pacing --load` starts.
const MAX_LOAD_THREADS: usize = 256;

/// The longest `--min-time`, s: an hour per row.
const MAX_MIN_TIME_S: f64 = 3600.0;

pub fn bench(args: BenchArgs) -> Result<()> {
    use rheotouch::bench::{
        BenchRow, bench_scene, cpu_bench_stepper, gpu_bench_stepper, row, time_steps,
    };
    if !(args.min_time > 0.0 && args.min_time <= MAX_MIN_TIME_S) {
        anyhow::bail!(
            "--min-time must be a positive number of seconds, at most {MAX_MIN_TIME_S} (each row is timed for at least this long); got {}",
            args.min_time
        );
    }
    if let Some(r) = args.refine.iter().find(|r| !(**r > 0.0 && r.is_finite())) {
        anyhow::bail!(
            "bench --refine {r}: a refinement must be a positive number of times per axis"
        );
    }
    // On stderr, so that --json's stdout stays one row per line.
    eprintln!("{}", rheotouch::bench::machine_line());
    if args.contact {
        return contact_report(&args);
    }
    if args.implicit {
        return implicit_report(&args);
    }
    if args.pacing {
        return pacing_report(&args);
    }
    if args.dispatch {
        return dispatch_report(&args);
    }
    if args.copy {
        let Some(ctx) = open_gpu(false, "")? else {
            anyhow::bail!("bench --copy needs a GPU adapter");
        };
        let r = rheotouch::bench::copy::copy_bandwidth(&ctx, 256 << 20, args.min_time)?;
        if args.json {
            outln!("{}", serde_json::to_string(&r)?);
        } else {
            outln!(
                "copy {} MiB on {}: {:.2} GB/s (read plus written, {} copies)",
                r.bytes >> 20,
                r.backend,
                r.bandwidth_gb_s,
                r.copies
            );
        }
        return Ok(());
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
    let ctx = match args.backend {
        BenchBackend::Cpu => None,
        b => open_gpu(b == BenchBackend::Both, "timing the CPU backend only")?,
    };
    if !args.json {
        outln!(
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
            outln!("{}", serde_json::to_string(r)?);
        } else {
            let d = r.divisions;
            outln!(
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

pub fn contact_report(args: &BenchArgs) -> Result<()> {
    if !(1..=4).contains(&args.reference_refine) {
        anyhow::bail!("--reference-refine must be 1 to 4");
    }
    let ctx = match args.backend {
        BenchBackend::Cpu => None,
        b => open_gpu(b == BenchBackend::Both, "the CPU backend only")?,
    };
    let report =
        rheotouch::bench::contact::table1_report(ctx, args.reference_refine, args.min_time)?;
    if args.json {
        out!("{}", report.json_lines());
    } else {
        out!("{}", report.markdown());
    }
    Ok(())
}

pub fn implicit_report(args: &BenchArgs) -> Result<()> {
    use rheotouch::bench::implicit::{
        force_deviation, implicit_row, implicit_scene_at, time_implicit,
    };
    if let Some(w) = args.window
        && !(w > 0.0 && w <= 4.0)
    {
        anyhow::bail!(
            "--window must be a positive number of simulated seconds, at most 4 (the \
             experiment's 5 s less the 0.3 s lead-in and the last 0.5 s); got {w}"
        );
    }
    let ctx = match args.backend {
        BenchBackend::Cpu => None,
        b => open_gpu(b == BenchBackend::Both, "timing the CPU backend only")?,
    };
    if !args.json {
        outln!(
            "{:>10} {:>7}  {:<44} {:>6} {:>14} {:>10} {:>8} {:>12}",
            "divisions",
            "nodes",
            "backend",
            "steps",
            "s per sim s",
            "CG it/step",
            "tol",
            "force dev"
        );
    }
    let refines = if args.refine.is_empty() {
        vec![1.0, 2.0, 4.0]
    } else {
        args.refine.clone()
    };

    let tolerances: Vec<Option<f64>> = if args.tolerance.is_empty() {
        vec![None]
    } else {
        args.tolerance.iter().map(|&t| Some(t)).collect()
    };
    let precisions = if args.solve_precision.is_empty() {
        vec![PrecisionArg::F64]
    } else {
        args.solve_precision.clone()
    };
    for (&refine, &tol, &precision) in refines
        .iter()
        .flat_map(|r| tolerances.iter().map(move |t| (r, t)))
        .flat_map(|(r, t)| precisions.iter().map(move |p| (r, t, p)))
    {
        let f32_solve = precision == PrecisionArg::F32;
        let solve = if f32_solve {
            rheotouch::scene::SolvePrecision::F32
        } else {
            rheotouch::scene::SolvePrecision::F64
        };
        let t = tol.unwrap_or(rheotouch::scene::DEFAULT_TOLERANCE);
        if !solve.accepts(t) {
            eprintln!(
                "bench: the f32 solve needs a tolerance of at least {:e}; its row at {t:e} is left out",
                rheotouch::model::F32_SOLVE_MIN_TOLERANCE
            );
            continue;
        }
        let mut scene = implicit_scene_at(refine, tol)?;
        scene.simulation.solve_precision = solve;
        let end = scene.simulation.duration - 0.5;
        let model = rheotouch::Model::from_scene(&scene)?;
        let mut steppers: Vec<Box<dyn Stepper>> = Vec::new();
        if args.backend != BenchBackend::Gpu {
            steppers.push(Box::new(rheotouch::CpuStepper::new(model.clone())));
        }
        // The GPU's solve is f32 whatever the scene says: one row of it per tolerance.
        if let Some(ctx) = ctx
            .as_ref()
            .filter(|_| !f32_solve || !precisions.contains(&PrecisionArg::F64))
        {
            match rheotouch::gpu::GpuStepper::new(ctx.clone(), model) {
                Ok(st) => steppers.push(Box::new(st)),
                Err(e @ rheotouch::Error::TooLargeForGpu { .. }) => eprintln!("gpu: {e}"),
                Err(e) => return Err(e.into()),
            }
        }
        for mut st in steppers {
            let timing = time_implicit(st.as_mut(), args.min_time, end, args.window)?;
            let mut r = implicit_row(&scene, st.backend_name(), st.step_s(), timing);
            if tol.is_some() && st.gpu().is_none() {
                r.force_deviation = Some(force_deviation(&scene, st.time_s())?);
            }
            if args.json {
                outln!("{}", serde_json::to_string(&r)?);
            } else {
                let d = r.divisions;
                outln!(
                    "{:>10} {:>7}  {:<44} {:>6} {:>14.3} {:>10} {:>8.0e} {:>12}",
                    format!("{}x{}x{}", d[0], d[1], d[2]),
                    r.nodes,
                    r.backend.chars().take(44).collect::<String>(),
                    r.steps,
                    r.wall_s_per_sim_s,
                    r.cg_iterations_per_step
                        .map_or("-".to_string(), |i| format!("{i:.1}")),
                    r.tolerance,
                    r.force_deviation
                        .map_or("-".to_string(), |e| format!("{e:.1e}"))
                );
            }
        }
    }
    Ok(())
}

/// `bench --pacing`: see [`rheotouch::bench::pacing`].
fn pacing_report(args: &BenchArgs) -> Result<()> {
    if !(args.seconds > 0.0 && args.seconds.is_finite()) {
        anyhow::bail!("--seconds must be a positive number of seconds");
    }
    if args.rounds == 0 {
        anyhow::bail!("--rounds must be at least 1");
    }
    if args.load > MAX_LOAD_THREADS {
        anyhow::bail!(
            "--load {}: at most {MAX_LOAD_THREADS} busy threads (each spins on a core; more only measure the scheduler)",
            args.load
        );
    }
    let scene = rheotouch::Scene::default_scene();
    let rows =
        rheotouch::bench::pacing::pacing_bench(&scene, args.seconds, args.rounds, args.load)?;
    if !args.json {
        outln!(
            "{:>5} {:>6} {:>5} {:>8} {:>7} {:>9} {:>9} {:>9} {:>9}",
            "round",
            "loop",
            "load",
            "ticks",
            "overrun",
            "per min",
            "p50 us",
            "p99 us",
            "max us"
        );
    }
    for r in &rows {
        if args.json {
            outln!("{}", serde_json::to_string(r)?);
        } else {
            outln!(
                "{:>5} {:>6} {:>5} {:>8} {:>7} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
                r.round,
                r.kind,
                r.load_threads,
                r.ticks,
                r.overruns,
                r.overruns_per_min,
                r.jitter_p50_us,
                r.jitter_p99_us,
                r.jitter_max_us
            );
        }
    }
    Ok(())
}

/// `NXxNYxNZ` as intervals per axis.
fn parse_lattice(s: &str) -> std::result::Result<[u64; 3], String> {
    let v: Vec<u64> = s
        .split(['x', 'X'])
        .map(|p| p.trim().parse::<u64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|e| format!("{s:?} is not NXxNYxNZ (whole numbers): {e}"))?;
    match v[..] {
        [x, y, z] if x > 0 && y > 0 && z > 0 => Ok([x, y, z]),
        _ => Err(format!(
            "{s:?} is not NXxNYxNZ: three positive interval counts, e.g. 20x10x14"
        )),
    }
}

/// `bench --dispatch`: see [`rheotouch::bench::dispatch`] and [`rheotouch::bench::solve`].
fn dispatch_report(args: &BenchArgs) -> Result<()> {
    let ctx = match args.backend {
        BenchBackend::Cpu => None,
        b => open_gpu(b == BenchBackend::Both, "timing the CPU path only")?,
    };
    let rows =
        rheotouch::bench::dispatch::dispatch_rows(ctx.as_ref(), args.min_time, &args.refine)?;
    if !args.json {
        outln!(
            "{:>10} {:<11} {:>7}  {:<14} {:>7} {:>13} {:>16} {:>7}",
            "divisions",
            "integrator",
            "dt s",
            "path",
            "steps",
            "s per sim s",
            "dispatch/sim s",
            "vs cpu"
        );
    }
    for r in rows {
        if args.json {
            outln!("{}", serde_json::to_string(&r)?);
        } else {
            let d = r.divisions;
            outln!(
                "{:>10} {:<11} {:>7.0e}  {:<14} {:>7} {:>13.3} {:>16} {:>7}",
                format!("{}x{}x{}", d[0], d[1], d[2]),
                r.integrator,
                r.dt_s,
                r.path,
                r.steps,
                r.wall_s_per_sim_s,
                r.dispatches_per_sim_s
                    .map_or("-".to_string(), |d| format!("{d:.0}")),
                r.vs_cpu.map_or("-".to_string(), |v| format!("{v:.1}x"))
            );
        }
    }
    if let Some(ctx) = &ctx {
        solve_report(args, ctx)?;
    }
    Ok(())
}

/// The solve table of `bench --dispatch` ([`rheotouch::bench::solve`]).
fn solve_report(args: &BenchArgs, ctx: &std::sync::Arc<rheotouch::GpuContext>) -> Result<()> {
    use rheotouch::bench::solve;
    let lattices = if args.lattice.is_empty() {
        solve::DEFAULT_LATTICES.to_vec()
    } else {
        args.lattice.clone()
    };
    let tolerances = if args.tolerance.is_empty() {
        solve::DEFAULT_TOLERANCES.to_vec()
    } else {
        args.tolerance.clone()
    };
    if !args.json {
        outln!();
        outln!(
            "implicit solve at 1 ms, GPU per-phase path ({}):",
            ctx.describe()
        );
        outln!(
            "{:>10} {:>6} {:<16} {:>5} {:>8} {:>9} {:>9} {:>7} {:>11} {:>9}",
            "divisions",
            "tol",
            "path",
            "steps",
            "iter/st",
            "recorded",
            "launched",
            "passes",
            "solve MB/st",
            "ms/step"
        );
    }
    solve::solve_rows(ctx, args.min_time, &lattices, &tolerances, |r| {
        if args.json {
            outln!("{}", serde_json::to_string(&r)?);
        } else {
            let d = r.divisions;
            outln!(
                "{:>10} {:>6.0e} {:<16} {:>5} {:>8.2} {:>9.1} {:>9.1} {:>7} {:>11.2} {:>9}",
                format!("{}x{}x{}", d[0], d[1], d[2]),
                r.tolerance,
                r.path,
                r.steps,
                r.iterations_per_step,
                r.dispatches_recorded_per_step,
                r.dispatches_launched_per_step,
                r.vector_passes_per_iteration,
                r.solve_bytes_per_step / 1e6,
                r.wall_s_per_step
                    .map_or("-".to_string(), |w| format!("{:.1}", w * 1e3))
            );
        }
        Ok::<(), anyhow::Error>(())
    })
}
