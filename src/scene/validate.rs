//! Validation of a parsed scene: every field checked, every error naming its key.

use super::bounds::*;
use super::*;

impl Scene {
    /// Checks every value, returning the first problem found with the key that has it.
    pub fn validate(&self) -> Result<()> {
        let o = &self.object;
        for a in 0..3 {
            let axis = ["x", "y", "z"][a];
            finite(&format!("object.size ({axis})"), o.size[a])?;
            at_most(
                &format!("object.size ({axis})"),
                o.size[a],
                MAX_SIZE_M,
                "m",
                "an object on a haptic device's workbench",
            )?;
            if o.divisions[a] > 0 && o.size[a] <= 0.0 {
                return Err(Error::invalid(
                    "object.size",
                    format!(
                        "the {axis} edge is {} m but must be positive (it has {} divisions)",
                        o.size[a], o.divisions[a]
                    ),
                ));
            }
            if o.divisions[a] > u32::MAX as u64 {
                return Err(Error::invalid(
                    "object.divisions",
                    format!(
                        "{} intervals along {axis} is beyond any lattice this program can hold",
                        o.divisions[a]
                    ),
                ));
            }
        }
        positive("object.mass", o.mass, "kg")?;
        at_most("object.mass", o.mass, MAX_MASS_KG, "kg", "a tonne")?;
        if o.mass < MIN_MASS_KG {
            return Err(Error::invalid(
                "object.mass",
                format!(
                    "{} kg is below {} kg (a microgram): the step such masses need underflows",
                    num(o.mass),
                    num(MIN_MASS_KG)
                ),
            ));
        }

        self.validate_material()?;

        let mut names: Vec<&str> = Vec::new();
        let nodes = self.node_count();
        for (i, c) in self.constraints.iter().enumerate() {
            let field = format!("constraint[{i}] ({})", c.name);
            unique_name(&mut names, &c.name, &field)?;
            validate_selector(&c.nodes, nodes, &format!("{field}.nodes"))?;
            match (c.kind, &c.keyframes) {
                (ConstraintKind::Moving, None) => {
                    return Err(Error::invalid(
                        format!("{field}.keyframes"),
                        "a moving constraint needs keyframes [[t, dx, dy, dz], ...]",
                    ));
                }
                (ConstraintKind::Fixed, Some(_)) => {
                    return Err(Error::invalid(
                        format!("{field}.keyframes"),
                        "a fixed constraint takes no keyframes (use kind = \"moving\")",
                    ));
                }
                (_, Some(k)) => keyframes(&format!("{field}.keyframes"), k)?,
                (ConstraintKind::Fixed, None) => {}
            }
        }
        for (i, t) in self.tools.iter().enumerate() {
            let field = format!("tool[{i}] ({})", t.name);
            unique_name(&mut names, &t.name, &field)?;
            keyframes(&format!("{field}.keyframes"), &t.keyframes)?;
            self.validate_tool_shape(&field, t)?;
            let lambda_unit = if t.penalty == PenaltyKind::Volume {
                "N/m^3"
            } else {
                "N/m"
            };
            non_negative(&format!("{field}.lambda"), t.lambda, lambda_unit)?;
            at_most(
                &format!("{field}.lambda"),
                t.lambda,
                MAX_PENALTY,
                lambda_unit,
                "far stiffer than any tool needs",
            )?;
            non_negative(&format!("{field}.mu"), t.mu, "N*s/m")?;
            at_most(
                &format!("{field}.mu"),
                t.mu,
                MAX_COEFFICIENT,
                "N*s/m",
                "far past any damping",
            )?;
            friction(&format!("{field}.friction"), t.friction.as_ref())?;
        }
        if let Some(f) = &self.floor {
            for (a, v) in f.point.iter().enumerate() {
                finite(&format!("floor.point[{a}]"), *v)?;
            }
            unit_normal("floor.normal", f.normal)?;
            non_negative("floor.lambda", f.lambda, "N/m")?;
            at_most(
                "floor.lambda",
                f.lambda,
                MAX_PENALTY,
                "N/m",
                "far stiffer than any floor needs",
            )?;
            non_negative("floor.mu", f.mu, "N*s/m")?;
            at_most(
                "floor.mu",
                f.mu,
                MAX_COEFFICIENT,
                "N*s/m",
                "far past any damping",
            )?;
            friction("floor.friction", f.friction.as_ref())?;
            self.floor_below_object(f)?;
        }

        if let Some(h) = &self.haptic {
            self.validate_haptic(h)?;
        }
        let s = &self.simulation;
        positive("simulation.dt", s.dt, "s")?;
        positive("simulation.duration", s.duration, "s")?;
        if s.dt > s.duration * (1.0 + 1e-9) {
            return Err(Error::invalid(
                "simulation.dt",
                format!(
                    "{} s is longer than simulation.duration = {} s: not one step fits (make \
                     it at most the duration)",
                    num(s.dt),
                    num(s.duration)
                ),
            ));
        }
        if s.substeps == Substeps::Count(0) {
            return Err(Error::invalid("simulation.substeps", "must be at least 1"));
        }
        if let Gravity::Vector(g) = s.gravity {
            for (a, v) in g.iter().enumerate() {
                finite(&format!("simulation.gravity[{a}]"), *v)?;
                at_most(
                    &format!("simulation.gravity[{a}]"),
                    v.abs(),
                    MAX_GRAVITY_M_S2,
                    "m/s^2 in magnitude",
                    "a thousand g",
                )?;
            }
        }
        if let Some(b) = s.memory_budget {
            positive("simulation.memory_budget", b, "bytes")?;
        }
        if let Some(t) = s.tolerance {
            positive("simulation.tolerance", t, "(relative)")?;
            if t >= 1.0 {
                return Err(Error::invalid(
                    "simulation.tolerance",
                    format!(
                        "{} is a relative residual and must be below 1 (try 1e-6)",
                        num(t)
                    ),
                ));
            }
        }
        let t = s.tolerance.unwrap_or(super::DEFAULT_TOLERANCE);
        if !s.solve_precision.accepts(t) {
            return Err(Error::invalid(
                "simulation.solve_precision",
                format!(
                    "\"{}\" needs simulation.tolerance of at least {} (f32 products round at \
                     about 1e-7 of the system's terms), and the tolerance is {}{}: set \
                     tolerance = 1e-3 for a haptic scene, or use \"f64\"",
                    s.solve_precision.name(),
                    num(crate::model::F32_SOLVE_MIN_TOLERANCE),
                    num(t),
                    if s.tolerance.is_none() {
                        " (the default)"
                    } else {
                        ""
                    }
                ),
            ));
        }
        if s.max_iterations == Some(0) {
            return Err(Error::invalid(
                "simulation.max_iterations",
                "must be at least 1",
            ));
        }
        if let Some(e) = self.output.every {
            positive("output.every", e, "s")?;
            let ratio = e / s.dt;
            if ratio < 1.0 - 1e-9 || (ratio - ratio.round()).abs() > 1e-6 * ratio.max(1.0) {
                return Err(Error::invalid(
                    "output.every",
                    format!(
                        "{} s is not a whole number of dt = {} s (ratio {})",
                        num(e),
                        num(s.dt),
                        num(ratio)
                    ),
                ));
            }
            if e > s.duration * (1.0 + 1e-9) {
                return Err(Error::invalid(
                    "output.every",
                    format!(
                        "{} s is longer than simulation.duration = {} s: no sample after t = 0 \
                         (make it at most the duration)",
                        num(e),
                        num(s.duration)
                    ),
                ));
            }
        }
        Ok(())
    }

    /// A floor whose plane cuts the object's box (at rest) would throw the object out at
    /// the first step: refused, saying how deep the box reaches below the plane.
    fn floor_below_object(&self, f: &super::FloorSpec) -> Result<()> {
        let n = f.normal;
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        let size = self.object.size;
        let mut depth = 0.0f64;
        for c in 0..8 {
            let x = [0, 1, 2].map(|a| if c >> a & 1 == 1 { size[a] } else { 0.0 });
            let h: f64 = (0..3).map(|a| (x[a] - f.point[a]) * n[a]).sum::<f64>() / len;
            depth = depth.max(-h);
        }
        let extent = size.iter().cloned().fold(0.0, f64::max);
        if depth > 1e-9 + 1e-6 * extent {
            return Err(Error::invalid(
                "floor.point",
                format!(
                    "the floor's plane cuts the object: its box (from the origin to \
                     object.size) reaches {} m below the plane, and the floor would throw \
                     it out at the first step; put the plane at or below the object (for \
                     the normal +z, point z <= 0)",
                    num(depth)
                ),
            ));
        }
        Ok(())
    }

    fn validate_haptic(&self, h: &HapticSpec) -> Result<()> {
        if let Some(name) = &h.tool
            && !self.tools.iter().any(|t| &t.name == name)
        {
            return Err(Error::invalid(
                "haptic.tool",
                format!("{name:?} is not a tool of this scene"),
            ));
        }
        if h.tool.is_none() && self.tools.is_empty() {
            return Err(Error::invalid(
                "haptic",
                "the scene has no tool for the device to drive",
            ));
        }
        for (key, v, unit) in [
            ("scale", h.scale, "m/m"),
            ("force_scale", h.force_scale, "N/N"),
            ("rate", h.rate, "Hz"),
            ("max_force", h.max_force, "N"),
            ("max_force_rate", h.max_force_rate, "N/s"),
            ("max_lag", h.max_lag, "s"),
            ("tool_mass", h.tool_mass, "kg"),
            ("max_torque", h.max_torque, "N*m"),
        ] {
            if let Some(v) = v {
                positive(&format!("haptic.{key}"), v, unit)?;
            }
        }
        // Bounds a device's safety settings need: the force ramps in over at most a
        // minute (0: at once), a stalled physics zeroes it within a minute at the latest
        // (the default is 0.1 s; a scripted device on a loaded machine may want more), and
        // the virtual coupling's tool weighs what a hand can hold.
        if let Some(r) = h.ramp_in.filter(|r| !(0.0..=60.0).contains(r)) {
            return Err(Error::invalid(
                "haptic.ramp_in",
                format!("must be 0 to 60 s (0: no ramp); got {}", num(r)),
            ));
        }
        for (key, v, max, unit, why) in [
            (
                "max_lag",
                h.max_lag,
                60.0,
                "s",
                "a stalled physics must zero the force within a minute at the latest",
            ),
            (
                "tool_mass",
                h.tool_mass,
                10.0,
                "kg",
                "the virtual coupling's tool is held in a hand",
            ),
        ] {
            if let Some(v) = v.filter(|&v| v > max) {
                return Err(Error::invalid(
                    format!("haptic.{key}"),
                    format!("must be at most {max} {unit} ({why}); got {}", num(v)),
                ));
            }
        }
        if let Some(o) = h.offset {
            for (a, v) in o.iter().enumerate() {
                finite(&format!("haptic.offset[{a}]"), *v)?;
            }
        }
        if let Some(q) = h.rotation {
            for v in q {
                finite("haptic.rotation", v)?;
            }
            if q.iter().map(|c| c * c).sum::<f64>() < 1e-24 {
                return Err(Error::invalid(
                    "haptic.rotation",
                    "the quaternion [w, x, y, z] has zero length",
                ));
            }
        }
        for (key, b) in [
            ("clutch_button", h.clutch_button),
            ("pause_button", h.pause_button),
        ] {
            if let Some(b) = b
                && b > 32
            {
                return Err(Error::invalid(
                    format!("haptic.{key}"),
                    format!("{b} is not a button: give 1 to 32, or 0 for none"),
                ));
            }
        }
        if h.clutch_button.is_some_and(|b| b > 0) && h.clutch_button == h.pause_button {
            return Err(Error::invalid(
                "haptic.pause_button",
                "is the clutch button too: give them different buttons",
            ));
        }
        if let Some(r) = h.rate
            && !(10.0..=10000.0).contains(&r)
        {
            return Err(Error::invalid(
                "haptic.rate",
                format!("{} Hz is outside 10 to 10000 Hz", num(r)),
            ));
        }
        Ok(())
    }

    fn validate_tool_shape(&self, field: &str, t: &ToolSpec) -> Result<()> {
        let wanted = match &t.shape {
            ShapeSpec::Plate { normal } => {
                unit_normal(&format!("{field}.shape.normal"), *normal)?;
                PenaltyKind::Nodes
            }
            ShapeSpec::Point => PenaltyKind::Distance,
            ShapeSpec::Box { size } => {
                for (a, v) in size.iter().enumerate() {
                    positive(&format!("{field}.shape.size[{a}]"), *v, "m")?;
                }
                PenaltyKind::Volume
            }
            ShapeSpec::Sphere { radius } => {
                positive(&format!("{field}.shape.radius"), *radius, "m")?;
                PenaltyKind::Volume
            }
            ShapeSpec::Capsule { radius, length } => {
                positive(&format!("{field}.shape.radius"), *radius, "m")?;
                non_negative(&format!("{field}.shape.length"), *length, "m")?;
                PenaltyKind::Volume
            }
            ShapeSpec::Mesh { path, scale } => {
                if path.trim().is_empty() {
                    return Err(Error::invalid(
                        format!("{field}.shape.path"),
                        "empty: give the STL file's path",
                    ));
                }
                if let Some(s) = scale {
                    positive(&format!("{field}.shape.scale"), *s, "m per file unit")?;
                }
                PenaltyKind::Volume
            }
        };
        if t.penalty != wanted {
            let why = match wanted {
                PenaltyKind::Nodes => "a plate takes penalty = \"nodes\"",
                PenaltyKind::Distance => {
                    "a point tool takes penalty = \"distance\" (it has no volume)"
                }
                PenaltyKind::Volume => {
                    "a solid tool takes penalty = \"volume\"; for the distance penalty use \
                     shape = { kind = \"point\" }"
                }
            };
            return Err(Error::invalid(
                format!("{field}.penalty"),
                format!(
                    "{:?} does not fit shape {:?}: {why}",
                    t.penalty,
                    t.shape.kind()
                ),
            ));
        }
        match (t.penalty, t.voxel) {
            (PenaltyKind::Volume, None) => {
                return Err(Error::invalid(
                    format!("{field}.voxel"),
                    "the volume penalty needs a voxel edge in m, e.g. voxel = 0.0005",
                ));
            }
            (PenaltyKind::Volume, Some(v)) => positive(&format!("{field}.voxel"), v, "m")?,
            (_, Some(_)) => {
                return Err(Error::invalid(
                    format!("{field}.voxel"),
                    "only volume-penalty tools take a voxel edge",
                ));
            }
            (_, None) => {}
        }
        if t.penalty != PenaltyKind::Nodes && self.object.divisions.contains(&0) {
            return Err(Error::invalid(
                format!("{field}.penalty"),
                "distance and volume penalties need a solid lattice (every axis with \
                 divisions > 0)",
            ));
        }
        if let Some(rows) = &t.orientation {
            let f = format!("{field}.orientation");
            if t.penalty == PenaltyKind::Nodes {
                return Err(Error::invalid(
                    f,
                    "a plate is oriented by its normal; orientation is for the other shapes",
                ));
            }
            let as_keys: Vec<[f64; 4]> = rows.iter().map(|r| [r[0], r[1], r[2], r[3]]).collect();
            keyframes(&f, &as_keys)?;
            for (i, r) in rows.iter().enumerate() {
                finite(&format!("{f}[{i}]"), r[4])?;
                let n = (r[1] * r[1] + r[2] * r[2] + r[3] * r[3] + r[4] * r[4]).sqrt();
                if n < 1e-12 {
                    return Err(Error::invalid(
                        format!("{f}[{i}]"),
                        "the quaternion [w, x, y, z] has zero length",
                    ));
                }
            }
        }
        Ok(())
    }

    fn validate_material(&self) -> Result<()> {
        let m = &self.material;
        let per_link = [m.k, m.c1, m.c2];
        let moduli = [m.young, m.eta1, m.eta2];
        let any_link = per_link.iter().any(Option::is_some);
        let any_mod = moduli.iter().any(Option::is_some);
        let (names, values, units) = match (any_link, any_mod) {
            (true, true) => {
                return Err(Error::invalid(
                    "material",
                    "give either per-link k, c1, c2 or moduli young, eta1, eta2, not both",
                ));
            }
            (false, false) => {
                return Err(Error::invalid(
                    "material",
                    "no parameters: give k, c1, c2 (per link) or young, eta1, eta2 (moduli)",
                ));
            }
            (true, false) => (["k", "c1", "c2"], per_link, ["N/m", "N*s/m", "N*s/m"]),
            (false, true) => (["young", "eta1", "eta2"], moduli, ["Pa", "Pa*s", "Pa*s"]),
        };
        let mut vals = [0.0; 3];
        for i in 0..3 {
            let field = format!("material.{}", names[i]);
            let v = values[i].ok_or_else(|| {
                Error::invalid(
                    &field,
                    format!("missing (the material needs all of {names:?})"),
                )
            })?;
            non_negative(&field, v, units[i])?;
            at_most(
                &field,
                v,
                MAX_COEFFICIENT,
                units[i],
                "far past any material",
            )?;
            vals[i] = v;
        }
        if vals[1] + vals[2] <= 0.0 {
            return Err(Error::invalid(
                format!("material.{} + material.{}", names[1], names[2]),
                "must be positive: equation (3) divides by c1 + c2",
            ));
        }
        for (name, v, unit) in [
            ("bulk", m.bulk, "Pa"),
            ("bulk_viscosity", m.bulk_viscosity, "Pa*s"),
        ] {
            if let Some(v) = v {
                let field = format!("material.{name}");
                non_negative(&field, v, unit)?;
                if self.object.divisions.contains(&0) {
                    return Err(Error::invalid(
                        field,
                        "the volume term acts on the lattice's cells and needs a 3D lattice \
                         (every axis with divisions > 0)",
                    ));
                }
            }
        }
        if any_mod && self.object.divisions.contains(&0) {
            return Err(Error::invalid(
                "material.young",
                "moduli need a 3D lattice (every axis with divisions > 0); give per-link \
                 k, c1, c2 for a flat or line lattice",
            ));
        }
        Ok(())
    }
}

/// A number for a message: as written for ordinary magnitudes, with an exponent for tiny
/// or huge ones (never 300 digits).
pub fn num(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    // Six significant digits: 4.800000000000001 is 4.8, 16.666666666666668 is 16.6667.
    let r: f64 = format!("{v:.5e}").parse().unwrap_or(v);
    if (1e-4..1e15).contains(&r.abs()) {
        format!("{r}")
    } else {
        format!("{r:e}")
    }
}

fn finite(field: &str, v: f64) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            format!("{} is not a finite number", num(v)),
        ))
    }
}

fn positive(field: &str, v: f64, unit: &str) -> Result<()> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            format!("{} {unit} is not allowed: must be positive", num(v)),
        ))
    }
}

/// A friction setting: a finite coefficient >= 0 or `"stick"`.
fn friction(field: &str, f: Option<&super::FrictionSpec>) -> Result<()> {
    match f {
        None => Ok(()),
        Some(super::FrictionSpec::Coulomb(c)) => non_negative(field, *c, "(a coefficient)"),
        Some(super::FrictionSpec::Named(s)) if s == "stick" => Ok(()),
        Some(super::FrictionSpec::Named(s)) => Err(Error::invalid(
            field,
            format!("{s:?}: give a friction coefficient (a number >= 0) or \"stick\""),
        )),
    }
}

fn non_negative(field: &str, v: f64, unit: &str) -> Result<()> {
    finite(field, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            format!("{} {unit} is negative: must be zero or positive", num(v)),
        ))
    }
}

fn unit_normal(field: &str, n: [f64; 3]) -> Result<()> {
    for v in n {
        finite(field, v)?;
    }
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    if len < 1e-12 {
        return Err(Error::invalid(field, "the normal has zero length"));
    }
    Ok(())
}

fn unique_name<'a>(names: &mut Vec<&'a str>, name: &'a str, field: &str) -> Result<()> {
    if name.is_empty()
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        return Err(Error::invalid(
            format!("{field}.name"),
            format!(
                "{name:?}: names must be non-empty and use only ASCII letters and digits, _ \
                 and -"
            ),
        ));
    }
    if names.contains(&name) {
        return Err(Error::invalid(
            format!("{field}.name"),
            format!("{name:?} is used twice (tool and constraint names must be unique)"),
        ));
    }
    names.push(name);
    Ok(())
}

fn validate_selector(sel: &NodeSelector, nodes: u64, field: &str) -> Result<()> {
    match sel {
        NodeSelector::Named(s) => {
            if !matches!(s.as_str(), "all" | "-x" | "+x" | "-y" | "+y" | "-z" | "+z") {
                return Err(Error::invalid(
                    field,
                    format!(
                        "{s:?} is not a node set: use \"-x\", \"+x\", \"-y\", \"+y\", \"-z\", \"+z\", \"all\" or a list of indices"
                    ),
                ));
            }
        }
        NodeSelector::Indices(ix) => {
            if ix.is_empty() {
                return Err(Error::invalid(field, "the list of node indices is empty"));
            }
            if let Some(bad) = ix.iter().find(|&&i| i >= nodes) {
                return Err(Error::invalid(
                    field,
                    format!(
                        "node index {bad} is out of range: the lattice has {nodes} nodes (0..{})",
                        nodes - 1
                    ),
                ));
            }
        }
    }
    Ok(())
}

fn keyframes(field: &str, rows: &[[f64; 4]]) -> Result<()> {
    if rows.is_empty() {
        return Err(Error::invalid(
            field,
            "needs at least one keyframe [t, x, y, z]",
        ));
    }
    for (i, r) in rows.iter().enumerate() {
        for v in r {
            finite(&format!("{field}[{i}]"), *v)?;
        }
        for v in &r[1..] {
            at_most(
                &format!("{field}[{i}]"),
                v.abs(),
                MAX_POSITION_M,
                "m in magnitude",
                "a tool's path on a workbench",
            )?;
        }
        if r[0] < 0.0 {
            return Err(Error::invalid(
                format!("{field}[{i}]"),
                format!("time {} s is negative", num(r[0])),
            ));
        }
        if i > 0 && r[0] <= rows[i - 1][0] {
            return Err(Error::invalid(
                format!("{field}[{i}]"),
                format!(
                    "keyframes out of order: t = {} s does not come after t = {} s",
                    num(r[0]),
                    num(rows[i - 1][0])
                ),
            ));
        }
    }
    Ok(())
}
