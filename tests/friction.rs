//! Friction of plates and the floor (`friction = mu_c` or `"stick"`; src/model/mod.rs
//! `Friction`): a block at rest on a slope under the friction angle, sliding with
//! `a = g (sin - mu_c cos)` above it, and a block squeezed between sticky plates whose
//! contact faces hold while it barrels. Both integrators.

mod common;

use common::{scene, stepper};
use rheotouch::{Scene, Stepper};

/// Gravity, m/s^2.
const G: f64 = 9.81;
/// Coulomb's coefficient of the floor.
const MU_C: f64 = 0.5;

/// The slope of [`common::slope_scene`] with [`MU_C`], for 2 s.
fn slope(theta: f64, integrator: &str, dt: f64) -> Scene {
    common::slope_scene(theta, MU_C, integrator, dt, 2.0)
}

/// The centre of mass's x position (m) and velocity (m/s) after `t_s`.
fn com_x(st: &mut rheotouch::CpuStepper) -> (f64, f64) {
    let m = st.model().lattice.mass_kg.clone();
    let total: f64 = m.iter().sum();
    let pos = st.positions_m().unwrap();
    let x = pos.iter().zip(&m).map(|(p, mi)| p[0] * mi).sum::<f64>() / total;
    (x, st.momentum_kg_m_s()[0] / total)
}

/// The mean x position of the nodes on the floor (z = 0 at rest), m.
fn base_x(st: &mut rheotouch::CpuStepper) -> f64 {
    let rest = st.model().lattice.rest_m.clone();
    let pos = st.positions_m().unwrap();
    let base: Vec<f64> = pos
        .iter()
        .zip(&rest)
        .filter(|(_, r)| r[2] == 0.0)
        .map(|(p, _)| p[0])
        .collect();
    base.iter().sum::<f64>() / base.len() as f64
}

fn run_until(st: &mut rheotouch::CpuStepper, t_s: f64) {
    let steps = ((t_s - st.time_s()) / st.step_s()).round() as u64;
    st.advance(steps).unwrap();
}

#[test]
fn a_block_stays_on_a_slope_under_the_friction_angle_and_slides_above_it() {
    for (integrator, dt) in [("symplectic", 1e-4), ("implicit", 5e-4)] {
        // At rest: tan 20 deg = 0.36 < 0.5. The face on the floor drifts (after settling,
        // 0.2 s) under 0.1 mm over 1 s; the block above it creeps downhill, as the links'
        // series dampers let a three-element solid under a steady shear do.
        let mut st = stepper(&slope(20f64.to_radians(), integrator, dt));
        run_until(&mut st, 0.2);
        let (b0, (c0, _)) = (base_x(&mut st), com_x(&mut st));
        run_until(&mut st, 1.2);
        let (b1, (c1, _)) = (base_x(&mut st), com_x(&mut st));
        eprintln!(
            "{integrator}, 20 deg: base drift {:.3e} m, centre of mass {:.3e} m over 1 s",
            b1 - b0,
            c1 - c0
        );
        assert!((b1 - b0).abs() < 1e-4, "{integrator}: drift {} m", b1 - b0);
        // Sliding: tan 35 deg = 0.70 > 0.5, a = g (sin - mu_c cos).
        let theta = 35f64.to_radians();
        let want = -G * (theta.sin() - MU_C * theta.cos());
        let mut st = stepper(&slope(theta, integrator, dt));
        run_until(&mut st, 0.2);
        let (_, va) = com_x(&mut st);
        run_until(&mut st, 0.6);
        let (_, vb) = com_x(&mut st);
        let a = (vb - va) / 0.4;
        eprintln!("{integrator}, 35 deg: a {a:.4} m/s^2, want {want:.4}");
        assert!(
            (a / want - 1.0).abs() < 0.02,
            "{integrator}: a {a} m/s^2, want {want}"
        );
    }
}

/// The default experiment with `bulk` = 100 x young and the plates' `friction`, at the end
/// of loading (1 s): the largest y-z slip of the left face's nodes (m), the block's width
/// along y at mid-length and at that face (m, at mid-height), the left plate's force (N)
/// and its deepest node's penetration (m).
fn squeeze(friction: Option<&str>, integrator: &str, dt: f64) -> (f64, f64, f64, f64, f64) {
    let mut text = rheotouch::scene::DEFAULT_SCENE_TOML
        .replace(
            "link_weights = \"cell\"\n",
            "link_weights = \"cell\"\nbulk = 1.08e6\n",
        )
        .replace("dt = 1e-4 ", &format!("dt = {dt:e} "))
        .replace(
            "integrator = \"symplectic\"",
            &format!("integrator = \"{integrator}\""),
        );
    if let Some(f) = friction {
        text = text.replace("mu = 1.0 ", &format!("mu = 1.0\nfriction = {f}\n"));
    }
    let mut st = stepper(&scene(&text));
    run_until(&mut st, 1.0);
    let lat = st.model().lattice.clone();
    let pos = st.positions_m().unwrap();
    let [px, py, pz] = lat.points;
    let node = |ix: u32, iy: u32, iz: u32| (ix + px * (iy + py * iz)) as usize;
    let slip = (0..lat.node_count())
        .filter(|&i| lat.grid_index(i as u32)[0] == 0)
        .map(|i| {
            let d = [pos[i][1] - lat.rest_m[i][1], pos[i][2] - lat.rest_m[i][2]];
            (d[0] * d[0] + d[1] * d[1]).sqrt()
        })
        .fold(0.0, f64::max);
    let width = |ix: u32| pos[node(ix, py - 1, pz / 2)][1] - pos[node(ix, 0, pz / 2)][1];
    let s = st.sample().unwrap();
    let f = s.tool_force_n[0];
    let norm = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
    (slip, width(px / 2), width(0), norm, s.tool_penetration[0])
}

#[test]
fn a_block_between_sticky_plates_holds_its_faces_and_barrels() {
    let free = squeeze(None, "symplectic", 1e-4);
    let stick = squeeze(Some("\"stick\""), "symplectic", 1e-4);
    let implicit = squeeze(Some("\"stick\""), "implicit", 5e-4);
    for (name, r) in [
        ("friction-free", free),
        ("stick", stick),
        ("stick, implicit", implicit),
    ] {
        eprintln!(
            "{name}: face slip {:.3e} m, width mid {:.5} m, at the face {:.5} m, force {:.3} N, \
             penetration {:.3e} m",
            r.0, r.1, r.2, r.3, r.4
        );
    }
    // Friction-free, the faces slide out with the rest: no barrel.
    assert!(free.0 > 5e-3, "{free:?}");
    assert!((free.1 - free.2).abs() < 1e-4, "{free:?}");
    // Sticky: the faces stay where they touched, to within the give of the anchor spring,
    // which is as stiff as the normal penalty (lambda per node): a few times the plate's
    // penetration, against 12 mm of slip without friction; the middle bulges out past them.
    for r in [stick, implicit] {
        assert!(
            r.0 < 3.0 * r.4 && r.0 < 0.05 * free.0,
            "face slip {} m: {r:?}",
            r.0
        );
        assert!(r.1 - r.2 > 5e-3, "no barrel: {r:?}");
        assert!(r.1 > free.1, "{r:?} against {free:?}");
    }
}

#[test]
fn bad_friction_settings_are_refused_with_the_key() {
    let base = rheotouch::scene::DEFAULT_SCENE_TOML;
    let with = |f: &str| base.replacen("mu = 1.0 ", &format!("mu = 1.0\nfriction = {f}\n"), 1);
    for (f, words) in [
        ("-0.3", "negative"),
        ("\"glue\"", "\"stick\""),
        ("nan", "finite"),
    ] {
        let e = Scene::from_toml_str(&with(f), "s.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("tool[0].friction") || e.contains("friction"),
            "{f}: {e}"
        );
        assert!(e.contains(words), "{f}: {e}");
    }
    let prism =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/prism.toml")).unwrap();
    // A volume tool takes friction too (tests/tool_friction.rs), checked the same way.
    let on_prism = |f: &str| {
        prism.replacen(
            "penalty = \"volume\"",
            &format!("penalty = \"volume\"\nfriction = {f}"),
            1,
        )
    };
    let e = Scene::from_toml_str(&on_prism("-0.5"), "p.toml")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("(prism).friction") && e.contains("negative"),
        "{e}"
    );
    let s = Scene::from_toml_str(&on_prism("0.5"), "p.toml").unwrap();
    let m = rheotouch::Model::from_scene(&s).unwrap();
    assert_eq!(
        m.contact_tools[0].friction.map(|f| f.coefficient),
        Some(0.5)
    );
    assert!(Scene::from_toml_str(&with("\"stick\""), "ok.toml").is_ok());
    assert!(Scene::from_toml_str(&with("0.4"), "ok.toml").is_ok());
}

#[test]
fn the_dough_example_scene_has_both_terms() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/dough.toml");
    let s = Scene::from_toml_str(&std::fs::read_to_string(path).unwrap(), path).unwrap();
    let m = rheotouch::Model::from_scene(&s).unwrap();
    assert!(m.volume.is_some_and(|v| v.bulk_pa == 1.08e6));
    assert!(
        m.plates
            .iter()
            .all(|p| p.friction.is_some_and(|f| f.coefficient.is_infinite()))
    );
}
