//! The colour map on the object's surface and its legend, and the scale of the contact
//! arrows.
//!
//! The map's colours are five stops in linear RGB ([`RAMP`], a perceptually ordered
//! dark-blue to yellow ramp after matplotlib's viridis) interpolated linearly. The render
//! shader gets the same stops through its uniform and the legend interpolates them the
//! same way, so the legend is the map.

use egui::{Color32, FontId, pos2, vec2};

use crate::model::Model;

/// What the object's surface is coloured by.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ColourMap {
    /// The object's own colour, nodes inside a tool tinted red.
    Plain,
    /// Displacement magnitude from rest, m (0 to the tools' deepest reach).
    #[default]
    Displacement,
    /// Depth of a node inside a tool, a plate or the floor, m (0 to the deepest reach).
    Penetration,
    /// The volume term's elastic pressure `bulk (1 - J)`, Pa, positive in compression
    /// (scenes with `[material] bulk` only).
    Pressure,
}

impl ColourMap {
    /// Every map, in the order the viewer's key cycles them.
    pub const ALL: [ColourMap; 4] = [
        ColourMap::Plain,
        ColourMap::Displacement,
        ColourMap::Penetration,
        ColourMap::Pressure,
    ];

    /// Its name on the command line and in the panel.
    pub fn name(self) -> &'static str {
        match self {
            ColourMap::Plain => "plain",
            ColourMap::Displacement => "displacement",
            ColourMap::Penetration => "penetration",
            ColourMap::Pressure => "pressure",
        }
    }

    /// The map named `s`.
    pub fn parse(s: &str) -> Option<ColourMap> {
        ColourMap::ALL.into_iter().find(|m| m.name() == s)
    }

    /// The quantity and its unit, as the legend titles it.
    pub fn title(self) -> &'static str {
        match self {
            ColourMap::Plain => "",
            ColourMap::Displacement => "displacement |u| (m)",
            ColourMap::Penetration => "penetration depth (m)",
            ColourMap::Pressure => "volume pressure p (Pa)",
        }
    }

    /// Whether `model` has what the map shows (pressure needs the volume term).
    pub fn available(self, model: &Model) -> bool {
        self != ColourMap::Pressure || model.volume.is_some()
    }

    /// The next map `model` has, after this one.
    pub fn next(self, model: &Model) -> ColourMap {
        let i = ColourMap::ALL.iter().position(|&m| m == self).unwrap_or(0);
        (1..=ColourMap::ALL.len())
            .map(|k| ColourMap::ALL[(i + k) % ColourMap::ALL.len()])
            .find(|m| m.available(model))
            .unwrap_or(ColourMap::Plain)
    }

    /// The shader's code for the map: 0 plain, 1 displacement, 2 penetration, 3 pressure.
    pub fn code(self) -> u32 {
        match self {
            ColourMap::Plain => 0,
            ColourMap::Displacement => 1,
            ColourMap::Penetration => 2,
            ColourMap::Pressure => 3,
        }
    }

    /// The value range the ramp spans for `model`: displacement and penetration from 0
    /// to the tools' deepest reach ([`super::framing::depth_scale_m`]); pressure from
    /// `-bulk e` to `bulk e` with `e` that reach over the box's smallest side (the press's
    /// nominal strain). Values beyond the range take the end colours.
    pub fn range(self, model: &Model) -> [f64; 2] {
        let depth = super::framing::depth_scale_m(model);
        match self {
            ColourMap::Plain => [0.0, 1.0],
            ColourMap::Displacement | ColourMap::Penetration => [0.0, depth],
            ColourMap::Pressure => {
                let size = super::render::box_size_m(model);
                let smallest = size.iter().copied().fold(f64::MAX, f64::min).max(1e-9);
                let bulk = model.volume.map_or(0.0, |v| v.bulk_pa);
                let p = bulk * (depth / smallest).min(1.0);
                [-p, p.max(1e-9)]
            }
        }
    }
}

/// The ramp's stops, linear RGB, from the low end to the high end.
pub const RAMP: [[f32; 3]; 5] = [
    [0.0753, 0.0002, 0.1683],
    [0.0350, 0.1064, 0.3196],
    [0.0273, 0.3452, 0.3028],
    [0.1881, 0.6512, 0.0830],
    [0.9560, 0.8264, 0.0136],
];

/// The ramp at `t` in 0..=1 (clamped), linear RGB: the render shader's `ramp`.
pub fn ramp(t: f64) -> [f32; 3] {
    let x = t.clamp(0.0, 1.0) as f32 * (RAMP.len() - 1) as f32;
    let i = (x.floor() as usize).min(RAMP.len() - 2);
    let w = x - i as f32;
    std::array::from_fn(|c| RAMP[i][c] + w * (RAMP[i + 1][c] - RAMP[i][c]))
}

/// An egui colour from linear RGB.
pub fn linear_colour(c: [f32; 3]) -> Color32 {
    egui::Rgba::from_rgb(c[0], c[1], c[2]).into()
}

/// The legend: the map's title with its unit, the ramp as a bar, its two ends' values
/// and the middle one.
pub fn legend(ui: &mut egui::Ui, map: ColourMap, range: [f64; 2]) {
    if map == ColourMap::Plain {
        return;
    }
    ui.label(map.title());
    let (outer, _) = ui.allocate_exact_size(vec2(260.0, 34.0), egui::Sense::hover());
    let painter = ui.painter_at(outer);
    let bar = egui::Rect::from_min_size(outer.min + vec2(4.0, 2.0), vec2(252.0, 14.0));
    let n = 64;
    for k in 0..n {
        let x0 = bar.left() + bar.width() * k as f32 / n as f32;
        let x1 = bar.left() + bar.width() * (k + 1) as f32 / n as f32 + 0.5;
        let c = linear_colour(ramp((k as f64 + 0.5) / n as f64));
        painter.rect_filled(
            egui::Rect::from_min_max(pos2(x0, bar.top()), pos2(x1, bar.bottom())),
            0.0,
            c,
        );
    }
    let ink = ui.visuals().strong_text_color();
    let font = FontId::proportional(11.0);
    let y = bar.bottom() + 2.0;
    let mid = 0.5 * (range[0] + range[1]);
    for (x, align, v) in [
        (bar.left(), egui::Align2::LEFT_TOP, range[0]),
        (bar.center().x, egui::Align2::CENTER_TOP, mid),
        (bar.right(), egui::Align2::RIGHT_TOP, range[1]),
    ] {
        painter.text(pos2(x, y), align, super::panel::short(v), font.clone(), ink);
    }
}

/// What is written over the 3D view: the legend (the colour map, its range, the arrows'
/// scale) and each force arrow's value beside its tip.
#[derive(Debug, Clone, Default)]
pub struct Annotations {
    /// The colour map and its range (m or Pa).
    pub map: ColourMap,
    /// Its range.
    pub range: [f64; 2],
    /// The arrows' scale line (empty: no arrows).
    pub arrow_scale: String,
    /// Labels: pixel position (points) and text.
    pub labels: Vec<([f32; 2], String)>,
}

impl Annotations {
    /// The legend's lines: the colour map's and the arrows' scale.
    pub fn legend(&self, ui: &mut egui::Ui) {
        legend(ui, self.map, self.range);
        if !self.arrow_scale.is_empty() {
            ui.label(&self.arrow_scale);
        }
    }

    /// The arrow labels, over everything (the foreground layer); with `legend_box`, the
    /// legend in a box at the top left of the view.
    pub fn paint(&self, ui: &mut egui::Ui, legend_box: bool) {
        let painter = ui.ctx().layer_painter(egui::LayerId::new(
            egui::Order::Foreground,
            egui::Id::unique("rheotouch arrow labels"),
        ));
        for (at, text) in &self.labels {
            let p = pos2(at[0] + 6.0, at[1] - 6.0);
            let font = FontId::proportional(14.0);
            let galley = painter.layout_no_wrap(text.clone(), font, Color32::from_rgb(150, 10, 10));
            let rect = egui::Align2::LEFT_BOTTOM.anchor_size(p, galley.size());
            painter.rect_filled(rect.expand(2.0), 2.0, Color32::from_white_alpha(210));
            painter.galley(rect.min, galley, Color32::BLACK);
        }
        if legend_box && (self.map != ColourMap::Plain || !self.arrow_scale.is_empty()) {
            // Top left: a corner fixed by its own position needs no size from an earlier
            // pass, and no fade-in, so a single headless frame draws it whole.
            let screen = ui.ctx().content_rect();
            egui::Area::new(egui::Id::unique("rheotouch legend"))
                .fixed_pos(pos2(screen.left() + 8.0, screen.top() + 8.0))
                .fade_in(false)
                .interactable(false)
                .show(ui.ctx(), |ui| {
                    egui::Frame::popup(ui.style()).show(ui, |ui| self.legend(ui));
                });
        }
    }
}

/// The annotations for a frame: the colour map's legend, and where `arrows` (from, force
/// N) are drawn by `scale`, their values at their tips as `camera` projects them into a
/// `width` x `height` view (pixels, from the top left).
pub fn annotations(
    map: ColourMap,
    range: [f64; 2],
    arrows: &[([f64; 3], [f64; 3])],
    scale: &ArrowScale,
    camera: &super::camera::Camera,
    view_px: [u32; 2],
) -> Annotations {
    let mut labels = Vec::new();
    for (at, f) in arrows {
        let f = glam::DVec3::from_array(*f);
        let n = f.length();
        if !(n.is_finite() && n > 1e-9) {
            continue;
        }
        let tip = glam::DVec3::from_array(*at) + f * scale.m_per_n();
        if let Some((x, y)) = camera.project(tip, view_px[0], view_px[1]) {
            labels.push((
                [x as f32, y as f32],
                format!("{} N", super::panel::short(n)),
            ));
        }
    }
    let arrow_scale = if arrows.is_empty() {
        String::new()
    } else {
        format!(
            "force arrow: {} mm = {} N",
            super::panel::short(1e3 * ArrowScale::FRACTION * scale.extent_m),
            super::panel::short(scale.full_n)
        )
    };
    Annotations {
        map,
        range,
        arrow_scale,
        labels,
    }
}

/// The contact arrows' length per newton: the largest force seen so far, rounded up to
/// 1, 2 or 5 times a power of ten, is drawn [`ArrowScale::FRACTION`] of the object's
/// largest side long; the scale only ever shrinks, by those steps, so arrows keep their
/// meaning from frame to frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArrowScale {
    /// The object's largest side, m.
    pub extent_m: f64,
    /// The force the full length stands for, N.
    pub full_n: f64,
}

impl ArrowScale {
    /// The share of the object's largest side that the full-scale force is drawn.
    pub const FRACTION: f64 = 0.4;
    /// The smallest full-scale force, N.
    pub const MIN_FULL_N: f64 = 1e-3;

    /// A scale for an object whose largest side is `extent_m` (m).
    pub fn new(extent_m: f64) -> ArrowScale {
        ArrowScale {
            extent_m: extent_m.max(1e-6),
            full_n: ArrowScale::MIN_FULL_N,
        }
    }

    /// Takes a force magnitude (N) into account.
    pub fn note(&mut self, f_n: f64) {
        if f_n.is_finite() && f_n > self.full_n {
            self.full_n = nice_ceil(f_n);
        }
    }

    /// Arrow length per newton, m/N.
    pub fn m_per_n(&self) -> f64 {
        ArrowScale::FRACTION * self.extent_m / self.full_n
    }
}

/// The smallest of 1, 2 or 5 times a power of ten that is at least `v` (> 0).
pub fn nice_ceil(v: f64) -> f64 {
    let e = 10f64.powf(v.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * e)
        .find(|&x| x >= v * (1.0 - 1e-12))
        .unwrap_or(10.0 * e)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ramp_runs_through_its_stops_and_gets_brighter() {
        let close = |a: [f32; 3], b: [f32; 3]| (0..3).all(|c| (a[c] - b[c]).abs() < 1e-6);
        assert!(close(ramp(0.0), RAMP[0]));
        assert!(close(ramp(1.0), RAMP[4]));
        assert!(close(ramp(0.5), RAMP[2]));
        assert!(close(ramp(-3.0), RAMP[0]));
        assert!(close(ramp(7.0), RAMP[4]));
        let lum = |c: [f32; 3]| 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2];
        for k in 0..100 {
            let (a, b) = (k as f64 / 100.0, (k + 1) as f64 / 100.0);
            assert!(lum(ramp(b)) >= lum(ramp(a)), "at {a}");
        }
    }

    #[test]
    fn arrows_scale_by_steps_of_one_two_five() {
        assert_eq!(nice_ceil(0.42), 0.5);
        assert_eq!(nice_ceil(0.5), 0.5);
        assert_eq!(nice_ceil(1.3), 2.0);
        assert_eq!(nice_ceil(7.0), 10.0);
        assert_eq!(nice_ceil(1.0e-3), 1.0e-3);
        let mut s = ArrowScale::new(0.1);
        s.note(0.42);
        assert_eq!(s.full_n, 0.5);
        // The full-scale force is drawn 40 % of the object's side.
        assert!((s.m_per_n() * 0.5 - 0.04).abs() < 1e-15);
        s.note(0.1);
        assert_eq!(s.full_n, 0.5);
        s.note(f64::NAN);
        assert_eq!(s.full_n, 0.5);
    }
}
