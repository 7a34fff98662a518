//! Analytic solutions of the three-element link.

mod common;

use common::{scene, stepper};
use rheotouch::Stepper;

const K: f64 = 40.0;
const C1: f64 = 2.0;
const C2: f64 = 30.0;

/// A link's K (N/m), C1 and C2 (N*s/m).
struct LinkLaw {
    k: f64,
    c1: f64,
    c2: f64,
}

/// One 10 cm link along x of 2 g, node 0 fixed, node 1 moved `travel_m` (m) over `ramp_s`
/// (s) and then held; step `dt_s`, run `end_s`, sampled every `every_s` (s).
fn single_link(
    law: LinkLaw,
    ramp_s: f64,
    travel_m: f64,
    dt_s: f64,
    end_s: f64,
    every_s: f64,
) -> rheotouch::Scene {
    let LinkLaw { k, c1, c2 } = law;
    scene(&format!(
        r#"
        [object]
        size = [0.1, 0.0, 0.0]
        divisions = [1, 0, 0]
        mass = 0.002
        [material]
        k = {k}
        c1 = {c1}
        c2 = {c2}
        [[constraint]]
        name = "anchor"
        nodes = [0]
        kind = "fixed"
        [[constraint]]
        name = "grip"
        nodes = [1]
        kind = "moving"
        keyframes = [[0.0, 0.0, 0.0, 0.0], [{ramp_s}, {travel_m}, 0.0, 0.0]]
        [simulation]
        dt = {dt_s:e}
        duration = {end_s}
        [output]
        every = {every_s}
        "#
    ))
}

/// One link along x, node 0 fixed, node 1 driven: ramp at `V` m/s for 1 s, then held.
/// Equation (3) with `dl/dt = V` from `x(0) = 0`:
/// `x(t) = (C2 V / K) (1 - exp(-a t))`, `a = K / (C1 + C2)`; while held
/// `x(t) = x(1) exp(-a (t - 1))`. The tension is `T = (C1 C2 dl/dt + C2 K x) / (C1 + C2)`.
#[test]
fn ramp_hold_matches_closed_form_to_1e9() {
    const V: f64 = 0.02;
    let s = single_link(
        LinkLaw {
            k: K,
            c1: C1,
            c2: C2,
        },
        1.0,
        V,
        1e-3,
        3.0,
        1e-2,
    );
    let mut st = stepper(&s);
    let a = K / (C1 + C2);
    let x1 = C2 * V / K * (1.0 - (-a).exp());
    let mut worst = 0.0f64;
    for k in 0..=300u64 {
        let t = k as f64 * 0.01;
        // Samples are left-continuous in dl/dt (symplectic Euler's velocity at t_n is the
        // one of the step that ended there): at t = 0 the grip has not moved yet, at t = 1
        // it has just arrived.
        let (ldot, x) = if t == 0.0 {
            (0.0, 0.0)
        } else if t <= 1.0 + 1e-12 {
            (V, C2 * V / K * (1.0 - (-a * t).exp()))
        } else {
            (0.0, x1 * (-a * (t - 1.0)).exp())
        };
        let tension = (C1 * C2 * ldot + C2 * K * x) / (C1 + C2);
        let smp = st.sample().unwrap();
        // The object pulls the grip back (-x) and the anchor forward (+x).
        let grip = smp.constraint_force_n[1][0];
        let anchor = smp.constraint_force_n[0][0];
        let rel =
            ((grip + tension).abs()).max((anchor - tension).abs()) / tension.abs().max(1e-300);
        worst = worst.max(rel);
        assert!(
            rel < 1e-9 || (t == 0.0 && grip == 0.0 && anchor == 0.0),
            "t = {t}: force {grip} vs exact {}, relative error {rel:e}",
            -tension
        );
        let lv = st.voigt_extensions_m()[0];
        assert!(
            (lv - x).abs() <= 1e-9 * x.abs().max(1e-12),
            "t = {t}: l_v - L = {lv} vs {x}"
        );
        if k < 300 {
            st.advance(10).unwrap();
        }
    }
    eprintln!("ramp-hold: worst relative force error {worst:e}");
}

/// 3x3 matrix exponential by scaling and squaring with a 30-term Taylor series: accurate
/// to rounding for the small, well-conditioned matrices here.
fn expm(a: [[f64; 3]; 3], t: f64) -> [[f64; 3]; 3] {
    let norm: f64 = a
        .iter()
        .map(|r| r.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max)
        * t;
    let squarings = (norm.max(1.0).log2().ceil() as i32 + 4).max(0);
    let scale = t / 2f64.powi(squarings);
    let m: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| a[i][j] * scale));
    let mul = |x: &[[f64; 3]; 3], y: &[[f64; 3]; 3]| -> [[f64; 3]; 3] {
        std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| x[i][k] * y[k][j]).sum()))
    };
    let mut result = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let mut term = result;
    for n in 1..30 {
        term = mul(&term, &m);
        term = term.map(|r| r.map(|v| v / n as f64));
        for i in 0..3 {
            for j in 0..3 {
                result[i][j] += term[i][j];
            }
        }
    }
    for _ in 0..squarings {
        result = mul(&result, &result);
    }
    result
}

/// Max displacement error of a released link over 0..1 s at step `h`, against the exact
/// solution of the linear system `y = (s, v, x)`:
/// `s' = v`, `m v' = -(C1 C2 v + C2 K x) / (C1 + C2)`, `x' = (-K x + C2 v) / (C1 + C2)`.
fn release_error(h: f64) -> f64 {
    let (k, c1, c2, m) = (40.0, 0.5, 2.0, 0.01);
    let s = scene(&format!(
        r#"
        [object]
        size = [0.1, 0.0, 0.0]
        divisions = [1, 0, 0]
        mass = {}
        [material]
        k = {k}
        c1 = {c1}
        c2 = {c2}
        [[constraint]]
        name = "anchor"
        nodes = [0]
        kind = "fixed"
        [simulation]
        dt = {h:e}
        duration = 1.0
        "#,
        2.0 * m
    ));
    let mut st = stepper(&s);
    let s0 = 0.005;
    // Released from a held stretch carried by the Voigt part: x(0) = s(0), at rest.
    st.set_state(&[[0.0; 3], [s0, 0.0, 0.0]], &[[0.0; 3]; 2], &[s0, 0.0])
        .unwrap();
    let inv = 1.0 / (c1 + c2);
    let a = [
        [0.0, 1.0, 0.0],
        [0.0, -c1 * c2 * inv / m, -c2 * k * inv / m],
        [0.0, c2 * inv, -k * inv],
    ];
    let per = (0.01 / h).round() as u64;
    let mut worst = 0.0f64;
    for j in 1..=100 {
        st.advance(per).unwrap();
        let t = j as f64 * 0.01;
        let e = expm(a, t);
        let exact = e[0][0] * s0 + e[0][2] * s0;
        worst = worst.max((st.displacements_m()[1][0] - exact).abs());
    }
    worst
}

#[test]
fn released_link_matches_exact_solution_at_first_order() {
    let hs = [1e-3, 5e-4, 2.5e-4, 1.25e-4];
    let errs: Vec<f64> = hs.iter().map(|&h| release_error(h)).collect();
    eprintln!("released link: max |s - s_exact| (m) at dt {hs:?}: {errs:?}");
    // Small against the 5 mm stretch...
    assert!(errs[3] < 2e-5 * 5.0, "finest error {:e}", errs[3]);
    // ...and first order: halving dt halves the error.
    for w in errs.windows(2) {
        let order = (w[0] / w[1]).log2();
        assert!(
            (0.85..1.15).contains(&order),
            "observed order {order:.3} from {errs:?}"
        );
    }
}

/// The GPU's Voigt decay at small steps (f32). A single link ramped then held, against the
/// closed form, at dt = 1e-5 s and 1e-6 s, where `exp(-a h)` is within 1e-5 and 1e-6 of 1:
/// passed as f32 it would keep only the first digits of the loss `1 - exp(-a h)` (for the
/// relaxation rates here, 4.4e-4 and 3.7e-3 of it, the worst that f32 rounding gives near
/// these rates, which over one relaxation time is that much of the force). The kernels get
/// `-expm1(-a h)` instead, so the loss keeps f32's relative precision.
#[test]
fn gpu_voigt_decay_holds_its_digits_at_small_steps() {
    let Some(ctx) = common::gpu() else {
        return;
    };
    const V: f64 = 0.02;
    const K: f64 = 40.0;
    const C1: f64 = 0.5;
    // (step s, relaxation rate a 1/s, ramp s, end s): about 30 000 and 150 000 steps.
    for (dt, a, ramp, end) in [(1e-5, 6.5, 0.05, 0.3), (1e-6, 7.0, 0.02, 0.15)] {
        let c2 = K / a - C1;
        let s = single_link(LinkLaw { k: K, c1: C1, c2 }, ramp, V * ramp, dt, end, 1e-3);
        let model = rheotouch::Model::from_scene(&s).unwrap();
        let mut st = rheotouch::gpu::GpuStepper::new(ctx.clone(), model).unwrap();
        let (samples, _) = rheotouch::run::record_samples(&s, &mut st).unwrap();
        let x_ramp = c2 * V / K * (1.0 - (-a * ramp).exp());
        let peak = (C1 * c2 * V + c2 * K * x_ramp) / (C1 + c2);
        let mut worst = 0.0f64;
        for smp in &samples {
            let t = smp.time_s;
            let (ldot, x) = if t == 0.0 {
                (0.0, 0.0)
            } else if t <= ramp + 1e-12 {
                (V, c2 * V / K * (1.0 - (-a * t).exp()))
            } else {
                (0.0, x_ramp * (-a * (t - ramp)).exp())
            };
            let tension = (C1 * c2 * ldot + c2 * K * x) / (C1 + c2);
            worst = worst.max((smp.constraint_force_n[1][0] + tension).abs() / peak);
        }
        eprintln!("dt {dt:e}: worst force error {worst:.2e} of the peak {peak:.4} N");
        assert!(worst < 1e-4, "dt {dt:e}: {worst:.2e} of the peak");
    }
}
