//! The viewer's haptic sessions: the stepper and the device each one gets, resuming,
//! pausing (joining the session's thread), stepping while paused, resetting and writing
//! the force record.

use super::*;

impl App {
    pub(super) fn new_stepper(&self) -> Result<Box<dyn Stepper>> {
        let backend = if self.opts.gpu_physics {
            Backend::Gpu
        } else {
            Backend::Cpu
        };
        let sim = Simulation::open_with(
            &self.opts.scene,
            backend,
            GpuSource::Context(self.ctx.clone()),
        )?;
        Ok(sim.into_stepper())
    }

    pub(super) fn device(&self, t_s: f64) -> Result<Box<dyn HapticDevice>> {
        Ok(match &self.opts.device {
            ViewerDevice::Mouse => Box::new(MouseDevice::from_handle(
                self.mouse.as_ref().expect("mouse handle"),
            )),
            ViewerDevice::Scripted => Box::new(
                ScriptedDevice::replaying_tool(
                    &self.opts.scene,
                    &self.setup,
                    DeviceSpecs::phantom_touch(),
                )
                .starting_at(t_s),
            ),
            other => Self::make_device(other)?,
        })
    }

    /// A hardware device of the given choice (the mouse and the scripted device are made
    /// with the session's state in `device`).
    pub(super) fn make_device(choice: &ViewerDevice) -> Result<Box<dyn HapticDevice>> {
        let path = |p: &Option<PathBuf>| p.as_ref().map(|p| p.display().to_string());
        Ok(match choice {
            ViewerDevice::OpenHaptics(p) => Box::new(OpenHapticsDevice::new(path(p))),
            ViewerDevice::ForceDimension(p, id) => {
                Box::new(crate::haptics::ForceDimensionDevice::new(path(p), *id)?)
            }
            ViewerDevice::Haply(url) => Box::new(crate::haptics::HaplyDevice::new(url.clone())),
            ViewerDevice::Mouse | ViewerDevice::Scripted => {
                return Err(Error::Device("not a hardware device".into()));
            }
        })
    }

    /// (Re)builds the scene view for `stepper` (after a reset the GPU stepper's buffer is
    /// a new one).
    pub(super) fn rebuild_view(&mut self, stepper: &dyn Stepper) -> Result<()> {
        let Some(gfx) = &self.gfx else { return Ok(()) };
        let gpu = stepper.gpu().map(|g| g.displacement_buffer());
        let disp = match gpu {
            Some((_, buf)) => Displacements::Simulation(buf),
            None => Displacements::Upload,
        };
        self.view = Some(SceneView::new(
            &gfx.renderer,
            &self.ctx.device,
            &self.model,
            disp,
        )?);
        self.control
            .want_displacements
            .store(self.uses_upload, Ordering::Relaxed);
        Ok(())
    }

    pub(super) fn resume(&mut self) {
        let Session::Paused(stepper) = std::mem::replace(&mut self.session, Session::Gone) else {
            return;
        };
        let device = match self.device(stepper.time_s()) {
            Ok(d) => d,
            Err(e) => {
                self.message = format!("cannot open the device: {e}");
                self.session = Session::Paused(stepper);
                return;
            }
        };
        let stop = Arc::new(AtomicBool::new(false));
        let (setup, control, s2) = (self.setup.clone(), self.control.clone(), stop.clone());
        let spawned = std::thread::Builder::new()
            .name("rheotouch session".into())
            .spawn(move || {
                run_session_with(stepper, device, &setup, None, s2, false, Some(control))
            });
        match spawned {
            Ok(thread) => {
                self.session = Session::Running { thread, stop };
                self.message = "running".into();
            }
            Err(e) => {
                self.error = Some(Error::Device(format!("cannot start the session: {e}")));
            }
        }
    }

    pub(super) fn pause(&mut self) {
        if let Session::Running { stop, .. } = &self.session {
            stop.store(true, Ordering::Relaxed);
        }
        self.collect_session(true);
    }

    /// Joins a session that ended (or, with `wait`, one told to stop).
    pub(super) fn collect_session(&mut self, wait: bool) {
        let done = matches!(&self.session, Session::Running { thread, .. } if wait || thread.is_finished());
        if !done {
            return;
        }
        let Session::Running { thread, .. } = std::mem::replace(&mut self.session, Session::Gone)
        else {
            return;
        };
        match thread.join() {
            Ok(Ok((report, stepper))) => {
                if let Some(f) = report.stats.fault {
                    self.message = format!("stopped: {f}");
                    self.fault = Some(f);
                } else {
                    self.message = "paused".into();
                }
                self.session = Session::Paused(stepper);
            }
            Ok(Err(e)) => self.error = Some(e),
            Err(_) => self.error = Some(Error::Device("the session thread panicked".into())),
        }
    }

    pub(super) fn step_once(&mut self) {
        let Session::Paused(st) = &mut self.session else {
            return;
        };
        let steps = self.model.steps_per_sample;
        let r = st
            .advance_sampled(steps)
            .and_then(|_| st.finish())
            .and_then(|_| st.poll_samples());
        match r {
            Ok(samples) => {
                for s in samples {
                    if let Ok(mut rec) = self.control.record.lock() {
                        rec.push((s.time_s, s.tool_force_n.clone()));
                    }
                    if let Ok(mut l) = self.control.latest.lock() {
                        *l = Some(s);
                    }
                }
                self.message = format!("stepped to t = {:.3} s", st.time_s());
            }
            Err(e) => self.message = format!("step failed: {e}"),
        }
    }

    pub(super) fn reset(&mut self) {
        let was_running = matches!(self.session, Session::Running { .. });
        self.pause();
        match self.new_stepper() {
            Ok(mut st) => {
                let _ = st.set_live_parameters(&self.live);
                if let Err(e) = self.rebuild_view(st.as_ref()) {
                    self.error = Some(e);
                    return;
                }
                self.session = Session::Paused(st);
                if let Ok(mut r) = self.control.record.lock() {
                    r.clear();
                }
                if let Ok(mut l) = self.control.latest.lock() {
                    *l = None;
                }
                self.fault = None;
                self.message = "reset".into();
                if was_running {
                    self.resume();
                }
            }
            Err(e) => self.error = Some(e),
        }
    }

    pub(super) fn write_csv(&mut self) {
        let rec = self
            .control
            .record
            .lock()
            .map(|r| r.clone())
            .unwrap_or_default();
        let names = self.model.tool_names();
        let mut text = String::from("t");
        for n in &names {
            text.push_str(&format!(",{n}_fx,{n}_fy,{n}_fz"));
        }
        text.push('\n');
        for (t, f) in &rec {
            text.push_str(&format!("{t:e}"));
            for v in f {
                text.push_str(&format!(",{:e},{:e},{:e}", v[0], v[1], v[2]));
            }
            text.push('\n');
        }
        self.message = match crate::output::atomic::write(&self.opts.csv_path, text.as_bytes()) {
            Ok(()) => format!(
                "wrote {} rows to {}",
                rec.len(),
                self.opts.csv_path.display()
            ),
            Err(e) => format!("cannot write {}: {e}", self.opts.csv_path.display()),
        };
    }
}
