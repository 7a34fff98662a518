//! `rheotouch identify` and `rheotouch synth`: fitting a measured force waveform, and writing a synthetic one.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use super::*;

#[derive(Args, Debug)]
pub struct IdentifyArgs {
    /// The measured waveform: CSV with a header row (time, force, optionally distance).
    pub measured: PathBuf,
    /// The experiment's scene. Default: the paper's experiment.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Write the fitted scene here (runnable with `rheotouch run`).
    #[arg(long, default_value = "fitted.toml")]
    pub out: PathBuf,
    /// Write report.md and fit.svg into this folder.
    #[arg(long, value_name = "DIR")]
    pub report: Option<PathBuf>,
    /// Time column (header name or 0-based index).
    #[arg(long)]
    pub time_col: Option<String>,
    /// Force column (header name or 0-based index).
    #[arg(long)]
    pub force_col: Option<String>,
    /// Displacement column (header name or 0-based index).
    #[arg(long)]
    pub disp_col: Option<String>,
    /// The tool whose force was measured (name). Default: the first tool.
    #[arg(long)]
    pub tool: Option<String>,
    /// Iterations: Jacobians per start for levenberg-marquardt (default 40), iterations
    /// per stage and start for nelder-mead (default 200).
    #[arg(long)]
    pub iters: Option<u64>,
    /// The optimiser: levenberg-marquardt (default) or nelder-mead (derivative-free, for comparison).
    #[arg(long, default_value = "levenberg-marquardt", value_parser = ["levenberg-marquardt", "lm", "nelder-mead", "nm"])]
    pub method: String,
    /// Starts of the multi-start (levenberg-marquardt): the scene's values, then others
    /// within a factor 2, tried only when the first does not reach the noise floor.
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u64).range(1..=64))]
    pub starts: u64,
    /// After the fit, the error along each flagged parameter with the others refitted
    /// (`--profile`), or along the named ones (`--profile k,c1`; `flagged` names the
    /// flagged ones): the check of a flag.
    #[arg(long, value_delimiter = ',', num_args = 0.., default_missing_value = "flagged")]
    pub profile: Option<Vec<String>>,
    /// Print each iteration (sum of squares, mean error, parameters) to stderr.
    #[arg(long)]
    pub trace: bool,
    /// Take the phases from the data (displacement or force) instead of the scene's motion.
    #[arg(long)]
    pub phases_from_data: bool,
    /// Hold these parameters at the scene's values (comma-separated: lambda, mu, k, c1,
    /// c2, mass), e.g. `--fix mass` for a weighed object.
    #[arg(long, value_delimiter = ',')]
    pub fix: Vec<String>,
    /// The testing machine's compliance, m/N (measured by pressing the plates together
    /// without a sample), simulated in series with every tool; without it `lambda` takes
    /// up the machine's give.
    #[arg(long, default_value_t = 0.0)]
    pub compliance: f64,
}

#[derive(Args, Debug)]
pub struct SynthArgs {
    /// Scene to simulate. Default: the paper's experiment.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Output CSV (`Time (s),Force (N),Distance (mm)`).
    #[arg(long)]
    pub out: PathBuf,
    /// Standard deviation of added Gaussian noise, N.
    #[arg(long, default_value_t = 0.0)]
    pub noise: f64,
    /// Sample rate, Hz.
    #[arg(long, default_value_t = 100.0)]
    pub rate: f64,
    /// Seed of the noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Record until this time, s (default: the scene's duration).
    #[arg(long)]
    pub until: Option<f64>,
    /// The testing machine's compliance, m/N: each tool stands back from its path by this
    /// times its force, while `Distance` records the path (a machine's crosshead).
    #[arg(long, default_value_t = 0.0)]
    pub compliance: f64,
}

pub fn identify(args: IdentifyArgs) -> Result<()> {
    use rheotouch::identify::{Columns, FitOptions, Measured, fit, phases, report};
    if args.iters == Some(0) {
        anyhow::bail!("--iters 0: a fit needs at least one iteration");
    }
    let mut inputs = vec![args.measured.as_path()];
    inputs.extend(args.scene.as_deref());
    check_output("--out", &args.out, None, &inputs)?;
    if let Some(d) = &args.report {
        check_output_dir("--report", d)?;
        let parent = d.parent().filter(|p| !p.as_os_str().is_empty());
        if let Some(p) = parent.filter(|p| !p.is_dir()) {
            anyhow::bail!(
                "--report {}: the folder {} does not exist (create it first)",
                d.display(),
                p.display()
            );
        }
        let (md, svg) = (d.join("report.md"), d.join("fit.svg"));
        check_distinct(&[
            ("--out", &args.out),
            ("--report (report.md)", &md),
            ("--report (fit.svg)", &svg),
        ])?;
    }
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
    outln!(
        "phases: loading {:.3}-{:.3} s, holding {:.3}-{:.3} s ({} samples)",
        ph.loading.0,
        ph.loading.1,
        ph.holding.0,
        ph.holding.1,
        m.time_s.len()
    );
    let names = |flag: &str, list: &[String]| {
        list.iter()
            .map(|n| {
                fit::PARAM_NAMES
                    .iter()
                    .position(|p| p.eq_ignore_ascii_case(n.trim()))
                    .ok_or_else(|| {
                        anyhow::anyhow!("{flag} {n:?}: not a parameter; use {:?}", fit::PARAM_NAMES)
                    })
            })
            .collect::<Result<Vec<usize>>>()
    };
    let fixed = names("--fix", &args.fix)?;
    let method = if args.method.starts_with('n') {
        fit::Method::NelderMead
    } else {
        fit::Method::LevenbergMarquardt
    };
    let profile = match &args.profile {
        None => fit::ProfileRequest::default(),
        Some(v) => {
            let (flagged, named): (Vec<String>, Vec<String>) =
                v.iter().cloned().partition(|n| n.trim() == "flagged");
            fit::ProfileRequest {
                flagged: v.is_empty() || !flagged.is_empty(),
                params: names("--profile", &named)?,
            }
        }
    };
    let opts = FitOptions {
        tool: tool_index(&scene, &args.tool)?,
        max_iters: args.iters.unwrap_or(match method {
            fit::Method::NelderMead => fit::NM_ITERATIONS,
            fit::Method::LevenbergMarquardt => fit::LM_ITERATIONS,
        }),
        progress: std::io::stderr().is_terminal(),
        fixed,
        method,
        starts: args.starts as usize,
        profile,
        trace: args.trace,
        compliance_m_per_n: args.compliance,
    };
    let start = std::time::Instant::now();
    let f = rheotouch::identify::identify(&scene, &m, &ph, &opts)?;
    let wall = start.elapsed().as_secs_f64();
    let fitted = fit::with_params(&scene, &f.params);
    let name = args.measured.display().to_string();
    let header = format!(
        "# Fitted by `rheotouch identify` to {name}: mean absolute force error {:.4} N over \
         loading and holding.{}\n",
        f.mae_overall_n,
        if f.interrupted {
            "\n# INTERRUPTED by a signal: the best parameters so far, not converged."
        } else {
            ""
        }
    );
    rheotouch::output::atomic::write(&args.out, (header + &fitted.to_toml()).as_bytes())?;
    out!("{}", report::markdown(&f, &name, wall));
    for fl in &f.flags {
        eprintln!("warning: {}", fl.reason);
    }
    outln!("\nwrote the fitted scene to {}", args.out.display());
    if let Some(dir) = &args.report {
        report::write(dir, &scene, &m, &f, opts.tool, &name, wall)?;
        outln!(
            "wrote {} and {}",
            dir.join("report.md").display(),
            dir.join("fit.svg").display()
        );
    }
    if f.interrupted {
        anyhow::bail!(
            "interrupted by a signal: the best fit so far ({} simulations, not converged) \
             was written to {}",
            f.evaluations,
            args.out.display()
        );
    }
    Ok(())
}

pub fn synth(args: SynthArgs) -> Result<()> {
    use rheotouch::identify::synth::{SynthOptions, synthesize, write_csv};
    let inputs: Vec<&std::path::Path> = args.scene.iter().map(|p| p.as_path()).collect();
    check_output("--out", &args.out, None, &inputs)?;
    let (scene, name) = load_scene(&args.scene)?;
    let m = synthesize(
        &scene,
        &SynthOptions {
            rate_hz: args.rate,
            noise_n: args.noise,
            seed: args.seed,
            tool: 0,
            until_s: args.until,
            compliance_m_per_n: args.compliance,
        },
    )?;
    write_csv(&m, &args.out)?;
    outln!(
        "wrote {} samples of {name} to {}",
        m.time_s.len(),
        args.out.display()
    );
    Ok(())
}
