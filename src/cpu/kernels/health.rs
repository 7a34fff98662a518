//! CPU twin of `shaders/health.wgsl`: the largest displacement and speed over the nodes,
//! a non-finite value counting as infinite (`finite_or_big`).

use crate::cpu::CpuStepper;

/// `x`, or infinity when it is not finite (the GPU writes its largest float instead).
#[inline]
pub(crate) fn finite_or_big(x: f64) -> f64 {
    if x.is_finite() { x } else { f64::INFINITY }
}

impl CpuStepper {
    /// Largest displacement (m) and speed (m/s) over the nodes; infinite if any is not
    /// finite.
    pub(crate) fn health(&self) -> (f64, f64) {
        let mut worst = (0.0f64, 0.0f64);
        for i in 0..self.mass_kg.len() {
            let (u, v) = (self.disp.get(i), self.vel.get(i));
            let u2 = u[0] * u[0] + u[1] * u[1] + u[2] * u[2];
            let v2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
            worst = (
                worst.0.max(finite_or_big(u2)),
                worst.1.max(finite_or_big(v2)),
            );
        }
        (worst.0.sqrt(), worst.1.sqrt())
    }
}
