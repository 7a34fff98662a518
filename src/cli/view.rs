//! `rheotouch view`: the live viewer.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use super::*;

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ViewDeviceArg {
    /// Drag the tool with the mouse; the force is shown, not felt.
    Mouse,
    /// Replays the driven tool's keyframes in real time.
    Scripted,
    /// A PHANToM / Geomagic Touch through OpenHaptics (libHD.so, loaded at run time).
    Openhaptics,
    /// A Force Dimension device or a Novint Falcon through libdhd (loaded at run time).
    Forcedimension,
    /// A Haply Inverse3 through the Haply Inverse Service (WebSocket).
    Haply,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ViewBackend {
    /// The CPU stepper (f64); positions uploaded once per frame.
    Cpu,
    /// The GPU stepper on the window's adapter; the vertex stage reads its buffer.
    Gpu,
}

#[derive(Args, Debug)]
pub struct ViewArgs {
    /// Scene file. Default: the paper's experiment (the device drives plate_left).
    pub scene: Option<PathBuf>,
    /// The device driving the scene's `[haptic]` tool.
    #[arg(long, value_enum, default_value_t = ViewDeviceArg::Mouse)]
    pub device: ViewDeviceArg,
    /// Physics backend.
    #[arg(long, value_enum, default_value_t = ViewBackend::Cpu)]
    pub backend: ViewBackend,
    /// OpenHaptics: path of libHD (default: RHEOTOUCH_LIBHD or libHD.so).
    #[arg(long)]
    pub libhd: Option<PathBuf>,
    /// Force Dimension: path of libdhd (default: RHEOTOUCH_LIBDHD or libdhd.so).
    #[arg(long)]
    pub libdhd: Option<PathBuf>,
    /// Force Dimension: the device to open, 0 to 7 (default: the first found).
    #[arg(long, value_name = "N")]
    pub device_id: Option<u8>,
    /// Haply: the Inverse Service's WebSocket address (default ws://localhost:10001, or
    /// RHEOTOUCH_HAPLY_URL).
    #[arg(long, value_name = "URL")]
    pub haply_url: Option<String>,
    /// Close the window after this many frames (smoke tests, frame-rate measurements).
    #[arg(long, value_name = "N")]
    pub frames_limit: Option<u64>,
    /// Where the overlay's CSV button writes the force record.
    #[arg(long, default_value = "view_forces.csv")]
    pub csv: PathBuf,
    /// Window size in logical pixels, WxH.
    #[arg(long, default_value = "1280x800")]
    pub size: String,
    /// The camera: azimuth and elevation in degrees and optionally the distance in m
    /// (azimuth 0: the eye on the -y side, 90: on the +x side). Default: looking at the
    /// side the driven tool acts on (`R` returns there).
    #[arg(long, value_name = "AZ,EL[,DIST]")]
    pub camera: Option<String>,
    /// What colours the object: displacement (m), penetration (m), pressure (Pa; scenes
    /// with a volume term) or plain (`C` cycles them).
    #[arg(long, value_name = "MAP", default_value = "displacement")]
    pub colour: String,
    /// Frames per second at most; between frames the window's thread sleeps and leaves the
    /// cores to the physics (0: draw as fast as possible).
    #[arg(long, value_name = "HZ", default_value_t = 30.0)]
    pub max_fps: f64,
    /// Write the frame rate and loop rates as JSON here when the window closes.
    #[arg(long, value_name = "FILE.json")]
    pub stats: Option<PathBuf>,
}

pub fn view(args: ViewArgs) -> Result<()> {
    use rheotouch::view::window::{ViewerDevice, ViewerOptions, run_viewer};
    let inputs: Vec<&std::path::Path> = args.scene.iter().map(|p| p.as_path()).collect();
    check_output("--csv", &args.csv, None, &inputs)?;
    if let Some(p) = &args.stats {
        check_output("--stats", p, None, &inputs)?;
        check_distinct(&[("--csv", &args.csv), ("--stats", p)])?;
    }
    let (scene, _) = load_scene(&args.scene)?;
    let size = parse_size(&args.size)?;
    if !(args.max_fps >= 0.0 && args.max_fps.is_finite()) {
        anyhow::bail!(
            "--max-fps {}: must be a finite number of frames per second, 0 or more",
            args.max_fps
        );
    }
    let camera = args
        .camera
        .as_deref()
        .map(rheotouch::view::camera::CameraAngles::parse)
        .transpose()
        .map_err(|e| anyhow::anyhow!("--camera {e}"))?;
    let colour = super::parse_colour(&args.colour, &rheotouch::Model::from_scene(&scene)?)?;
    let device = match args.device {
        ViewDeviceArg::Mouse => ViewerDevice::Mouse,
        ViewDeviceArg::Scripted => ViewerDevice::Scripted,
        ViewDeviceArg::Openhaptics => ViewerDevice::OpenHaptics(args.libhd.clone()),
        ViewDeviceArg::Forcedimension => {
            ViewerDevice::ForceDimension(args.libdhd.clone(), args.device_id)
        }
        ViewDeviceArg::Haply => ViewerDevice::Haply(args.haply_url.clone()),
    };
    let report = run_viewer(ViewerOptions {
        scene,
        device,
        gpu_physics: args.backend == ViewBackend::Gpu,
        frames_limit: args.frames_limit,
        csv_path: args.csv.clone(),
        size,
        camera,
        colour,
        max_fps: args.max_fps,
    })?;
    outln!(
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
    if report.skipped_s > 0.0 {
        outln!(
            "view: the physics fell behind real time and skipped {:.3} s of device time to keep up",
            report.skipped_s
        );
    }
    if let Some(p) = &args.stats {
        rheotouch::output::atomic::write(p, serde_json::to_string_pretty(&report)?.as_bytes())?;
    }
    Ok(())
}
