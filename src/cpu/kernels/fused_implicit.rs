//! CPU twin of `shaders/fused_implicit.wgsl`: a run of unsampled implicit steps, each its
//! links and cells, then the implicit step (`implicit_links`, `implicit_rhs`, the
//! conjugate-gradient solve until it converges, `implicit_finish`), one after another. On
//! the GPU one dispatch runs them all and, unlike the per-phase path, stops each solve at
//! its convergence; the CPU's solve (`cg.rs`) always stops there.

use crate::cpu::CpuStepper;
use crate::error::Result;

impl CpuStepper {
    /// `steps` unsampled implicit steps in order (the fused kernel's loop over a batch).
    pub(crate) fn fused_implicit(&mut self, steps: u64) -> Result<()> {
        debug_assert!(self.implicit.is_some());
        for _ in 0..steps {
            self.step_once(false)?;
        }
        Ok(())
    }
}
