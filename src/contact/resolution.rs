//! Whether a volume tool's voxels resolved its overlap.
//!
//! The volume penalty's `p` is the overlap counted in voxels, each with its occupancy ramp
//! across the surface. That is continuous in the tool's depth, but only as fine as the
//! voxels: where the whole overlap is a couple of voxels' worth (a stiff `lambda` keeps it
//! small: `V = F / lambda`), a voxel entering a surface cell or leaving one moves `V` by a
//! visible part of itself, and the force steps with it. On the default block refined to
//! 20 x 10 x 14, a 5 mm sphere pressed 3 mm at `lambda = 1e9 N/m^3` with 0.5 mm voxels (an
//! overlap of 2.0 voxels at its peak) jumps by 21 % of its peak between two 1 ms samples
//! while loading; with 0.25 mm voxels (14.6 voxels) or at `lambda = 1e8` (17.7 voxels) the
//! largest jump is 0.17 % and 0.14 % (docs/contact.md). [`MIN_OVERLAP_VOXELS`] is the rule drawn from that.

use crate::model::{ContactKind, Model, ToolSlot};

/// Voxels' worth of overlap a volume tool should reach at its peak for its force to be
/// smooth.
pub const MIN_OVERLAP_VOXELS: f64 = 10.0;

/// A volume tool whose overlap at its peak was under [`MIN_OVERLAP_VOXELS`] voxels.
#[derive(Debug, Clone, PartialEq)]
pub struct UnderResolved {
    /// The tool's name.
    pub tool: String,
    /// Its largest overlap over the run, m^3.
    pub peak_overlap_m3: f64,
    /// Its voxel edge, m.
    pub voxel_m: f64,
    /// Its stiffness, N/m^3.
    pub lambda_n_m3: f64,
}

impl UnderResolved {
    /// The peak overlap in voxels.
    pub fn voxels(&self) -> f64 {
        self.peak_overlap_m3 / self.voxel_m.powi(3)
    }

    /// The voxel edge at which the same overlap is [`MIN_OVERLAP_VOXELS`] voxels, m.
    pub fn voxel_for_overlap_m(&self) -> f64 {
        (self.peak_overlap_m3 / MIN_OVERLAP_VOXELS).cbrt()
    }

    /// The stiffness at which the same force needs [`MIN_OVERLAP_VOXELS`] voxels of
    /// overlap (`V = F / lambda`, the damping aside), N/m^3.
    pub fn lambda_for_voxels_n_m3(&self) -> f64 {
        self.lambda_n_m3 * self.voxels() / MIN_OVERLAP_VOXELS
    }

    /// A warning that names the tool, the measure and both remedies.
    pub fn message(&self) -> String {
        format!(
            "tool {}'s overlap reached only {:.1} voxels at its peak ({:.3e} m^3 of {:.3e} m \
             voxels): its force can step as voxels cross between surface cells (chatter); use voxel <= \
             {:.2e} m or lambda <= {:.2e} N/m^3 for at least {MIN_OVERLAP_VOXELS} voxels",
            self.tool,
            self.voxels(),
            self.peak_overlap_m3,
            self.voxel_m,
            self.voxel_for_overlap_m(),
            self.lambda_for_voxels_n_m3()
        )
    }
}

/// The volume tools that touched (a nonzero peak overlap) with fewer than
/// [`MIN_OVERLAP_VOXELS`] voxels of it; `peak_penetration` is per tool in the model's tool
/// order (m^3 for volume tools).
pub fn under_resolved(model: &Model, peak_penetration: &[f64]) -> Vec<UnderResolved> {
    model
        .tool_slots
        .iter()
        .zip(peak_penetration)
        .filter_map(|(slot, &v)| {
            let ToolSlot::Contact(k) = *slot else {
                return None;
            };
            let t = &model.contact_tools[k];
            let ContactKind::Volume(vox) = &t.kind else {
                return None;
            };
            let u = UnderResolved {
                tool: t.name.clone(),
                peak_overlap_m3: v,
                voxel_m: vox.voxel_m,
                lambda_n_m3: t.lambda,
            };
            (v > 0.0 && u.voxels() < MIN_OVERLAP_VOXELS).then_some(u)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The remedies meet the rule exactly: the suggested voxel makes the same overlap
    /// ten voxels, the suggested stiffness makes the same force ten voxels of overlap.
    #[test]
    fn the_remedies_give_the_minimum_overlap() {
        let u = UnderResolved {
            tool: "sphere".into(),
            peak_overlap_m3: 2.2e-10,
            voxel_m: 5e-4,
            lambda_n_m3: 1e9,
        };
        assert!((u.voxels() - 1.76).abs() < 1e-12);
        let v = u.voxel_for_overlap_m();
        assert!((u.peak_overlap_m3 / v.powi(3) - MIN_OVERLAP_VOXELS).abs() < 1e-9);
        let force = u.lambda_n_m3 * u.peak_overlap_m3;
        let overlap = force / u.lambda_for_voxels_n_m3();
        assert!((overlap / u.voxel_m.powi(3) - MIN_OVERLAP_VOXELS).abs() < 1e-9);
        let m = u.message();
        assert!(m.contains("tool sphere") && m.contains("1.8 voxels"), "{m}");
    }
}
