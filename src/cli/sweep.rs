//! `rheotouch sweep`: speed against error.

use std::path::PathBuf;

use super::*;
use anyhow::{Context, Result};
use clap::Args;

use rheotouch::Scene;

#[derive(Args, Debug)]
pub struct SweepArgs {
    /// Scene files (TOML); each is one row group (compare penalties by giving one scene
    /// per penalty). Default: the embedded paper experiment.
    pub scenes: Vec<PathBuf>,
    /// Lattice refinements over each scene's own divisions.
    #[arg(long, value_delimiter = ',', default_values_t = [0.5, 1.0, 1.5, 2.0])]
    pub refine: Vec<f64>,
    /// Integrator steps, s (each must divide the scene's output interval).
    #[arg(long, value_delimiter = ',', default_values_t = [1e-4, 2.5e-4, 5e-4, 1e-3])]
    pub dt: Vec<f64>,
    /// Integrators.
    #[arg(long, value_delimiter = ',', default_values_t = [String::from("symplectic"), String::from("implicit")])]
    pub integrator: Vec<String>,
    /// Voxel edges of the volume tools, m (default: each scene's own).
    #[arg(long, value_delimiter = ',')]
    pub voxel: Vec<f64>,
    /// Backends: cpu, gpu (skipped with a notice when there is no adapter).
    #[arg(long, value_delimiter = ',', default_values_t = [String::from("cpu"), String::from("gpu")])]
    pub backend: Vec<String>,
    /// Simulated time per run, s (default: each scene's duration).
    #[arg(long)]
    pub duration: Option<f64>,
    /// The reference's refinement over the finest lattice of the grid.
    #[arg(long, default_value_t = 1.0)]
    pub reference_refine: f64,
    /// Link weightings to compare side by side: cell, uniform (default: each scene's own).
    /// The reference always uses cell weights.
    #[arg(long, value_delimiter = ',')]
    pub weights: Vec<String>,
    /// Error bound of the real-time summary, relative.
    #[arg(long, default_value_t = 0.05)]
    pub max_error: f64,
    /// Output folder: sweep.md, sweep.csv, sweep.svg (created if missing).
    #[arg(long, default_value = "sweep")]
    pub out: PathBuf,
}

pub fn sweep(args: SweepArgs) -> Result<()> {
    use rheotouch::model::LinkWeights;
    use rheotouch::scene::IntegratorKind;
    use rheotouch::sweep::{SweepBackend, SweepGrid, markdown, plot, write_csv};
    let integrators = parse_words(
        "--integrator",
        &args.integrator,
        &[
            ("symplectic", IntegratorKind::Symplectic),
            ("implicit", IntegratorKind::Implicit),
        ],
    )?;
    let backends = parse_words(
        "--backend",
        &args.backend,
        &[("cpu", SweepBackend::Cpu), ("gpu", SweepBackend::Gpu)],
    )?;
    let weights = parse_words(
        "--weights",
        &args.weights,
        &[
            ("cell", LinkWeights::Cell),
            ("uniform", LinkWeights::Uniform),
        ],
    )?;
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
        open_gpu(true, "sweeping the CPU backend only")?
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
        weights,
    };
    grid.validate()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create the folder {}", args.out.display()))?;
    let rows = rheotouch::sweep::sweep(&scenes, &grid, gpu, |line| eprintln!("{line}"))?;
    let machine = format!(
        "{}{}",
        rheotouch::bench::machine_line().trim_start_matches("machine: "),
        rows.iter()
            .find(|r| r.backend.starts_with("gpu"))
            .map(|r| format!(", {}", r.backend))
            .unwrap_or_default()
    );
    let md = markdown(&rows, args.max_error, &machine);
    let md_path = args.out.join("sweep.md");
    rheotouch::output::atomic::write(&md_path, md.as_bytes())?;
    write_csv(&args.out.join("sweep.csv"), &rows)?;
    plot(
        &args.out.join("sweep.svg"),
        &rows,
        "rheotouch sweep: wall time per simulated second against force error",
    )?;
    out!("{md}");
    eprintln!(
        "wrote {}, sweep.csv and sweep.svg ({} runs)",
        md_path.display(),
        rows.len()
    );
    if rheotouch::run::stop_requested() {
        anyhow::bail!(
            "stopped by a signal: the {} runs finished before it are kept in {}",
            rows.len(),
            args.out.display()
        );
    }
    Ok(())
}

/// Each of `given` as the value `words` names for it, or an error naming `flag` and the
/// words it takes.
fn parse_words<T: Copy>(flag: &str, given: &[String], words: &[(&str, T)]) -> Result<Vec<T>> {
    given
        .iter()
        .map(|g| {
            words
                .iter()
                .find(|(w, _)| w == g)
                .map(|&(_, v)| v)
                .ok_or_else(|| {
                    let names: Vec<&str> = words.iter().map(|(w, _)| *w).collect();
                    anyhow::anyhow!("{flag} {g:?}: expected {}", names.join(" or "))
                })
        })
        .collect()
}
