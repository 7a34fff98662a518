//! Seeing the object: the renderer ([`render`]), the orbit camera ([`camera`]), headless
//! PNG frames ([`FrameWriter`], `rheotouch run --frames`) and the interactive viewer
//! ([`window::run_viewer`], `rheotouch view`).

pub mod camera;
pub mod colour;
pub mod framing;
pub mod offscreen;
pub mod panel;
pub mod render;
pub mod scene_view;
pub mod solids;
pub mod window;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::gpu::GpuContext;
use crate::model::Model;
use crate::run::RunObserver;
use crate::stepper::{Sample, Stepper};
use camera::Camera;
use colour::ArrowScale;
use offscreen::Offscreen;
use render::{Displacements, DrawOptions, Renderer, SceneView, overlay_at};

/// Width of the panel drawn into frames and the window (`--overlay`), pixels.
pub const PANEL_PX: u32 = 300;

/// Renders frames of a run offscreen and writes them as numbered PNG files.
pub struct FrameWriter {
    ctx: Arc<GpuContext>,
    renderer: Renderer,
    view: SceneView,
    offscreen: Offscreen,
    /// The camera (framing the object by default).
    pub camera: Camera,
    /// Drawing options.
    pub options: DrawOptions,
    dir: PathBuf,
    /// Files written so far.
    pub written: u32,
    uploads: bool,
    overlay: Option<FrameOverlay>,
    /// Draws the legend and the arrows' labels (and the panel, with an overlay).
    painter: panel::OverlayPainter,
    /// The force arrows' scale.
    pub arrows: ArrowScale,
    missing: Vec<char>,
}

/// The panel drawn into headless frames (`run --frames --overlay`).
struct FrameOverlay {
    panel: panel::RunPanel,
    /// The scene tool whose force is plotted.
    tool: usize,
}

impl std::fmt::Debug for FrameWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "FrameWriter({}, {} frames)",
            self.dir.display(),
            self.written
        )
    }
}

impl FrameWriter {
    /// Frames of `stepper`'s lattice, `width` x `height` pixels, into `dir` (created if
    /// missing). With the GPU backend the renderer reads the simulation's displacement
    /// buffer on its device; otherwise it renders on an adapter of its own (lavapipe
    /// will do) and uploads positions per frame.
    pub fn new(stepper: &dyn Stepper, dir: &Path, width: u32, height: u32) -> Result<FrameWriter> {
        let model = stepper.model();
        let gpu = stepper.gpu().map(|g| g.displacement_buffer());
        let (ctx, disp) = match gpu {
            Some((ctx, buf)) => (ctx, Displacements::Simulation(buf)),
            None => (
                Arc::new(GpuContext::new().map_err(|e| {
                    Error::NoAdapter(format!(
                        "rendering frames needs a GPU adapter, even for the CPU backend \
                         (Mesa's lavapipe will do: apt-get install mesa-vulkan-drivers): {e}"
                    ))
                })?),
                Displacements::Upload,
            ),
        };
        let uploads = matches!(disp, Displacements::Upload);
        std::fs::create_dir_all(dir).map_err(|e| Error::Output {
            path: dir.display().to_string(),
            message: format!("cannot create the frames folder: {e}"),
        })?;
        let renderer = Renderer::new(&ctx.device, render::OFFSCREEN_FORMAT);
        let view = SceneView::new(&renderer, &ctx.device, model, disp)?;
        let offscreen = Offscreen::new(&ctx.device, width, height)?;
        ctx.take_error()?;
        let extent = render::box_size_m(model).into_iter().fold(0.0, f64::max);
        Ok(FrameWriter {
            camera: framing::default_camera(model, None),
            options: DrawOptions::default(),
            painter: panel::OverlayPainter::new(&ctx.device, render::OFFSCREEN_FORMAT),
            arrows: ArrowScale::new(extent),
            ctx,
            renderer,
            view,
            offscreen,
            dir: dir.to_path_buf(),
            written: 0,
            uploads,
            overlay: None,
            missing: Vec::new(),
        })
    }

    /// Draws the panel of [`panel::run_panel`] into every frame from now on: the scene's
    /// name, time, backend, the first tool's force and its plot, the material and that
    /// tool's penalty; feed it every sample with [`FrameWriter::note_sample`].
    pub fn enable_overlay(&mut self, scene_name: &str, stepper: &dyn Stepper) {
        let model = stepper.model();
        let tool = 0;
        let names = model.tool_names();
        let mut params = Vec::new();
        let link = model.params;
        params.push(("k".to_string(), link.k, "N/m".to_string()));
        params.push(("c1".to_string(), link.c1, "N*s/m".to_string()));
        params.push(("c2".to_string(), link.c2, "N*s/m".to_string()));
        if !names.is_empty() {
            let live = crate::stepper::LiveParams::of(model, tool);
            params.push((
                format!("{} lambda", names[tool]),
                live.lambda,
                model.lambda_unit(tool).to_string(),
            ));
            params.push((format!("{} mu", names[tool]), live.mu, "N*s/m".to_string()));
        }
        self.overlay = Some(FrameOverlay {
            panel: panel::RunPanel {
                scene: scene_name.to_string(),
                time_s: 0.0,
                backend: stepper.backend_name(),
                tool: names.get(tool).map_or("-".to_string(), |n| n.to_string()),
                record: Vec::new(),
                params,
                annotations: Default::default(),
            },
            tool,
        });
    }

    /// Adds a sample's force on the plotted tool to the overlay's record (no overlay: no
    /// effect). Only the plot's window is kept.
    pub fn note_sample(&mut self, s: &Sample) {
        for f in &s.tool_force_n {
            self.arrows
                .note((f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt());
        }
        if let Some(o) = &mut self.overlay {
            let f = s.tool_force_n.get(o.tool).copied().unwrap_or([0.0; 3]);
            let r = &mut o.panel.record;
            r.push((s.time_s, (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt()));
            let from = r.partition_point(|x| x.0 < s.time_s - panel::PLOT_WINDOW_S);
            if from > 4096 {
                r.drain(..from);
            }
        }
    }

    /// Characters the overlay drew without a glyph in the last frame (empty boxes).
    pub fn missing_glyphs(&self) -> &[char] {
        &self.missing
    }

    /// Renders the stepper's current state (with the tool forces of `sample`, if any)
    /// and returns the RGBA rows.
    pub fn render(
        &mut self,
        stepper: &mut dyn Stepper,
        sample: Option<&Sample>,
    ) -> Result<Vec<u8>> {
        if self.uploads {
            let disp = stepper.displacements_m()?;
            self.view.upload_displacements(&self.ctx.queue, &disp)?;
        }
        if let Some(s) = sample {
            for f in &s.tool_force_n {
                self.arrows
                    .note((f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt());
            }
        }
        let model: &Model = stepper.model();
        let overlay = overlay_at(model, stepper.time_s(), sample, &[], self.arrows.m_per_n());
        let [w, h] = [self.offscreen.width, self.offscreen.height];
        let view_w = self.view_width();
        self.view.viewport = Some([0.0, 0.0, view_w as f32, h as f32]);
        self.view.update(
            &self.ctx.device,
            &self.ctx.queue,
            &self.camera,
            view_w as f64 / h as f64,
            &overlay,
            self.options,
        );
        let map = self.options.colour;
        let notes = colour::annotations(
            map,
            self.view.range(map),
            if self.options.tools {
                &overlay.arrows
            } else {
                &[]
            },
            &self.arrows,
            &self.camera,
            [view_w, h],
        );
        let (device, queue) = (&self.ctx.device, &self.ctx.queue);
        let time_s = stepper.time_s();
        let mut missing = Vec::new();
        let missing_ref = &mut missing;
        let painter = &mut self.painter;
        let mut frame_panel = self.overlay.as_mut().map(|o| {
            o.panel.time_s = time_s;
            o.panel.annotations = notes.clone();
            &o.panel
        });
        let mut paint = move |enc: &mut wgpu::CommandEncoder, view: &wgpu::TextureView| {
            let (extra, m) =
                painter.paint(device, queue, enc, view, [w, h], |ui| {
                    match frame_panel.as_mut() {
                        Some(p) => {
                            panel::run_panel(ui, p);
                            p.annotations.paint(ui, false);
                        }
                        None => notes.paint(ui, true),
                    }
                });
            *missing_ref = m;
            extra
        };
        let rgba = self.offscreen.render(
            device,
            queue,
            &self.renderer,
            &self.view,
            self.options,
            Some(&mut paint as offscreen::OverlayPass<'_>),
        )?;
        self.missing = missing;
        self.ctx.take_error()?;
        Ok(rgba)
    }

    /// Width of the 3D view, pixels: the frame less the panel where one is drawn.
    pub fn view_width(&self) -> u32 {
        let w = self.offscreen.width;
        if self.overlay.is_some() && w > 2 * PANEL_PX {
            w - PANEL_PX
        } else {
            w
        }
    }

    /// Renders and writes the next numbered frame (`frame_00000.png`, ...); returns its
    /// path.
    pub fn write(&mut self, stepper: &mut dyn Stepper, sample: Option<&Sample>) -> Result<PathBuf> {
        let rgba = self.render(stepper, sample)?;
        let path = self.dir.join(format!("frame_{:05}.png", self.written));
        offscreen::write_png(&path, self.offscreen.width, self.offscreen.height, &rgba)?;
        self.written += 1;
        Ok(path)
    }

    /// Frame size, pixels.
    pub fn size(&self) -> (u32, u32) {
        (self.offscreen.width, self.offscreen.height)
    }
}

/// A [`FrameWriter`] watching a run: a frame every `1 / rate_hz` of simulated time, each
/// with the latest sample's forces (a [`RunObserver`]).
pub struct Frames {
    /// The writer (its `written` counts the frames).
    pub writer: FrameWriter,
    every_s: f64,
    next_s: f64,
    last: Option<Sample>,
}

impl Frames {
    /// Frames from `writer` at `rate_hz` frames per simulated second.
    pub fn new(writer: FrameWriter, rate_hz: f64) -> Frames {
        Frames {
            writer,
            every_s: 1.0 / rate_hz,
            next_s: 0.0,
            last: None,
        }
    }
}

impl RunObserver for Frames {
    fn state_every_s(&self) -> Option<f64> {
        Some(self.every_s)
    }

    fn state(&mut self, t_s: f64, stepper: &mut dyn Stepper) -> Result<()> {
        if t_s + 1e-9 < self.next_s {
            return Ok(());
        }
        self.writer.write(stepper, self.last.as_ref())?;
        while self.next_s <= t_s + 1e-9 {
            self.next_s += self.every_s;
        }
        Ok(())
    }

    fn sample(&mut self, sample: &Sample, _row: &[f64]) -> Result<()> {
        self.last = Some(sample.clone());
        self.writer.note_sample(sample);
        Ok(())
    }
}
