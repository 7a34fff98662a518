//! The `rheotouch` command line, one file per command; [`backend`] opens the backend a
//! command asked for. Errors reach the user as one `error: ...` line (anyhow, at this
//! edge only).

/// `println!` that returns an error (a full disk, a closed pipe) instead of panicking.
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout(), $($arg)*)
            .map_err(|e| anyhow::anyhow!("cannot write to standard output: {e}"))?
    }};
}

/// `print!` that returns an error instead of panicking.
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let mut o = std::io::stdout();
        write!(o, $($arg)*)
            .and_then(|_| o.flush())
            .map_err(|e| anyhow::anyhow!("cannot write to standard output: {e}"))?
    }};
}

mod backend;
mod bench;
mod check;
mod haptic;
mod identify;
mod run;
mod sweep;
mod view;

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

use rheotouch::Scene;
use rheotouch::scene::DEFAULT_SCENE_TOML;

pub use backend::*;
pub use bench::*;
pub use check::*;
pub use haptic::*;
pub use identify::*;
pub use run::*;
pub use sweep::*;
pub use view::*;

/// Checks, before any work, that `path` can be written as the output of `flag`: not a
/// folder, in a folder that exists, with the extension `ext` (when given), and not one of
/// the command's `inputs` (which it would overwrite).
pub fn check_output(
    flag: &str,
    path: &std::path::Path,
    ext: Option<&str>,
    inputs: &[&std::path::Path],
) -> Result<()> {
    if path.is_dir() {
        anyhow::bail!("{flag} {}: is a folder; give a file name", path.display());
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => std::path::Path::new("."),
    };
    if !parent.is_dir() {
        anyhow::bail!(
            "{flag} {}: the folder {} does not exist (create it first)",
            path.display(),
            parent.display()
        );
    }
    if let Some(ext) = ext
        && path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            != Some(ext.to_string())
    {
        anyhow::bail!("{flag} {}: must end in .{ext}", path.display());
    }
    if let Err(e) = rheotouch::output::atomic::probe(path) {
        anyhow::bail!(
            "{flag} {}: cannot write in the folder {}: {e}",
            path.display(),
            parent.display()
        );
    }
    if let Ok(out) = path.canonicalize() {
        for input in inputs {
            if input.canonicalize().is_ok_and(|i| i == out) {
                anyhow::bail!(
                    "{flag} {} is the input {}: it would be overwritten (choose another name)",
                    path.display(),
                    input.display()
                );
            }
        }
    }
    Ok(())
}

/// Checks, before any work, that no two of a command's outputs (flag, file) are the same
/// file: the second would overwrite the first.
pub fn check_distinct(outputs: &[(&str, &std::path::Path)]) -> Result<()> {
    let key = |p: &std::path::Path| {
        let abs = std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
        match (abs.parent().map(|d| d.canonicalize()), abs.file_name()) {
            (Some(Ok(dir)), Some(name)) => dir.join(name),
            _ => abs,
        }
    };
    for (i, (flag_a, a)) in outputs.iter().enumerate() {
        for (flag_b, b) in &outputs[..i] {
            if key(a) == key(b) {
                anyhow::bail!(
                    "{flag_b} {} and {flag_a} {} are the same file: one would overwrite the \
                     other (give each its own name)",
                    b.display(),
                    a.display()
                );
            }
        }
    }
    Ok(())
}

/// Checks that the folder an output folder `dir` of `flag` goes in exists (the folder
/// itself is created) and that `dir` is not a file.
pub fn check_output_dir(flag: &str, dir: &std::path::Path) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        anyhow::bail!("{flag} {}: is a file, not a folder", dir.display());
    }
    Ok(())
}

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

pub fn main() -> ExitCode {
    // Piping into `head` closes stdout early: end quietly, as other Unix tools do, instead
    // of panicking on the broken pipe.
    #[cfg(unix)]
    // SAFETY: restoring the default SIGPIPE disposition before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    quiet_mesa_loader();
    install_stop_signals();
    let cli = Cli::parse();
    let result = match cli.command {
        None => run(RunArgs {
            vtk_every: 0.1,
            ..RunArgs::default()
        }),
        Some(Command::Run(args)) => run(args),
        Some(Command::Scene) => (|| -> Result<()> {
            out!("{DEFAULT_SCENE_TOML}");
            Ok(())
        })(),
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
            if rheotouch::run::stop_requested()
                || matches!(
                    e.downcast_ref::<rheotouch::Error>(),
                    Some(rheotouch::Error::Interrupted { .. })
                )
            {
                // 128 + SIGINT, as shells report a job stopped by a signal.
                ExitCode::from(130)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

/// Whether a second terminating signal ends the process at once (not during a haptic
/// session, which zeroes the device's force on the first and must get to finish).
pub static HARD_STOP_ON_SECOND: std::sync::atomic::AtomicBool =
    std::sync::atomic::AtomicBool::new(true);

extern "C" fn on_stop_signal(sig: libc::c_int) {
    use std::sync::atomic::Ordering;
    if rheotouch::run::stop_requested() && HARD_STOP_ON_SECOND.load(Ordering::SeqCst) {
        // SAFETY: _exit is async-signal-safe.
        unsafe { libc::_exit(128 + sig) };
    }
    rheotouch::run::request_stop();
    haptic::INTERRUPTED.store(true, Ordering::SeqCst);
}

/// Ctrl-C, SIGTERM and SIGHUP ask the running command to stop at a clean point (a run at
/// its next sample, with its outputs flushed; a haptic session with the force zeroed and
/// its statistics written); a second one ends the process at once.
fn install_stop_signals() {
    #[cfg(unix)]
    for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
        // SAFETY: the handler only stores to atomics (or calls _exit).
        unsafe {
            libc::signal(sig, on_stop_signal as *const () as libc::sighandler_t);
        }
    }
}

pub fn parse_size(s: &str) -> Result<(u32, u32)> {
    let bad =
        || anyhow::anyhow!("--frame-size {s:?}: expected WIDTHxHEIGHT in pixels, e.g. 960x540");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    Ok((
        w.trim().parse().map_err(|_| bad())?,
        h.trim().parse().map_err(|_| bad())?,
    ))
}

/// A colour map by name, refused where the scene lacks what it shows.
pub fn parse_colour(
    s: &str,
    model: &rheotouch::Model,
) -> Result<rheotouch::view::colour::ColourMap> {
    use rheotouch::view::colour::ColourMap;
    let names: Vec<&str> = ColourMap::ALL.iter().map(|m| m.name()).collect();
    let map = ColourMap::parse(s)
        .ok_or_else(|| anyhow::anyhow!("--colour {s:?}: expected one of {}", names.join(", ")))?;
    if !map.available(model) {
        anyhow::bail!("--colour pressure: the scene has no volume term ([material] bulk)");
    }
    Ok(map)
}

pub fn parse_divisions(s: &str) -> Result<[u64; 3]> {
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

pub fn load_scene(p: &Option<PathBuf>) -> Result<(Scene, String)> {
    Ok(match p {
        Some(p) => (Scene::from_path(p)?, p.display().to_string()),
        None => (
            Scene::default_scene(),
            "<default: paper experiment>".to_string(),
        ),
    })
}

pub fn tool_index(scene: &Scene, name: &Option<String>) -> Result<usize> {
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

/// Mesa's Vulkan loader prints `error: XDG_RUNTIME_DIR is invalid or not set in the
/// environment.` (twice) on stderr whenever that variable is missing, as it is under a
/// plain `sudo`, in containers and in CI, though nothing fails. Give it a private folder
/// of its own (mode 0700, as the XDG spec asks), so that a successful run prints no line
/// that starts with `error`.
fn quiet_mesa_loader() {
    let valid = std::env::var_os("XDG_RUNTIME_DIR")
        .map(PathBuf::from)
        .is_some_and(|d| d.is_absolute() && d.is_dir());
    if valid {
        return;
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
        // SAFETY: getuid has no preconditions.
        let uid = unsafe { libc::getuid() };
        let dir = std::env::temp_dir().join(format!("rheotouch-runtime-{uid}"));
        let made = std::fs::DirBuilder::new()
            .mode(0o700)
            .create(&dir)
            .or_else(|e| {
                if e.kind() == std::io::ErrorKind::AlreadyExists {
                    Ok(())
                } else {
                    Err(e)
                }
            })
            .is_ok();
        let private = std::fs::symlink_metadata(&dir)
            .is_ok_and(|m| m.is_dir() && m.uid() == uid && m.permissions().mode() & 0o077 == 0);
        if made && private {
            // SAFETY: called first thing in main, before any other thread exists.
            unsafe { std::env::set_var("XDG_RUNTIME_DIR", &dir) };
        }
    }
}
