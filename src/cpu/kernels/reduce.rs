//! CPU twin of `shaders/reduce.wgsl`: a sampled step's results gathered into one
//! [`Sample`] (tool forces and penetrations in scene tool order, constraint reactions,
//! health), checked against the divergence limits and queued. The GPU reduces per output
//! slot in a fixed order; the CPU sums in the same fixed order as it goes
//! (`CpuStepper::sample_nodes`), so `combine` is plain addition
//! or a maximum, in line.

use crate::cpu::CpuStepper;
use crate::error::Result;
use crate::model::ToolSlot;
use crate::stepper::{Sample, Stepper};

impl CpuStepper {
    /// The sample at the current time (the link planes hold its forces), queued.
    pub(crate) fn reduce(&mut self) -> Result<()> {
        let (plate_force, constraint_force_n) = self.sample_nodes();
        let mut s = Sample {
            time_s: self.time_s(),
            step: self.step,
            constraint_force_n,
            ..Sample::default()
        };
        for slot in &self.model.tool_slots {
            let (f, pen, point, torque) = match *slot {
                ToolSlot::Plate(i) => (plate_force[i].0, plate_force[i].1, None, [0.0; 3]),
                ToolSlot::Contact(i) => {
                    let r = &self.contact.results[i];
                    (
                        (-r.force_on_object_n).to_array(),
                        r.penetration,
                        r.point_m.map(|p| p.to_array()),
                        r.torque_on_tool_n_m.to_array(),
                    )
                }
            };
            s.tool_force_n.push(f);
            s.tool_penetration.push(pen);
            s.tool_point_m.push(point);
            s.tool_torque_n_m.push(torque);
        }
        (s.max_displacement_m, s.max_speed_m_s) = self.health();
        self.limits.check(&s)?;
        self.latest = Some(s.clone());
        self.pending.push_back(s);
        Ok(())
    }
}
