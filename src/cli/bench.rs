//! `rheotouch bench`: the throughput table; `--contact` runs the Table-1 report of [`rheotouch::bench::contact`].

use anyhow::Result;
use clap::{Args, ValueEnum};

use rheotouch::gpu::GpuStepper;
use rheotouch::{CpuStepper, Model, Scene, Stepper};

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
    /// With --contact: how many times the reference refines the default lattice per axis.
    #[arg(long, default_value_t = 2, value_name = "N")]
    pub reference_refine: u64,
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

pub fn bench(args: BenchArgs) -> Result<()> {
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
    let ctx = match args.backend {
        BenchBackend::Cpu => None,
        b => open_gpu(b == BenchBackend::Both, "timing the CPU backend only")?,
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

pub fn contact_report(args: &BenchArgs) -> Result<()> {
    use rheotouch::bench::contact::{
        Table1Row, cpu_contact_eval_s, eval_us_at, force_error, press_force, table1_scene,
    };
    use rheotouch::bench::time_steps;
    use rheotouch::scene::PenaltyKind;
    if !(1..=4).contains(&args.reference_refine) {
        anyhow::bail!("--reference-refine must be 1 to 4");
    }
    let ctx = match args.backend {
        BenchBackend::Cpu => None,
        b => open_gpu(b == BenchBackend::Both, "the CPU backend only")?,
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
