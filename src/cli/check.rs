//! `rheotouch check`: one scene on both backends, deviations against tolerances.

use std::path::PathBuf;

use super::*;
use anyhow::Result;
use clap::Args;

#[derive(Args, Debug)]
pub struct CheckArgs {
    /// Scene file (TOML). Default: the embedded paper experiment.
    pub scene: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

pub fn check(args: CheckArgs) -> Result<()> {
    let (scene, name) = load_scene(&args.scene)?;
    let ctx = open_gpu(false, "")?.context("no GPU adapter")?;
    if let Some(n) = rheotouch::run::long_run_notice(&scene, &rheotouch::Model::from_scene(&scene)?)
    {
        eprintln!("notice: {n}, on each backend; Ctrl-C stops it");
    }
    let r = rheotouch::check::compare_backends(&scene, ctx)?;
    if args.json {
        outln!("{}", serde_json::to_string(&r)?);
    } else {
        outln!("check {name} on {} ({} steps)", r.adapter, r.steps);
        outln!(
            "  node positions: max deviation {:.3e} m, tolerance {:.3e} m",
            r.max_position_dev_m,
            r.position_tol_m
        );
        outln!(
            "  forces: max deviation {:.3e} N, tolerance {:.3e} N (1e-3 of the {:.4} N peak, plus two contact flips)",
            r.max_force_dev_n,
            r.force_tol_n,
            r.peak_force_n
        );
        outln!(
            "  chatter (largest second difference of a tool's force between samples, of its peak): cpu {:.2} %, gpu {:.2} %",
            100.0 * r.cpu_chatter,
            100.0 * r.gpu_chatter
        );
        outln!("  {}", if r.pass() { "PASS" } else { "FAIL" });
    }
    if r.pass() {
        Ok(())
    } else {
        anyhow::bail!("GPU and CPU results differ beyond the tolerances")
    }
}
