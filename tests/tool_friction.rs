//! Friction of the solid tools (`friction = mu_c` or `"stick"` on a distance or volume
//! tool; src/cpu/kernels/contact_force.rs `tool_friction`): a block held between two
//! tools against gravity stays where `2 mu_c F_n > m g`, and slides with `a = g - 2 mu_c
//! F_n / m` below it, `F_n` each tool's normal force; while sliding, each tool's friction
//! lies on the Coulomb cone. Both tool kinds, both integrators.

mod common;

use common::{grip_scene, stepper};
use rheotouch::{CpuStepper, Stepper};

/// Gravity, m/s^2.
const G: f64 = 9.81;
/// The block's mass, kg.
const MASS: f64 = 0.05;

/// The centre of mass's z position (m) and velocity (m/s).
fn com_z(st: &mut CpuStepper) -> (f64, f64) {
    let m = st.model().lattice.mass_kg.clone();
    let total: f64 = m.iter().sum();
    let pos = st.positions_m().unwrap();
    let z = pos.iter().zip(&m).map(|(p, mi)| p[2] * mi).sum::<f64>() / total;
    (z, st.momentum_kg_m_s()[2] / total)
}

fn run_until(st: &mut CpuStepper, t_s: f64) {
    let steps = ((t_s - st.time_s()) / st.step_s()).round() as u64;
    st.advance(steps).unwrap();
}

/// The mean z position of the left face's nodes under the tool (rest x = 0, y and z
/// within the tool's footprint), m.
fn held_face_z(st: &mut CpuStepper, kind: &str) -> f64 {
    let (lo, hi) = if kind == "volume" {
        (0.01, 0.03)
    } else {
        (0.02, 0.03)
    };
    let rest = st.model().lattice.rest_m.clone();
    let pos = st.positions_m().unwrap();
    let inside = |v: f64| v >= lo - 1e-9 && v <= hi + 1e-9;
    let z: Vec<f64> = pos
        .iter()
        .zip(&rest)
        .filter(|(_, r)| r[0] == 0.0 && inside(r[1]) && inside(r[2]))
        .map(|(p, _)| p[2])
        .collect();
    z.iter().sum::<f64>() / z.len() as f64
}

const CASES: [(&str, &str, f64); 4] = [
    ("volume", "symplectic", 1e-4),
    ("volume", "implicit", 5e-4),
    ("distance", "symplectic", 1e-4),
    ("distance", "implicit", 5e-4),
];

#[test]
fn a_gripped_block_holds_where_friction_suffices() {
    // The block weighs 0.49 N; each tool presses with about 0.95 N (volume) or 0.65 N
    // (distance), so a coefficient of 0.8 or a bond holds it. Its material creeps under
    // the grip (the links' series dampers), so the test watches the face under the tool:
    // after settling (0.5 s) it moves under 0.1 mm over 1 s.
    for (kind, integrator, dt) in CASES {
        for friction in ["0.8", "\"stick\""] {
            let mut st = stepper(&grip_scene(kind, friction, integrator, dt, 0.002));
            run_until(&mut st, 0.5);
            let z0 = held_face_z(&mut st, kind);
            run_until(&mut st, 1.5);
            let z1 = held_face_z(&mut st, kind);
            let (zc, _) = com_z(&mut st);
            let r = st.contact_results()[0];
            let normal = (r.force_on_object_n - r.friction_n).length();
            eprintln!(
                "{kind}, {integrator}, friction {friction}: held face drift {:.3e} m over 1 s, \
                 centre of mass {:.4} m, friction {:.4} N of normal {normal:.4} N",
                z1 - z0,
                zc,
                r.friction_n.length()
            );
            assert!(
                (z1 - z0).abs() < 1e-4,
                "{kind}, {integrator}, {friction}: the held face moved {} m",
                z1 - z0
            );
            assert!(
                normal > 0.3,
                "{kind}: the tools should still grip ({normal} N)"
            );
        }
        // Without friction the same grip lets go: the block falls out within 0.2 s.
        let mut st = stepper(&grip_scene(kind, "0.0", integrator, dt, 0.002));
        run_until(&mut st, 0.2);
        let (zc, _) = com_z(&mut st);
        assert!(
            zc < -0.02,
            "{kind}, {integrator}: friction-free, the block should fall ({zc} m)"
        );
    }
}

#[test]
fn a_gripped_block_slides_at_the_coulomb_force_below_it() {
    // A coefficient of 0.15 cannot hold the block: it slides, each tool's friction on the
    // cone (|f_t| = mu_c |f_n|) and pointing up, and the block accelerates at
    // g - sum(f_n,z + mu_c |f_n| t_z) / m with t the upward tangent of each normal force.
    const MU_C: f64 = 0.15;
    for (kind, integrator, dt) in CASES {
        let mut st = stepper(&grip_scene(kind, &MU_C.to_string(), integrator, dt, 0.002));
        let (t0, t1) = (0.02, 0.06);
        run_until(&mut st, t0);
        let (_, v0) = com_z(&mut st);
        let every = (1e-3 / dt).round() as u64;
        let mut predicted = Vec::new();
        while st.time_s() < t1 - 1e-9 {
            let mut f_z = 0.0;
            for r in st.contact_results() {
                let f_n = r.force_on_object_n - r.friction_n;
                let n = f_n.normalize();
                let cone = MU_C * f_n.length();
                assert!(
                    (r.friction_n.length() - cone).abs() <= 1e-9 * cone,
                    "{kind}, {integrator}: friction {} N off the cone {cone} N at {} s",
                    r.friction_n.length(),
                    st.time_s()
                );
                let up = (glam::DVec3::Z - glam::DVec3::Z.dot(n) * n).normalize();
                // Up, but for the material's own sideways slip under the squeeze (its
                // Poisson flow): within 11 degrees (8 measured).
                assert!(
                    r.friction_n.normalize().dot(up) > 0.98,
                    "{kind}: the friction should oppose the sliding: {:?}",
                    r.friction_n
                );
                f_z += f_n.z + cone * up.z;
            }
            predicted.push(f_z / MASS - G);
            st.advance(every).unwrap();
        }
        let (_, v1) = com_z(&mut st);
        let a = (v1 - v0) / (t1 - t0);
        // The forces each millisecond, averaged: a left sum of a smooth force.
        let want = predicted.iter().sum::<f64>() / predicted.len() as f64;
        eprintln!("{kind}, {integrator}: a {a:.4} m/s^2, from the cone {want:.4} m/s^2");
        assert!(
            (a / want - 1.0).abs() < 0.02,
            "{kind}, {integrator}: a {a} m/s^2, want {want}"
        );
        assert!(a < -0.5, "{kind}: the block should slide down ({a} m/s^2)");
    }
}
