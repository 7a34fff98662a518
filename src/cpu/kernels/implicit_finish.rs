//! CPU twin of `shaders/implicit_finish.wgsl`.

use super::implicit_common::{Implicit, scale};
use crate::cpu::{Bounds, CpuStepper, add};

impl CpuStepper {
    /// `implicit_finish.wgsl`: `v += dv; u += h v` (constrained nodes are then set to their
    /// prescribed state by the caller).
    pub(crate) fn implicit_finish(&mut self, im: &Implicit) {
        let h = self.model.h_s;
        let mut b = Bounds::EMPTY;
        for (i, dv) in im.x.iter().enumerate() {
            let v = add(self.vel.get(i), *dv);
            let u = add(self.disp.get(i), scale(v, h));
            self.vel.set(i, v);
            self.disp.set(i, u);
            b.add(add(self.model.lattice.rest_m[i], u));
        }
        self.contact.object_bounds = b;
    }
}
