//! The three-element link law (PAPER.md equations 1-3).
//!
//! State is the Voigt part's extension `x = l_v - L` (m), where `L` is the link's natural
//! length. With `dl/dt` taken constant over a step of `h` seconds, equation (3)
//!
//! ```text
//! dx/dt = ( -K x + C2 dl/dt ) / (C1 + C2)
//! ```
//!
//! is linear with constant coefficients, so it is advanced exactly:
//! `x(h) = exp(-a h) x + phi b` with `a = K / (C1 + C2)`, `b = C2 dl/dt / (C1 + C2)` and
//! `phi = (1 - exp(-a h)) / a` (`= h` when `K = 0`). The update is unconditionally stable
//! on its own. The tension (positive when the link pulls its ends together) is
//! equations (1) = (2) with `dl_v/dt` eliminated:
//! `T = ( C1 C2 dl/dt + C2 K x ) / (C1 + C2)`.

/// Per-link three-element parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkParams {
    /// Voigt spring, N/m.
    pub k: f64,
    /// Voigt (parallel) damper, N*s/m.
    pub c1: f64,
    /// Series damper, N*s/m.
    pub c2: f64,
}

impl LinkParams {
    /// `a = K / (C1 + C2)`, 1/s: the Voigt part's relaxation rate.
    pub fn rate_per_s(&self) -> f64 {
        self.k / (self.c1 + self.c2)
    }

    /// Effective instantaneous damping of a link, `C1 C2 / (C1 + C2)`, N*s/m.
    pub fn damping_n_s_per_m(&self) -> f64 {
        self.c1 * self.c2 / (self.c1 + self.c2)
    }
}

/// The per-step coefficients of the link law for one parameter set and step `h` (s),
/// computed once so that the per-link work is a handful of multiply-adds (the
/// exponential is the same for every link of a uniform material).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkCoeffs {
    /// `C1 C2 / (C1 + C2)`, N*s/m: tension per unit length rate.
    pub t_rate: f64,
    /// `C2 K / (C1 + C2)`, N/m: tension per unit Voigt extension.
    pub t_ext: f64,
    /// `phi * C2 / (C1 + C2)`, s: Voigt extension gained per unit length rate.
    pub x_rate: f64,
    /// `1 - phi * K / (C1 + C2) = exp(-a h)`: Voigt extension kept over the step.
    pub x_keep: f64,
    /// `1 - exp(-a h) = -expm1(-a h)`: the fraction of the Voigt extension lost over the
    /// step, computed without cancellation. The update is written `x - x_loss x + ...`:
    /// in f32 (the GPU) `x_keep` would hold only the first digits of the loss once `a h`
    /// is small, which is what fine steps (`substeps = "auto"`) make it.
    pub x_loss: f64,
}

impl LinkCoeffs {
    /// Coefficients for parameters `p` and step `h_s` (s).
    pub fn new(p: &LinkParams, h_s: f64) -> LinkCoeffs {
        let inv = 1.0 / (p.c1 + p.c2);
        let a = p.k * inv;
        let phi = if a > 0.0 {
            -(-a * h_s).exp_m1() / a
        } else {
            h_s
        };
        LinkCoeffs {
            t_rate: p.c1 * p.c2 * inv,
            t_ext: p.c2 * p.k * inv,
            x_rate: phi * p.c2 * inv,
            x_keep: (-a * h_s).exp(),
            x_loss: -(-a * h_s).exp_m1(),
        }
    }

    /// Backward Euler's tension per unit length rate, N*s/m: with the length rate `r` held
    /// over the step, the tension at its end is `(t_rate + t_ext x_rate) r + t_ext x_keep x`,
    /// so this is the damping the implicit system sees. It stays below `C2` however stiff
    /// the spring or long the step (the exact update saturates).
    pub fn implicit_damping_n_s_per_m(&self) -> f64 {
        self.t_rate + self.t_ext * self.x_rate
    }

    /// One link's step: given the Voigt extension `x_m` (m) at the start of the step and
    /// the rate of change of the link's length `ldot_m_s` (m/s, held constant over the
    /// step), returns `(tension_n, x_next_m)`: the tension at the start of the step (N,
    /// positive pulls the ends together) and the exact Voigt extension after the step.
    #[inline]
    pub fn step(&self, x_m: f64, ldot_m_s: f64) -> (f64, f64) {
        (
            self.t_rate * ldot_m_s + self.t_ext * x_m,
            x_m - self.x_loss * x_m + self.x_rate * ldot_m_s,
        )
    }
}

/// [`LinkCoeffs::step`] for a single use: parameters `p`, Voigt extension `x_m` (m),
/// length rate `ldot_m_s` (m/s) over a step of `h_s` (s). Returns `(tension_n, x_next_m)`.
pub fn three_element_step(p: &LinkParams, x_m: f64, ldot_m_s: f64, h_s: f64) -> (f64, f64) {
    LinkCoeffs::new(p, h_s).step(x_m, ldot_m_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relaxation_is_exact_exponential() {
        let p = LinkParams {
            k: 40.0,
            c1: 2.0,
            c2: 30.0,
        };
        let (t, x) = three_element_step(&p, 0.01, 0.0, 0.5);
        assert!((t - 30.0 * 40.0 * 0.01 / 32.0).abs() < 1e-15);
        let exact = 0.01 * (-40.0f64 / 32.0 * 0.5).exp();
        assert!((x - exact).abs() < 1e-17);
    }

    #[test]
    fn zero_stiffness_is_pure_damper_flow() {
        let p = LinkParams {
            k: 0.0,
            c1: 1.0,
            c2: 3.0,
        };
        let (t, x) = three_element_step(&p, 0.0, 2.0, 0.1);
        assert!((t - 1.5).abs() < 1e-15);
        assert!((x - 0.15).abs() < 1e-15);
    }
}
