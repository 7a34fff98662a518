//! The viewer's egui overlay: the panel (title, rates, force plot, live parameters,
//! buttons, help) and the actions its buttons ask for.

use super::*;

impl App {
    /// The overlay panel.
    pub(super) fn ui(
        &mut self,
        ui: &mut egui::Ui,
        actions: &mut Vec<Action>,
        notes: &crate::view::colour::Annotations,
    ) {
        let wall = self.opened.elapsed().as_secs_f64().max(1e-9);
        let shown = egui::Panel::right("rheotouch panel").default_size(300.0).show(ui, |ui| {
            ui.heading("rheotouch");
            let running = matches!(self.session, Session::Running { .. });
            let latest = self.control.latest.lock().ok().and_then(|l| l.clone());
            let t = latest.as_ref().map_or(0.0, |s| s.time_s);
            ui.label(format!("t = {t:.3} s   {}", if running { "running" } else { "paused" }));
            // Force against time: the driven tool's force magnitude, last 5 s.
            let rec = self
                .control
                .record
                .lock()
                .map(|r| {
                    let from =
                        r.partition_point(|x| x.0 < t - crate::view::panel::PLOT_WINDOW_S);
                    r[from..]
                        .iter()
                        .map(|(t, f)| {
                            let v = f.get(self.setup.tool).copied().unwrap_or([0.0; 3]);
                            (*t, DVec3::from_array(v).length())
                        })
                        .collect::<Vec<_>>()
                })
                .unwrap_or_default();
            ui.label(format!(
                "{} force |F| = {:.3} N",
                self.model.tool_names()[self.setup.tool],
                rec.last().map_or(0.0, |x| x.1)
            ));
            crate::view::panel::force_plot(ui, &rec, t, crate::view::panel::PLOT_WINDOW_S);
            ui.separator();
            let ticks = self.control.ticks.load(Ordering::Relaxed) as f64;
            let samples = self.control.samples.load(Ordering::Relaxed) as f64;
            ui.label(format!(
                "servo {:.0} Hz, physics {:.0} samples/s (means), lag {:.4} s",
                ticks / wall,
                samples / wall,
                self.control.lag_s()
            ));
            let capped = if self.opts.max_fps > 0.0 && self.pacing.fps < self.opts.max_fps {
                format!(" (at most {:.1} Hz while the physics catches up)", self.pacing.fps)
            } else {
                String::new()
            };
            ui.label(format!("frame rate {:.1} Hz{capped}", self.frames as f64 / wall));
            let skipped = self.control.skipped_s();
            if skipped > 0.0 {
                ui.colored_label(
                    egui::Color32::from_rgb(230, 150, 40),
                    format!(
                        "physics behind real time: {skipped:.2} s skipped ({:.0} % of real time)",
                        100.0 * (1.0 - skipped / wall).max(0.0)
                    ),
                );
            }
            ui.separator();
            ui.label("material and penalty (live)");
            let mut changed = false;
            let mut field = |ui: &mut egui::Ui, label: &str, v: &mut f64, unit: &str| {
                ui.horizontal(|ui| {
                    ui.label(label);
                    let speed = (*v * 0.01).max(1e-6);
                    changed |= ui
                        .add(
                            egui::DragValue::new(v)
                                .speed(speed)
                                .range(0.0..=f64::MAX),
                        )
                        .changed();
                    ui.label(unit);
                });
            };
            field(ui, "k", &mut self.live.link.k, "N/m");
            field(ui, "c1", &mut self.live.link.c1, "N*s/m");
            field(ui, "c2", &mut self.live.link.c2, "N*s/m");
            let lambda_unit = self.model.lambda_unit(self.live.tool);
            field(ui, "lambda", &mut self.live.lambda, lambda_unit);
            field(ui, "mu", &mut self.live.mu, "N*s/m");
            if changed {
                actions.push(Action::Params);
            }
            ui.separator();
            ui.horizontal(|ui| {
                if ui.button(if running { "Pause" } else { "Resume" }).clicked() {
                    actions.push(Action::TogglePause);
                }
                if ui.add_enabled(!running, egui::Button::new("Step")).clicked() {
                    actions.push(Action::Step);
                }
                if ui.button("Reset").clicked() {
                    actions.push(Action::Reset);
                }
            });
            ui.horizontal(|ui| {
                ui.label("colour");
                egui::ComboBox::from_id_salt("colour map")
                    .selected_text(self.options.colour.name())
                    .show_ui(ui, |ui| {
                        for m in crate::view::colour::ColourMap::ALL {
                            if m.available(&self.model) {
                                ui.selectable_value(&mut self.options.colour, m, m.name());
                            }
                        }
                    });
            });
            notes.legend(ui);
            ui.horizontal(|ui| {
                ui.checkbox(&mut self.options.wireframe, "wireframe");
                ui.checkbox(&mut self.options.highlight, "contact");
                ui.checkbox(&mut self.options.tools, "tools");
            });
            if ui.button("Write force record (CSV)").clicked() {
                actions.push(Action::Csv);
            }
            if let Some(e) = self.control.params_error.lock().ok().and_then(|mut e| e.take()) {
                self.message = format!("parameters refused: {e}");
            }
            ui.label(&self.message);
            ui.separator();
            ui.small("left drag: move tool | shift+wheel: tool depth | right drag: orbit | middle drag: pan | wheel: zoom | R: view the contact | C: colour map | space: pause | S: step | W: wireframe");
        });
        self.panel_points = shown.response.rect.width();
    }

    pub(super) fn act(&mut self, a: Action) {
        match a {
            Action::TogglePause => {
                if matches!(self.session, Session::Running { .. }) {
                    self.pause();
                } else {
                    self.resume();
                }
            }
            Action::Step => self.step_once(),
            Action::Reset => self.reset(),
            Action::Csv => self.write_csv(),
            Action::Params => {
                if let Session::Paused(st) = &mut self.session {
                    if let Err(e) = st.set_live_parameters(&self.live) {
                        self.message = format!("parameters refused: {e}");
                    }
                } else if let Ok(mut p) = self.control.params.lock() {
                    *p = Some(self.live);
                }
                let _ = self.live.apply(&mut self.model);
            }
        }
    }
}

/// What the overlay's buttons ask the app to do.
pub(super) enum Action {
    TogglePause,
    Step,
    Reset,
    Csv,
    Params,
}
