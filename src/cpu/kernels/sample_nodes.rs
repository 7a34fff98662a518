//! CPU twin of `shaders/sample_nodes.wgsl`: at a sample time, each plate's penalty on
//! every surface node (`plate_on`) and each constraint's reaction on its nodes (the force
//! the rest of the lattice puts on them), summed in ascending node order as `reduce.wgsl`
//! sums the GPU's entries.

use super::common::plane_penalty;
use crate::cpu::{CpuStepper, Vec3, add};
use crate::model::weights::share;

impl CpuStepper {
    /// Plate `t`'s penalty on node `i` at `pos` (m) moving at `v` (m/s), scaled by the
    /// node's share of its face, with its friction (the anchor unchanged): the force on
    /// the node (N) and its depth (m), when it is past the plate.
    pub(crate) fn plate_on(&self, t: usize, i: usize, pos: Vec3, v: Vec3) -> Option<(Vec3, f64)> {
        if self.anchors.is_empty() {
            let p = &self.model.plates[t];
            let w = share(self.model.lattice.node_mask[i], p.share_bits);
            let (pos_t, vel_t) = (self.tool_pos_m[t], self.tool_vel_m_s[t]);
            return plane_penalty(p.normal, pos_t, vel_t, pos, v, p.lambda * w, p.mu * w);
        }
        let ctx = self.node_ctx();
        let a = ctx.anchors_of(i).get(t).copied().unwrap_or([0.0; 4]);
        let (fp, ft, depth, _) = ctx.plane_contact(t, self.model.lattice.node_mask[i], pos, v, a);
        (depth > 0.0).then_some((add(fp, ft), depth))
    }

    /// Per plate the force on the tool (N) and the deepest node (m); per constraint the
    /// reaction on its nodes (N). The link planes must hold the forces at this time.
    pub(crate) fn sample_nodes(&self) -> (Vec<(Vec3, f64)>, Vec<Vec3>) {
        let lat = &self.model.lattice;
        let mut plate_force = Vec::with_capacity(self.model.plates.len());
        for ti in 0..self.model.plates.len() {
            let mut total = [0.0; 3];
            let mut deepest = 0.0f64;
            for &n in &lat.surface {
                let i = n as usize;
                let pos = add(lat.rest_m[i], self.disp.get(i));
                if let Some((f, depth)) = self.plate_on(ti, i, pos, self.vel.get(i)) {
                    total = add(total, f);
                    deepest = deepest.max(depth);
                }
            }
            plate_force.push(([-total[0], -total[1], -total[2]], deepest));
        }
        let ctx = self.node_ctx();
        let constraint_force = self
            .model
            .constraints
            .iter()
            .map(|c| {
                let mut f = [0.0; 3];
                for &n in &c.nodes {
                    let i = n as usize;
                    f = add(f, ctx.node_force(i, self.disp.get(i), self.vel.get(i)));
                }
                f
            })
            .collect();
        (plate_force, constraint_force)
    }
}
