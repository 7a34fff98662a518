//! CPU twin of `shaders/fused.wgsl`: a run of unsampled explicit steps, each its links
//! and cells, then its nodes, one after another. The GPU fuses them to save dispatches
//! (one per batch instead of two or three per step); the CPU has none to save, but
//! [`CpuStepper::advance`](crate::Stepper::advance) runs its steps through here between
//! health checks, so the two schedules read alike. `fused_implicit.rs` is the implicit
//! integrator's.

use crate::cpu::CpuStepper;
use crate::error::Result;

impl CpuStepper {
    /// `steps` unsampled steps in order (the fused kernel's loop over a batch).
    pub(crate) fn fused(&mut self, steps: u64) -> Result<()> {
        if self.implicit.is_some() {
            return self.fused_implicit(steps);
        }
        for _ in 0..steps {
            self.step_once(false)?;
        }
        Ok(())
    }
}
