//! The interactive viewer (`rheotouch view`): a winit window drawing the object live with
//! the renderer, an egui overlay (force plot, rates, lag, live material and penalty
//! fields, pause, step, reset, CSV), and a haptic session (mouse, scripted or OpenHaptics
//! device) on its own threads: the servo loop and the physics never wait for the display.
//!
//! Controls: left drag moves the tool in the view plane (mouse device), Shift + wheel
//! moves it in depth; right drag orbits, middle drag pans, the wheel zooms; R returns the
//! camera to the side the tools act on, C cycles the colour map, Space pauses or resumes,
//! S steps one output sample while paused, W toggles the wireframe.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Instant;

use glam::DVec3;
use winit::application::ApplicationHandler;
use winit::event::{ElementState, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::{ActiveEventLoop, ControlFlow, EventLoop};
use winit::keyboard::{Key, ModifiersState, NamedKey};
use winit::window::{Window, WindowId};

use super::camera::Camera;
use super::render::{
    DEPTH_FORMAT, Displacements, DrawOptions, Renderer, SceneView, box_size_m, overlay_at,
};
use crate::error::{Error, Result};
use crate::gpu::GpuContext;
use crate::haptics::{
    DeviceSpecs, HapticDevice, HapticSetup, MouseDevice, MouseHandle, OpenHapticsDevice,
    ScriptedDevice, SessionControl, SessionReport, run_session_with,
};
use crate::model::Model;
use crate::stepper::{LiveParams, Stepper};
use crate::{Backend, GpuSource, Scene, Simulation};

mod frame;
mod overlay;
mod session;

use frame::depth_view;
use overlay::Action;

/// The device the viewer drives the tool with.
#[derive(Debug, Clone, PartialEq)]
pub enum ViewerDevice {
    /// The mouse (forces shown, not felt).
    Mouse,
    /// The driven tool's keyframes, replayed.
    Scripted,
    /// A PHANToM / Touch through libHD (the path, or the default search).
    OpenHaptics(Option<PathBuf>),
    /// A Force Dimension device through libdhd (the path, or the default search; the
    /// device number, or the first found).
    ForceDimension(Option<PathBuf>, Option<u8>),
    /// A Haply Inverse3 through the Inverse Service at this address (or the default).
    Haply(Option<String>),
}

/// What `rheotouch view` was asked for.
#[derive(Debug, Clone)]
pub struct ViewerOptions {
    /// The scene.
    pub scene: Scene,
    /// The device.
    pub device: ViewerDevice,
    /// Use the GPU stepper (on the window's device) rather than the CPU one.
    pub gpu_physics: bool,
    /// Close after this many frames (smoke tests, benchmarks).
    pub frames_limit: Option<u64>,
    /// Where the CSV button writes the force record.
    pub csv_path: PathBuf,
    /// Window size, logical pixels.
    pub size: (u32, u32),
    /// The camera's angles (default: looking at the side the driven tool acts on).
    pub camera: Option<super::camera::CameraAngles>,
    /// What colours the object.
    pub colour: super::colour::ColourMap,
    /// Frames per second at most (0: as fast as the window takes them).
    pub max_fps: f64,
}

/// What a viewer session measured.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ViewerReport {
    /// Frames drawn.
    pub frames: u64,
    /// Wall time the window was open, s.
    pub wall_s: f64,
    /// Mean frame rate, Hz.
    pub fps: f64,
    /// Servo ticks per second over the window's time.
    pub servo_hz: f64,
    /// Physics samples per second over the window's time.
    pub physics_hz: f64,
    /// The physics backend.
    pub backend: String,
    /// The adapter drawing the window.
    pub adapter: String,
    /// A fault that ended a session, if any.
    pub fault: Option<String>,
    /// Wall time of the first frame, drawn before the session starts (render pipelines,
    /// egui's and the font atlas built; on lavapipe, shaders compiled), s.
    pub first_frame_s: f64,
    /// Device time the physics skipped to keep up with real time, s (`[haptic] on_lag =
    /// "slow"`; 0 when it kept up).
    pub skipped_s: f64,
    /// Characters the overlay showed without a glyph in the loaded fonts (drawn as empty
    /// boxes), over every frame.
    pub missing_glyphs: Vec<char>,
}

/// Whether a display server is reachable by its usual environment variables.
pub fn display_available() -> bool {
    ["DISPLAY", "WAYLAND_DISPLAY"]
        .iter()
        .any(|v| std::env::var_os(v).is_some_and(|s| !s.is_empty()))
}

/// Opens the window and runs until it is closed (or `frames_limit` frames are drawn).
pub fn run_viewer(opts: ViewerOptions) -> Result<ViewerReport> {
    if !display_available() {
        return Err(Error::NoDisplay(
            "no display (DISPLAY and WAYLAND_DISPLAY are unset): render frames headless \
             instead with `rheotouch run SCENE --frames DIR`"
                .into(),
        ));
    }
    let event_loop = EventLoop::new().map_err(|e| {
        Error::NoDisplay(format!(
            "cannot open the display: {e}; use `rheotouch run SCENE --frames DIR` instead"
        ))
    })?;
    event_loop.set_control_flow(ControlFlow::Poll);
    let ctx = Arc::new(GpuContext::with_display(Some(Box::new(
        event_loop.owned_display_handle(),
    )))?);
    let mut app = App::new(opts, ctx)?;
    event_loop
        .run_app(&mut app)
        .map_err(|e| Error::NoDisplay(format!("the window's event loop failed: {e}")))?;
    app.finish()
}

/// A running or paused haptic session.
enum Session {
    Running {
        thread: JoinHandle<Result<(SessionReport, Box<dyn Stepper>)>>,
        stop: Arc<AtomicBool>,
    },
    Paused(Box<dyn Stepper>),
    /// Between the two (while a thread is being joined).
    Gone,
}

/// The window's surface and everything drawn on it.
struct Gfx {
    window: Arc<Window>,
    surface: wgpu::Surface<'static>,
    config: wgpu::SurfaceConfiguration,
    depth: wgpu::TextureView,
    renderer: Renderer,
    egui_state: egui_winit::State,
    egui_renderer: egui_wgpu::Renderer,
}

struct App {
    opts: ViewerOptions,
    ctx: Arc<GpuContext>,
    model: Model,
    setup: HapticSetup,
    gfx: Option<Gfx>,
    view: Option<SceneView>,
    egui: egui::Context,
    camera: Camera,
    /// The camera `R` returns to: looking at the side the tools act on.
    home: Camera,
    options: DrawOptions,
    arrows: crate::view::colour::ArrowScale,
    /// The panel's width in the last frame, points.
    panel_points: f32,
    session: Session,
    control: Arc<SessionControl>,
    mouse: Option<MouseHandle>,
    live: LiveParams,
    modifiers: ModifiersState,
    buttons: [bool; 3],
    cursor: Option<(f64, f64)>,
    frames: u64,
    missing_glyphs: Vec<char>,
    opened: Instant,
    message: String,
    fault: Option<String>,
    error: Option<Error>,
    uses_upload: bool,
    first_frame_s: f64,
    /// When the next frame is due (paced by `max_fps`).
    next_frame: Instant,
    pacing: Pacing,
}

/// The frame rate the window allows itself now.
struct Pacing {
    /// Frames per second now, Hz.
    fps: f64,
    /// The physics' skipped time when the rate last changed, s.
    skipped_s: f64,
    /// When it last changed.
    since: Instant,
}

/// The lowest frame rate the window drops to for the physics' sake, Hz.
const MIN_FPS: f64 = 5.0;

impl App {
    fn new(opts: ViewerOptions, ctx: Arc<GpuContext>) -> Result<App> {
        let model = Model::from_scene(&opts.scene)?;
        let specs = match &opts.device {
            ViewerDevice::Mouse => MouseDevice::specs_default(),
            // Opened once to learn the system type and its specs.
            ViewerDevice::ForceDimension(..) => {
                let mut d = Self::make_device(&opts.device)?;
                d.open()?;
                let specs = d.specs();
                d.close()?;
                specs
            }
            ViewerDevice::Haply(_) => crate::haptics::haply::inverse3_specs(),
            _ => DeviceSpecs::phantom_touch(),
        };
        let setup = HapticSetup::new(&opts.scene, &specs)?;
        let live = LiveParams::of(&model, setup.tool);
        let mouse = (opts.device == ViewerDevice::Mouse).then(|| {
            let start = match model.tool_slots[setup.tool] {
                crate::model::ToolSlot::Plate(i) => model.plates[i].track.at(0.0),
                crate::model::ToolSlot::Contact(i) => model.contact_tools[i].track.at(0.0),
            };
            MouseDevice::new(setup.map, DVec3::from_array(start)).1
        });
        let contact = crate::view::framing::default_camera(&model, Some(setup.tool));
        let home = opts.camera.map_or(contact, |a| a.apply(contact));
        let options = DrawOptions {
            colour: opts.colour,
            ..DrawOptions::default()
        };
        let extent = box_size_m(&model).into_iter().fold(0.0, f64::max);
        let mut app = App {
            camera: home,
            home,
            arrows: crate::view::colour::ArrowScale::new(extent),
            panel_points: 0.0,
            egui: egui::Context::default(),
            options,
            session: Session::Gone,
            control: Arc::new(SessionControl::default()),
            live,
            mouse,
            modifiers: ModifiersState::empty(),
            buttons: [false; 3],
            cursor: None,
            frames: 0,
            missing_glyphs: Vec::new(),
            opened: Instant::now(),
            message: String::new(),
            fault: None,
            error: None,
            uses_upload: !opts.gpu_physics,
            first_frame_s: 0.0,
            next_frame: Instant::now(),
            pacing: Pacing {
                fps: opts.max_fps,
                skipped_s: 0.0,
                since: Instant::now(),
            },
            gfx: None,
            view: None,
            setup,
            model,
            ctx,
            opts,
        };
        let stepper = app.new_stepper()?;
        app.session = Session::Paused(stepper);
        Ok(app)
    }

    fn finish(mut self) -> Result<ViewerReport> {
        self.pause();
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        let wall = self.opened.elapsed().as_secs_f64().max(1e-9);
        let backend = match &self.session {
            Session::Paused(s) => s.backend_name(),
            _ => String::new(),
        };
        Ok(ViewerReport {
            frames: self.frames,
            wall_s: wall,
            fps: self.frames as f64 / wall,
            servo_hz: self.control.ticks.load(Ordering::Relaxed) as f64 / wall,
            physics_hz: self.control.samples.load(Ordering::Relaxed) as f64 / wall,
            backend,
            adapter: self.ctx.describe(),
            fault: self.fault.take(),
            first_frame_s: self.first_frame_s,
            skipped_s: self.control.skipped_s(),
            missing_glyphs: self.missing_glyphs.clone(),
        })
    }

    fn create_gfx(&mut self, el: &ActiveEventLoop) -> Result<()> {
        let attrs = Window::default_attributes()
            .with_title("rheotouch")
            .with_inner_size(winit::dpi::LogicalSize::new(
                self.opts.size.0,
                self.opts.size.1,
            ));
        let window = Arc::new(
            el.create_window(attrs)
                .map_err(|e| Error::NoDisplay(format!("cannot open a window: {e}")))?,
        );
        let surface = self
            .ctx
            .instance
            .create_surface(window.clone())
            .map_err(|e| Error::Gpu(format!("cannot draw into the window: {e}")))?;
        let size = window.inner_size();
        let mut config = surface
            .get_default_config(&self.ctx.adapter, size.width.max(1), size.height.max(1))
            .ok_or_else(|| {
                Error::Gpu(format!(
                    "the adapter {} cannot present to this window",
                    self.ctx.info.name
                ))
            })?;
        let caps = surface.get_capabilities(&self.ctx.adapter);
        if let Some(f) = caps.formats.iter().find(|f| f.is_srgb()) {
            config.format = *f;
        }
        surface.configure(&self.ctx.device, &config);
        let renderer = Renderer::new(&self.ctx.device, config.format);
        let egui_state = egui_winit::State::new(
            self.egui.clone(),
            egui::ViewportId::ROOT,
            &window,
            Some(window.scale_factor() as f32),
            None,
            Some(self.ctx.limits.max_texture_dimension_2d as usize),
        );
        let egui_renderer =
            egui_wgpu::Renderer::new(&self.ctx.device, config.format, Default::default());
        let depth = depth_view(&self.ctx.device, config.width, config.height);
        self.gfx = Some(Gfx {
            window,
            surface,
            config,
            depth,
            renderer,
            egui_state,
            egui_renderer,
        });
        let Session::Paused(st) = std::mem::replace(&mut self.session, Session::Gone) else {
            return Ok(());
        };
        let r = self.rebuild_view(st.as_ref());
        self.session = Session::Paused(st);
        r?;
        self.ctx.take_error()?;
        // One frame before the session starts: the render pipelines, egui's and the font
        // atlas are built (on lavapipe, its shaders compiled) now, not on the cores the
        // first 100 ms of physics need.
        let t0 = Instant::now();
        self.redraw()?;
        self.first_frame_s = t0.elapsed().as_secs_f64();
        self.frames = 0;
        self.opened = Instant::now();
        self.resume();
        Ok(())
    }

    fn resize(&mut self, w: u32, h: u32) {
        if let Some(g) = &mut self.gfx
            && w > 0
            && h > 0
        {
            g.config.width = w;
            g.config.height = h;
            g.surface.configure(&self.ctx.device, &g.config);
            g.depth = depth_view(&self.ctx.device, w, h);
        }
    }

    fn redraw(&mut self) -> Result<()> {
        self.collect_session(false);
        // Displacements for the CPU path.
        if self.uses_upload {
            let disp = match &mut self.session {
                Session::Paused(st) => Some(st.displacements_m()?),
                _ => self
                    .control
                    .displacements
                    .lock()
                    .ok()
                    .map(|d| d.1.clone())
                    .filter(|d| !d.is_empty()),
            };
            if let (Some(d), Some(v)) = (disp, self.view.as_mut()) {
                v.upload_displacements(&self.ctx.queue, &d)?;
            }
        }
        let latest = self.control.latest.lock().ok().and_then(|l| l.clone());
        let t = latest.as_ref().map_or(0.0, |s| s.time_s);
        let mut positions = vec![None; self.model.tool_count()];
        positions[self.setup.tool] = self.control.tool_position.lock().ok().and_then(|p| *p);
        if let Some(s) = &latest {
            for f in &s.tool_force_n {
                self.arrows.note(DVec3::from_array(*f).length());
            }
        }
        let overlay = overlay_at(
            &self.model,
            t,
            latest.as_ref(),
            &positions,
            self.arrows.m_per_n(),
        );

        let mut actions = Vec::new();
        let Some(mut gfx) = self.gfx.take() else {
            return Ok(());
        };
        let raw = gfx.egui_state.take_egui_input(&gfx.window);
        let egui_ctx = self.egui.clone();
        let [vw, vh] = self.view_px(&gfx);
        let map = self.options.colour;
        let range = self.view.as_ref().map_or([0.0, 1.0], |v| v.range(map));
        let arrows = if self.options.tools {
            &overlay.arrows[..]
        } else {
            &[]
        };
        let mut notes = crate::view::colour::annotations(
            map,
            range,
            arrows,
            &self.arrows,
            &self.camera,
            [vw, vh],
        );
        // Labels in points, as egui lays out.
        let ppp = gfx.window.scale_factor() as f32;
        for l in &mut notes.labels {
            l.0 = [l.0[0] / ppp, l.0[1] / ppp];
        }
        let out = egui_ctx.run_ui(raw, |ui| {
            self.ui(ui, &mut actions, &notes);
            notes.paint(ui, false);
        });
        for c in crate::view::panel::missing_glyphs(&egui_ctx, &out.shapes) {
            if !self.missing_glyphs.contains(&c) {
                self.missing_glyphs.push(c);
            }
        }
        gfx.egui_state
            .handle_platform_output(&gfx.window, out.platform_output.clone());
        let result = self.present(&mut gfx, &overlay, out);
        self.gfx = Some(gfx);
        for a in actions {
            self.act(a);
        }
        self.frames += 1;
        result
    }

    /// The 3D view's size in pixels: the window less the panel.
    fn view_px(&self, gfx: &Gfx) -> [u32; 2] {
        let ppp = gfx.window.scale_factor() as f32;
        let panel = (self.panel_points * ppp).round() as u32;
        let w = gfx.config.width;
        [if w > 2 * panel { w - panel } else { w }, gfx.config.height]
    }

    fn on_pointer(&mut self, x: f64, y: f64) {
        let Some((px, py)) = self.cursor.replace((x, y)) else {
            return;
        };
        let (dx, dy) = (x - px, y - py);
        let (w, h) = self.gfx.as_ref().map_or((1.0, 1.0), |g| {
            (g.config.width as f64, g.config.height as f64)
        });
        if self.buttons[0]
            && let Some(m) = &self.mouse
        {
            let (right, up) = self.camera.right_up();
            let m_per_px = 2.0 * self.camera.distance_m * (0.5 * self.camera.fov_y).tan() / h;
            m.move_scene((dx * right - dy * up) * m_per_px);
        }
        if self.buttons[1] {
            self.camera.orbit(dx, dy, w);
        }
        if self.buttons[2] {
            self.camera.pan(dx, dy, h);
        }
    }
}

impl ApplicationHandler for App {
    fn resumed(&mut self, el: &ActiveEventLoop) {
        if self.gfx.is_none()
            && let Err(e) = self.create_gfx(el)
        {
            self.error = Some(e);
            el.exit();
        }
    }

    fn window_event(&mut self, el: &ActiveEventLoop, _id: WindowId, event: WindowEvent) {
        let consumed = match &mut self.gfx {
            Some(g) => g.egui_state.on_window_event(&g.window, &event).consumed,
            None => false,
        };
        match event {
            WindowEvent::CloseRequested => el.exit(),
            WindowEvent::Resized(s) => self.resize(s.width, s.height),
            WindowEvent::RedrawRequested => {
                if let Err(e) = self.redraw() {
                    self.error = Some(e);
                    el.exit();
                }
                if self.opts.frames_limit.is_some_and(|n| self.frames >= n) {
                    el.exit();
                }
            }
            WindowEvent::ModifiersChanged(m) => self.modifiers = m.state(),
            WindowEvent::CursorMoved { position, .. } => self.on_pointer(position.x, position.y),
            WindowEvent::CursorLeft { .. } => self.cursor = None,
            WindowEvent::MouseInput { state, button, .. } => {
                let down = state == ElementState::Pressed && !consumed;
                let i = match button {
                    MouseButton::Left => 0,
                    MouseButton::Right => 1,
                    MouseButton::Middle => 2,
                    _ => return,
                };
                self.buttons[i] = down;
            }
            WindowEvent::MouseWheel { delta, .. } if !consumed => {
                let steps = match delta {
                    MouseScrollDelta::LineDelta(_, y) => y as f64,
                    MouseScrollDelta::PixelDelta(p) => p.y / 40.0,
                };
                if self.modifiers.shift_key() {
                    if let Some(m) = &self.mouse {
                        let size = DVec3::from_array(box_size_m(&self.model)).max_element();
                        m.move_scene(-self.camera.back() * steps * 0.01 * size);
                    }
                } else {
                    self.camera.zoom(steps);
                }
            }
            WindowEvent::KeyboardInput { event, .. }
                if !consumed && event.state == ElementState::Pressed =>
            {
                match event.logical_key.as_ref() {
                    Key::Named(NamedKey::Space) => self.act(Action::TogglePause),
                    Key::Character(c) if c.eq_ignore_ascii_case("r") => {
                        self.camera = self.home;
                    }
                    Key::Character(c) if c.eq_ignore_ascii_case("c") => {
                        self.options.colour = self.options.colour.next(&self.model);
                    }
                    Key::Character(c) if c.eq_ignore_ascii_case("s") => self.act(Action::Step),
                    Key::Character(c) if c.eq_ignore_ascii_case("w") => {
                        self.options.wireframe = !self.options.wireframe;
                    }
                    // Turn the mouse's stylus (and its tool) about the view axis, 5
                    // degrees a press.
                    Key::Character(c) if c == "[" || c == "]" => {
                        if let Some(m) = &self.mouse {
                            let sign = if c == "[" { 1.0 } else { -1.0 };
                            m.turn_scene(self.camera.back(), sign * 5f64.to_radians());
                        }
                    }
                    _ => {}
                }
            }
            _ => {}
        }
    }

    fn about_to_wait(&mut self, el: &ActiveEventLoop) {
        let Some(g) = &self.gfx else { return };
        if self.opts.max_fps <= 0.0 {
            el.set_control_flow(ControlFlow::Poll);
            g.window.request_redraw();
            return;
        }
        // Paced: a frame every 1 / fps s; between them the thread sleeps, and the cores
        // (a software rasteriser's too) are the physics'. The physics comes first: when it
        // had to skip time the rate drops by 30 % (to 5 Hz at least), and after 2 s
        // without a skip it rises by 25 % (to max_fps at most).
        let now = Instant::now();
        let skipped = self.control.skipped_s();
        if skipped > self.pacing.skipped_s {
            self.pacing.skipped_s = skipped;
            self.pacing.fps = (0.7 * self.pacing.fps).max(MIN_FPS.min(self.opts.max_fps));
            self.pacing.since = now;
        } else if now.duration_since(self.pacing.since).as_secs_f64() > 2.0 {
            self.pacing.fps = (1.25 * self.pacing.fps).min(self.opts.max_fps);
            self.pacing.since = now;
        }
        let period = std::time::Duration::from_secs_f64(1.0 / self.pacing.fps.max(1e-3));
        if now >= self.next_frame {
            g.window.request_redraw();
            self.next_frame = (self.next_frame + period).max(now);
        }
        el.set_control_flow(ControlFlow::WaitUntil(self.next_frame));
    }
}
