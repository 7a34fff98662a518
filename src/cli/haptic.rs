//! `rheotouch haptic`: a haptic device driving a tool through the 1 kHz servo loop.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Result;
use clap::{Args, ValueEnum};

use super::*;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DeviceArg {
    /// Replays the driven tool's keyframes (or --trajectory) in real time.
    Scripted,
    /// A PHANToM / Geomagic Touch through OpenHaptics (libHD.so, loaded at run time).
    Openhaptics,
    /// A Force Dimension omega, sigma, delta, lambda or a Novint Falcon through the Force
    /// Dimension SDK (libdhd.so, loaded at run time).
    Forcedimension,
    /// A Haply Inverse3 through the Haply Inverse Service (WebSocket).
    Haply,
}

#[derive(Args, Debug)]
pub struct HapticArgs {
    /// Scene file. Default: the paper's experiment (the device drives plate_left).
    pub scene: Option<PathBuf>,
    /// The haptic device.
    #[arg(long, value_enum, default_value_t = DeviceArg::Scripted)]
    pub device: DeviceArg,
    /// Servo rate, Hz (overrides the scene's haptic.rate).
    #[arg(long)]
    pub rate: Option<f64>,
    /// Stop after this many seconds (default: the scene's duration for a scripted device,
    /// until Ctrl-C for a real one).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Write the loop statistics here as one JSON object.
    #[arg(long, value_name = "FILE.json")]
    pub stats: Option<PathBuf>,
    /// Write the per-tick record (time, device and scene position, force sent) here.
    #[arg(long, value_name = "FILE.csv")]
    pub ticks: Option<PathBuf>,
    /// Scripted device: a trajectory CSV (t, x, y, z in s and m, device frame) instead of
    /// the tool's keyframes.
    #[arg(long, value_name = "FILE.csv")]
    pub trajectory: Option<PathBuf>,
    /// OpenHaptics: the HD library to load (default libHD.so, or RHEOTOUCH_LIBHD).
    #[arg(long, value_name = "PATH")]
    pub libhd: Option<String>,
    /// Force Dimension: the DHD library to load (default libdhd.so, or RHEOTOUCH_LIBDHD).
    #[arg(long, value_name = "PATH")]
    pub libdhd: Option<String>,
    /// Force Dimension: the device to open, 0 to 7 (default: the first found).
    #[arg(long, value_name = "N")]
    pub device_id: Option<u8>,
    /// Haply: the Inverse Service's WebSocket address (default ws://localhost:10001, or
    /// RHEOTOUCH_HAPLY_URL).
    #[arg(long, value_name = "URL")]
    pub haply_url: Option<String>,
    /// Where the physics runs.
    #[arg(long, value_enum, default_value_t = Backend::Auto)]
    pub backend: Backend,
}

/// Set by Ctrl-C, SIGTERM or SIGHUP (the handler in `cli/mod.rs`).
pub static INTERRUPTED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

pub fn haptic(args: HapticArgs) -> Result<()> {
    use rheotouch::haptics::{
        DeviceSpecs, ForceDimensionDevice, HaplyDevice, HapticDevice, HapticSetup,
        OpenHapticsDevice, ScriptedDevice, run_session,
    };
    use std::sync::atomic::{AtomicBool, Ordering};
    let inputs: Vec<&std::path::Path> = args.scene.iter().map(|p| p.as_path()).collect();
    for (flag, p) in [("--ticks", &args.ticks), ("--stats", &args.stats)] {
        if let Some(p) = p {
            check_output(flag, p, None, &inputs)?;
        }
    }
    if let (Some(t), Some(s)) = (&args.ticks, &args.stats) {
        check_distinct(&[("--ticks", t), ("--stats", s)])?;
    }
    let (mut scene, name) = load_scene(&args.scene)?;
    if let Some(r) = args.rate {
        scene.haptic.get_or_insert_with(Default::default).rate = Some(r);
        // The flag's error names the flag and the value given, not the scene key.
        match scene.validate() {
            Err(rheotouch::Error::Invalid { field, message }) if field == "haptic.rate" => {
                anyhow::bail!("--rate {r}: {message}")
            }
            other => other?,
        }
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
        DeviceArg::Forcedimension => {
            let mut d = ForceDimensionDevice::new(args.libdhd.clone(), args.device_id)?;
            // Open now to learn the system type and its specs.
            d.open()?;
            d.close()?;
            Box::new(d)
        }
        DeviceArg::Haply => Box::new(HaplyDevice::new(args.haply_url.clone())),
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
        _ => None,
    });
    let stepper = make_stepper(args.backend, &scene)?;
    outln!("scene: {name}");
    outln!(
        "device: {} driving tool {:?}; backend: {}; servo {} Hz; press Ctrl-C (or send SIGTERM) to stop",
        device.specs().name,
        scene.tools[setup.tool].name,
        stepper.backend_name(),
        setup.settings.rate_hz
    );
    match setup.settings.coupling {
        Some(c) => outln!(
            "coupling: virtual, {:.0} N/m, {:.2} N*s/m, tool {:.4} kg (with the passivity \
             controller)",
            c.stiffness_n_per_m,
            c.damping_n_s_per_m,
            c.tool_mass_kg
        ),
        None => outln!("coupling: direct"),
    }
    // A second signal must not end the process before the force is zeroed and the
    // statistics are written.
    super::HARD_STOP_ON_SECOND.store(false, Ordering::SeqCst);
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
    outln!(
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
    outln!(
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
    if report.skipped_s > 0.0 {
        outln!(
            "physics behind real time: it skipped {:.3} s of device time to keep up (simulated \
             time ran at {:.0} % of real time; [haptic] on_lag = \"stop\" ends the session instead)",
            report.skipped_s,
            100.0 * (1.0 - report.skipped_s / st.duration_s.max(1e-9)).max(0.0)
        );
    }
    outln!(
        "energy into the device {:.3e} J; clutch held {} ticks, force paused {} ticks",
        st.energy_into_device_j,
        st.clutched_ticks,
        st.paused_ticks
    );
    if let Some(p) = &args.stats {
        rheotouch::output::atomic::write(p, (serde_json::to_string_pretty(st)? + "\n").as_bytes())?;
    }
    if let Some(p) = &args.ticks {
        let mut w = csv::Writer::from_writer(Vec::new());
        w.write_record([
            "t", "dev_x", "dev_y", "dev_z", "x", "y", "z", "fx", "fy", "fz", "tx", "ty", "tz",
        ])?;
        for t in &report.ticks {
            let mut r = vec![t.time_s];
            r.extend(t.device_position_m);
            r.extend(t.scene_position_m);
            r.extend(t.force_n);
            r.extend(t.torque_n_m);
            w.write_record(r.iter().map(|v| format!("{v:e}")))?;
        }
        let bytes = w
            .into_inner()
            .map_err(|e| anyhow::anyhow!("--ticks {}: {e}", p.display()))?;
        rheotouch::output::atomic::write(p, &bytes)?;
    }
    match &st.fault {
        Some(f) => {
            if INTERRUPTED.load(Ordering::Relaxed) {
                outln!("stopped by a signal (Ctrl-C, SIGTERM or SIGHUP); force zeroed");
            }
            anyhow::bail!("the session stopped the force: {f}")
        }
        None => {
            if INTERRUPTED.load(Ordering::Relaxed) {
                outln!("stopped by a signal (Ctrl-C, SIGTERM or SIGHUP); force zeroed");
            }
            Ok(())
        }
    }
}
