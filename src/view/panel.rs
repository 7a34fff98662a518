//! What the overlay's text and plot have in common between the window and the headless
//! frames: the force plot with its axes (N against s), the read-only panel of a recorded
//! run (`rheotouch run --frames --overlay`), the egui painter that draws a panel into an
//! offscreen frame, and the check that every character a panel shows has a glyph in the
//! loaded fonts (egui's default fonts, compiled in: `egui/default_fonts`, so no font need
//! be installed on the system).

use egui::epaint;
use egui::{Color32, FontId, Pos2, Stroke, pos2, vec2};

/// A number to four significant digits, without an exponent from 0.01 to 99 999.
pub fn number(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 || !v.is_finite() {
        format!("{v}")
    } else if (0.01..1e5).contains(&a) {
        let decimals = (3 - a.log10().floor() as i32).max(0) as usize;
        format!("{v:.decimals$}")
    } else {
        format!("{v:.3e}")
    }
}

/// A number to three significant digits in at most six characters (the plot's labels).
pub fn short(v: f64) -> String {
    let a = v.abs();
    if a >= 1e4 || (a < 0.01 && a != 0.0) || !v.is_finite() {
        format!("{v:.1e}")
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else if a >= 1.0 {
        format!("{v:.2}")
    } else {
        format!("{v:.3}")
    }
}

/// The force plot: force magnitude (N) against time (s) over the last `window_s` seconds
/// before `t_s` (from 0 at the start), `rec` as `(t s, |F| N)`; axes labelled with their
/// units and end values.
pub fn force_plot(ui: &mut egui::Ui, rec: &[(f64, f64)], t_s: f64, window_s: f64) {
    let t0 = (t_s - window_s).max(0.0);
    let span = (t_s - t0).max(1e-6);
    let fmax = rec
        .iter()
        .filter(|x| x.0 >= t0)
        .map(|x| x.1)
        .fold(1e-3, f64::max);
    let (outer, _) = ui.allocate_exact_size(vec2(280.0, 140.0), egui::Sense::hover());
    let painter = ui.painter_at(outer);
    let font = FontId::proportional(11.0);
    // Labels in the panel's text colour (they sit outside the plot's light area).
    let ink = ui.visuals().strong_text_color();
    // The plot area, with room for the y labels on the left and the x labels below.
    let rect = egui::Rect::from_min_max(
        pos2(outer.left() + 44.0, outer.top() + 20.0),
        pos2(outer.right() - 6.0, outer.bottom() - 26.0),
    );
    painter.rect_filled(rect, 2.0, Color32::from_gray(250));
    let axis = Stroke::new(1.0, Color32::from_gray(90));
    painter.line_segment([rect.left_bottom(), rect.right_bottom()], axis);
    painter.line_segment([rect.left_bottom(), rect.left_top()], axis);
    let label = |p: Pos2, align: egui::Align2, text: String| {
        painter.text(p, align, text, font.clone(), ink);
    };
    label(
        rect.left_top() + vec2(-4.0, 0.0),
        egui::Align2::RIGHT_CENTER,
        short(fmax),
    );
    label(
        rect.left_bottom() + vec2(-4.0, 0.0),
        egui::Align2::RIGHT_CENTER,
        "0".into(),
    );
    label(outer.left_top(), egui::Align2::LEFT_TOP, "|F| (N)".into());
    label(
        rect.left_bottom() + vec2(0.0, 3.0),
        egui::Align2::LEFT_TOP,
        format!("{t0:.2}"),
    );
    label(
        rect.right_bottom() + vec2(0.0, 3.0),
        egui::Align2::RIGHT_TOP,
        format!("{t_s:.2}"),
    );
    label(
        pos2(rect.center().x, rect.bottom() + 12.0),
        egui::Align2::CENTER_TOP,
        "t (s)".into(),
    );
    if rec.len() > 1 {
        let pts: Vec<Pos2> = rec
            .iter()
            .filter(|(t, _)| *t >= t0)
            .step_by((rec.len() / 560).max(1))
            .map(|(t, f)| {
                pos2(
                    rect.left() + rect.width() * ((t - t0) / span) as f32,
                    rect.bottom() - rect.height() * (f / fmax) as f32,
                )
            })
            .collect();
        painter.add(egui::Shape::line(
            pts,
            Stroke::new(1.5, Color32::from_rgb(200, 30, 30)),
        ));
    }
}

/// What the headless frames' panel shows.
#[derive(Debug, Clone, Default)]
pub struct RunPanel {
    /// The scene's name.
    pub scene: String,
    /// Simulated time, s.
    pub time_s: f64,
    /// The backend's name.
    pub backend: String,
    /// The plotted tool's name.
    pub tool: String,
    /// The force record so far: `(t s, |F| N)` of that tool.
    pub record: Vec<(f64, f64)>,
    /// Parameter lines: name, value and unit.
    pub params: Vec<(String, f64, String)>,
    /// The colour map's legend and the arrows' scale and labels.
    pub annotations: super::colour::Annotations,
}

/// Seconds of the force plot's window.
pub const PLOT_WINDOW_S: f64 = 5.0;

/// The headless frames' panel: title, time, the tool's force and its plot, the material
/// and penalty, all in SI with units.
pub fn run_panel(ui: &mut egui::Ui, p: &RunPanel) {
    egui::Panel::right("rheotouch frame panel")
        .exact_size(300.0)
        .show(ui, |ui| {
            ui.heading("rheotouch");
            ui.label(&p.scene);
            ui.label(format!("t = {:.3} s   ({})", p.time_s, p.backend));
            let f = p.record.last().map_or(0.0, |x| x.1);
            ui.label(format!("{} force |F| = {f:.3} N", p.tool));
            force_plot(ui, &p.record, p.time_s, PLOT_WINDOW_S);
            ui.separator();
            p.annotations.legend(ui);
            ui.separator();
            ui.label("material and penalty");
            for (name, v, unit) in &p.params {
                ui.label(format!("{name} = {} {unit}", number(*v)));
            }
        });
}

/// Characters of the text in `shapes` without a glyph in the context's fonts (egui would
/// draw each as an empty box).
pub fn missing_glyphs(ctx: &egui::Context, shapes: &[epaint::ClippedShape]) -> Vec<char> {
    let mut texts = Vec::new();
    for s in shapes {
        collect_text(&s.shape, &mut texts);
    }
    let mut missing: Vec<char> = Vec::new();
    ctx.fonts_mut(|f| {
        for (text, font) in &texts {
            for c in text.chars().filter(|c| !c.is_whitespace()) {
                if !f.has_glyph(font, c) && !missing.contains(&c) {
                    missing.push(c);
                }
            }
        }
    });
    missing
}

/// The text of every text shape in `shapes`, with its font.
pub fn texts(shapes: &[epaint::ClippedShape]) -> Vec<String> {
    let mut out = Vec::new();
    for s in shapes {
        collect_text(&s.shape, &mut out);
    }
    out.into_iter().map(|(t, _)| t).collect()
}

fn collect_text(shape: &egui::Shape, out: &mut Vec<(String, FontId)>) {
    match shape {
        egui::Shape::Text(t) => {
            for section in &t.galley.job.sections {
                let r = &section.byte_range;
                let text = t.galley.job.text[r.start.0..r.end.0].to_string();
                out.push((text, section.format.font_id.clone()));
            }
        }
        egui::Shape::Vec(v) => v.iter().for_each(|s| collect_text(s, out)),
        _ => {}
    }
}

/// A render pass drawing over `target` (its contents loaded, no depth), for egui's
/// renderer (which wants a `'static` pass).
pub fn overlay_pass(
    enc: &mut wgpu::CommandEncoder,
    target: &wgpu::TextureView,
    label: &str,
) -> wgpu::RenderPass<'static> {
    enc.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some(label),
        color_attachments: &[Some(wgpu::RenderPassColorAttachment {
            view: target,
            depth_slice: None,
            resolve_target: None,
            ops: wgpu::Operations {
                load: wgpu::LoadOp::Load,
                store: wgpu::StoreOp::Store,
            },
        })],
        depth_stencil_attachment: None,
        timestamp_writes: None,
        occlusion_query_set: None,
        multiview_mask: None,
    })
    .forget_lifetime()
}

/// Draws egui output into an offscreen frame (the headless frames' overlay): its own egui
/// context and renderer, at one pixel per point.
pub struct OverlayPainter {
    /// The egui context the panel is built in.
    pub ctx: egui::Context,
    renderer: egui_wgpu::Renderer,
}

impl std::fmt::Debug for OverlayPainter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("OverlayPainter")
    }
}

impl OverlayPainter {
    /// A painter for targets of `format`.
    pub fn new(device: &wgpu::Device, format: wgpu::TextureFormat) -> OverlayPainter {
        OverlayPainter {
            ctx: egui::Context::default(),
            renderer: egui_wgpu::Renderer::new(device, format, Default::default()),
        }
    }

    /// Builds one egui frame of `size` pixels with `ui` and records its drawing over
    /// `target` (loading what is there) into `enc`; returns the command buffers egui's
    /// uploads need submitted first, and the characters without a glyph.
    pub fn paint(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        enc: &mut wgpu::CommandEncoder,
        target: &wgpu::TextureView,
        size: [u32; 2],
        ui: impl FnMut(&mut egui::Ui),
    ) -> (Vec<wgpu::CommandBuffer>, Vec<char>) {
        let input = egui::RawInput {
            screen_rect: Some(egui::Rect::from_min_size(
                Pos2::ZERO,
                vec2(size[0] as f32, size[1] as f32),
            )),
            ..Default::default()
        };
        let mut out = self.ctx.run_ui(input, ui);
        let missing = missing_glyphs(&self.ctx, &out.shapes);
        let mut deltas = std::mem::take(&mut out.textures_delta);
        for (id, list) in deltas.set.drain() {
            for delta in &list {
                self.renderer.update_texture(device, queue, id, delta);
            }
        }
        let jobs = self.ctx.tessellate(out.shapes, out.pixels_per_point);
        let sd = egui_wgpu::ScreenDescriptor {
            size_in_pixels: size,
            pixels_per_point: out.pixels_per_point,
        };
        let extra = self.renderer.update_buffers(device, queue, enc, &jobs, &sd);
        {
            let mut pass = overlay_pass(enc, target, "frame overlay");
            self.renderer.render(&mut pass, &jobs, &sd);
        }
        for id in deltas.free.drain() {
            self.renderer.free_texture(&id);
        }
        (extra, missing)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn panel() -> RunPanel {
        RunPanel {
            scene: "default scene".into(),
            time_s: 1.25,
            backend: "cpu (f64)".into(),
            tool: "left".into(),
            record: (0..100)
                .map(|i| (i as f64 * 0.0125, (i as f64 * 0.1).sin().abs()))
                .collect(),
            params: vec![
                ("k".into(), 40.0, "N/m".into()),
                ("c1".into(), 0.2, "N*s/m".into()),
                ("lambda".into(), 2e6, "N/m^3".into()),
            ],
            annotations: super::super::colour::Annotations {
                map: super::super::colour::ColourMap::Displacement,
                range: [0.0, 0.005],
                arrow_scale: "force arrow: 40.0 mm = 0.500 N".into(),
                labels: vec![([100.0, 100.0], "0.417 N".into())],
            },
        }
    }

    fn frame(ctx: &egui::Context) -> egui::FullOutput {
        let input = egui::RawInput {
            screen_rect: Some(egui::Rect::from_min_size(Pos2::ZERO, vec2(800.0, 600.0))),
            ..Default::default()
        };
        let mut out = ctx.run_ui(input, |ui| {
            let p = panel();
            run_panel(ui, &p);
            p.annotations.paint(ui, false);
        });
        out.textures_delta.clear();
        out
    }

    #[test]
    fn every_character_of_the_panel_has_a_glyph_and_glyphs_differ() {
        let ctx = egui::Context::default();
        let out = frame(&ctx);
        let texts = texts(&out.shapes);
        for want in [
            "rheotouch",
            "t (s)",
            "|F| (N)",
            "N/m^3",
            "N*s/m",
            "t = 1.250 s",
            "displacement |u| (m)",
            "5.0e-3",
            "force arrow: 40.0 mm = 0.500 N",
            "0.417 N",
        ] {
            assert!(
                texts.iter().any(|t| t.contains(want)),
                "no {want:?} in {texts:?}"
            );
        }
        assert_eq!(missing_glyphs(&ctx, &out.shapes), Vec::<char>::new());
        // The atlas pixels of different characters differ (an empty box would be the same
        // for every one), and each has ink.
        let font = FontId::proportional(14.0);
        let chars: Vec<char> = "0123456789Nmsk/*^|()=.e-+".chars().collect();
        let patterns: Vec<Vec<u8>> = ctx.fonts_mut(|f| {
            let glyphs: Vec<_> = chars
                .iter()
                .map(|c| {
                    let g = f.layout_no_wrap(c.to_string(), font.clone(), Color32::WHITE);
                    g.rows[0].glyphs[0].uv_rect
                })
                .collect();
            let image = f.image();
            glyphs
                .iter()
                .map(|uv| {
                    let mut px = Vec::new();
                    for y in uv.min[1]..uv.max[1] {
                        for x in uv.min[0]..uv.max[0] {
                            px.push(image[(x as usize, y as usize)].a());
                        }
                    }
                    px
                })
                .collect()
        });
        for (c, p) in chars.iter().zip(&patterns) {
            assert!(p.iter().any(|&a| a > 128), "{c:?} has no ink");
        }
        for i in 0..chars.len() {
            for j in 0..i {
                assert_ne!(
                    patterns[i], patterns[j],
                    "{:?} and {:?} are drawn alike",
                    chars[i], chars[j]
                );
            }
        }
    }

    #[test]
    fn numbers_keep_four_significant_digits() {
        assert_eq!(number(40.0), "40.00");
        assert_eq!(number(0.2), "0.2000");
        assert_eq!(number(5.4844), "5.484");
        assert_eq!(number(2e6), "2.000e6");
        assert_eq!(number(1e-4), "1.000e-4");
        assert_eq!(number(0.0), "0");
        assert_eq!(short(1e-3), "1.0e-3");
        assert_eq!(short(5.4844), "5.48");
        assert_eq!(short(0.417), "0.417");
        assert_eq!(short(2e6), "2.0e6");
    }

    #[test]
    fn without_fonts_the_check_finds_the_missing_glyphs() {
        let ctx = egui::Context::default();
        ctx.set_fonts(egui::FontDefinitions::empty());
        let out = frame(&ctx);
        let missing = missing_glyphs(&ctx, &out.shapes);
        assert!(
            missing.contains(&'N') && missing.contains(&'s'),
            "{missing:?}"
        );
    }
}
