//! The volume term (`[material] bulk`, `bulk_viscosity`; src/model/volume.rs): the exact
//! pressure of a homogeneous state, a nearly incompressible block that keeps its volume and
//! barrels, conservation with the term on, the stability estimate, and CPU/GPU parity.

mod common;

use common::{SplitMix, scene, stepper};
use rheotouch::model::stability::critical_step_s;
use rheotouch::model::volume::cell_volumes_m3;
use rheotouch::model::{Model, neighbourhood_factor};
use rheotouch::{Scene, Stepper};

/// A free block of 4 x 3 x 3 cells (1 cm) with the volume term.
fn free_block(bulk: f64, bulk_viscosity: f64, dt: f64) -> Scene {
    scene(&format!(
        r#"
        [object]
        size = [0.04, 0.03, 0.03]
        divisions = [4, 3, 3]
        mass = 0.1
        [material]
        k = 50.0
        c1 = 0.05
        c2 = 5.0
        bulk = {bulk:e}
        bulk_viscosity = {bulk_viscosity:e}
        [simulation]
        dt = {dt:e}
        duration = 1.0
        "#
    ))
}

#[test]
fn a_homogeneous_state_has_the_exact_pressure_in_every_cell() {
    // Uniform scaling by s (every node at s times its rest position) moving at the uniform
    // rate x' = r x: J = s^3 and dJ/dt = 3 s^2 r in every cell, so p = bulk (1 - s^3) -
    // bulk_viscosity 3 s^2 r exactly; interior nodes feel no net force, and the nodes of a
    // face together carry p times its deformed area, outward.
    let (bulk, visc) = (2.0e5, 30.0);
    let mut st = stepper(&free_block(bulk, visc, 1e-4));
    let lat = st.model().lattice.clone();
    for (s, r) in [(0.9, 0.0), (0.9, -0.5), (1.05, 0.3)] {
        let d: Vec<[f64; 3]> = lat
            .rest_m
            .iter()
            .map(|x| x.map(|c| (s - 1.0) * c))
            .collect();
        let v: Vec<[f64; 3]> = lat.rest_m.iter().map(|x| x.map(|c| r * c)).collect();
        st.set_state(&d, &v, &vec![0.0; lat.slot_count()]).unwrap();
        let want = bulk * (1.0 - s * s * s) - visc * 3.0 * s * s * r;
        let p = st.cell_pressures_pa();
        assert_eq!(p.len(), 36);
        for (c, pc) in p.iter().enumerate() {
            assert!(
                (pc - want).abs() <= 1e-12 * bulk,
                "cell {c}: p {pc} Pa, want {want} Pa (s {s}, r {r})"
            );
        }
        let f = st.volume_forces_n();
        let area = 0.03 * 0.03 * s * s;
        let mut face = [0.0; 3];
        for (i, fi) in f.iter().enumerate() {
            let g = lat.grid_index(i as u32);
            let interior = (0..3).all(|a| g[a] > 0 && g[a] < lat.divisions[a] as u32);
            if interior {
                for (a, fa) in fi.iter().enumerate() {
                    assert!(fa.abs() <= 1e-12 * bulk * area, "node {i} axis {a}: {fa} N");
                }
            }
            if g[0] == lat.divisions[0] as u32 {
                for (fa, x) in face.iter_mut().zip(fi) {
                    *fa += x;
                }
            }
        }
        assert!(
            (face[0] - want * area).abs() <= 1e-12 * bulk * area,
            "+x face: {} N, want p A = {} N",
            face[0],
            want * area
        );
        assert!(
            face[1].abs() + face[2].abs() <= 1e-12 * bulk * area,
            "{face:?}"
        );
    }
}

/// The default block's volume ratio (from its deformed cells), its width along y at
/// mid-height and mid-length, and the left plate's force (N) after `t_s` of the default
/// experiment, with `bulk` (Pa).
fn squeeze(bulk: Option<f64>, t_s: f64) -> (f64, f64, f64) {
    let mut s = Scene::default_scene();
    s.material.bulk = bulk;
    let mut st = stepper(&s);
    let steps = (t_s / st.step_s()).round() as u64;
    st.advance(steps).unwrap();
    let m = st.model().clone();
    let vols = cell_volumes_m3(&m.grid.unwrap(), &st.displacements_m());
    let j = vols.iter().sum::<f64>() / (0.10 * 0.05 * 0.07);
    let pos = st.positions_m().unwrap();
    let [px, py, pz] = m.lattice.points;
    let node = |iy: u32| (px / 2 + px * (iy + py * (pz / 2))) as usize;
    let width = pos[node(py - 1)][1] - pos[node(0)][1];
    let force = st.sample().unwrap().tool_force_n[0][0].abs();
    (j, width, force)
}

#[test]
fn a_nearly_incompressible_block_keeps_its_volume_and_barrels() {
    // bulk = 100 x young, young the links' modulus (beta k / h): at the end of loading (the
    // plates have moved 2 x 2 cm, 40 % of the block's length) the block keeps its volume
    // within 2 % and its lateral faces move out (an incompressible block squeezed to 0.6
    // of its length widens by 1 / sqrt 0.6 = 1.29); without the term the lattice loses
    // about a quarter of its volume.
    let s = Scene::default_scene();
    let model = Model::from_scene(&s).unwrap();
    let young =
        neighbourhood_factor(s.object.neighbours) * model.params.k / model.lattice.mean_spacing_m();
    let (j, width, force) = squeeze(Some(100.0 * young), 1.0);
    let (j0, width0, force0) = squeeze(None, 1.0);
    eprintln!(
        "bulk {:.3e} Pa: J {j:.4}, mid width {width:.5} m, force {force:.3} N; without: J {j0:.4}, \
         width {width0:.5} m, force {force0:.3} N",
        100.0 * young
    );
    assert!((j - 1.0).abs() < 0.02, "volume ratio {j}");
    assert!(j0 < 0.8, "without the term the volume should drop: {j0}");
    assert!(width > 1.2 * 0.05, "mid-height width {width} m");
    assert!(
        width > 1.1 * width0,
        "{width} m against {width0} m without the term"
    );
    // The default scene without the term is today's model: the peak the docs quote.
    assert!((force0 - 5.484).abs() < 0.01, "{force0}");
}

#[test]
fn the_volume_term_conserves_momentum_and_its_energy_is_bounded() {
    // A free block with random velocities: the cells' forces are internal (the gradient of
    // a volume sums to zero over the corners, and its moment too), so momentum is kept to
    // rounding; the energy (kinetic, springs, and bulk V0 (J - 1)^2 / 2 per cell) never
    // rises beyond symplectic Euler's bound for the stiffest mode, which the critical-step
    // estimate bounds (omega <= 2 / h_c), and the dampers and bulk viscosity drain it.
    let probe = free_block(2.0e5, 5.0, 1e-5);
    let hc = critical_step_s(&Model::from_scene(&probe).unwrap());
    let soft = critical_step_s(&Model::from_scene(&free_block(0.0, 0.0, 1e-5)).unwrap());
    assert!(
        hc < 0.5 * soft,
        "bulk should shorten the critical step: {hc} vs {soft}"
    );
    let h = hc / 50.0;
    let mut st = stepper(&free_block(2.0e5, 5.0, h));
    let n = st.model().lattice.node_count();
    let mut r = SplitMix(11);
    let v0: Vec<[f64; 3]> = (0..n)
        .map(|_| {
            [
                0.02 * r.next_signed(),
                0.02 * r.next_signed(),
                0.02 * r.next_signed(),
            ]
        })
        .collect();
    let mass = st.model().lattice.mass_kg.clone();
    st.set_state(
        &vec![[0.0; 3]; n],
        &v0,
        &vec![0.0; st.model().lattice.slot_count()],
    )
    .unwrap();
    let p0 = st.momentum_kg_m_s();
    let scale: f64 = v0
        .iter()
        .zip(&mass)
        .map(|(v, m)| m * (v[0].abs() + v[1].abs() + v[2].abs()))
        .sum();
    let e0 = st.mechanical_energy_j();
    let bound = (1.0 + h / hc) / (1.0 - h / hc);
    let steps = (0.05 / h) as u64;
    let mut max_ratio = 0.0f64;
    for _ in 0..steps / 10 {
        st.advance(10).unwrap();
        let p = st.momentum_kg_m_s();
        let dp = (0..3).map(|a| (p[a] - p0[a]).abs()).fold(0.0, f64::max);
        assert!(
            dp <= 1e-12 * scale,
            "momentum drifted by {dp:e} of {scale:e}"
        );
        let ratio = st.mechanical_energy_j() / e0;
        max_ratio = max_ratio.max(ratio);
        assert!(ratio <= bound, "energy {ratio} x its start, over {bound}");
    }
    let end = st.mechanical_energy_j() / e0;
    eprintln!(
        "h {h:.3e} s (critical {hc:.3e}, without bulk {soft:.3e}): energy max {max_ratio:.5}, end {end:.4}"
    );
    assert!(end < 0.9, "energy should decay: {end}");
}

#[test]
fn implicit_and_symplectic_agree_with_the_volume_term() {
    // The implicit integrator takes the cells' stiffness and viscosity into its system:
    // at 1 ms (far over the explicit critical step of this stiff block) it follows the
    // explicit run at 0.1 ms to within its first-order error.
    let text = |dt: &str, integrator: &str| {
        format!(
            r#"
            [object]
            size = [0.04, 0.03, 0.03]
            divisions = [4, 3, 3]
            mass = 0.05
            [material]
            k = 40.0
            c1 = 0.2
            c2 = 30.0
            bulk = 1.0e6
            bulk_viscosity = 50.0
            [[tool]]
            name = "left"
            shape = {{ kind = "plate", normal = [1.0, 0.0, 0.0] }}
            penalty = "nodes"
            keyframes = [[0.0, 0.0, 0.015, 0.015], [0.3, 0.006, 0.015, 0.015]]
            lambda = 2000.0
            mu = 1.0
            [[tool]]
            name = "right"
            shape = {{ kind = "plate", normal = [-1.0, 0.0, 0.0] }}
            penalty = "nodes"
            keyframes = [[0.0, 0.04, 0.015, 0.015], [0.3, 0.034, 0.015, 0.015]]
            lambda = 2000.0
            mu = 1.0
            [simulation]
            dt = {dt}
            duration = 0.3
            integrator = "{integrator}"
            "#
        )
    };
    let run = |s: &Scene| {
        let mut st = stepper(s);
        let steps = (0.3 / st.step_s()).round() as u64;
        st.advance(steps).unwrap();
        (
            st.sample().unwrap().tool_force_n[0][0].abs(),
            st.positions_m().unwrap(),
        )
    };
    let explicit = scene(&text("2e-5", "symplectic"));
    assert!(
        rheotouch::model::stability::guard(&Model::from_scene(&explicit).unwrap(), 2e-5).is_none()
    );
    let implicit = scene(&text("1e-3", "implicit"));
    let (fe, pe) = run(&explicit);
    let (fi, pi) = run(&implicit);
    let dx = pe
        .iter()
        .zip(&pi)
        .map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    eprintln!("explicit {fe:.4} N, implicit {fi:.4} N, max |dx| {dx:.3e} m");
    assert!(fe > 0.5, "the plates should press: {fe} N");
    // Measured: 0.12 % and 3e-7 m (the implicit step's first-order lag over the ramp).
    assert!((fe - fi).abs() < 0.01 * fe, "{fe} N vs {fi} N");
    assert!(dx < 2e-6, "positions differ by {dx} m");
}

#[test]
fn identification_fits_the_bulk_modulus_and_holds_it_when_asked() {
    use rheotouch::identify::fit::{PARAM_NAMES, with_params};
    use rheotouch::identify::synth::{SynthOptions, synthesize};
    use rheotouch::identify::{FitOptions, identify, phases};
    // The paper's experiment on 4 x 2 x 3 intervals at 0.5 ms, with a volume term whose
    // bulk modulus is about 10 times the links' modulus (beta k / h = 4.3 kPa): 0.01 N of
    // noise, the mass held, a start 30-50 % off.
    let mut base = Scene::default_scene();
    base.object.divisions = [4, 2, 3];
    base.simulation.dt = 5e-4;
    base.simulation.duration = 3.0;
    base.material.bulk = Some(4.0e4);
    let truth = [2000.0, 1.0, 40.0, 0.2, 30.0, 0.510, 4.0e4];
    let m = synthesize(
        &with_params(&base, &truth),
        &SynthOptions {
            noise_n: 0.01,
            seed: 5,
            ..SynthOptions::default()
        },
    )
    .unwrap();
    let off = [0.6, 1.4, 1.4, 0.6, 1.5, 1.0, 1.4];
    let guess: Vec<f64> = truth.iter().zip(off).map(|(t, o)| t * o).collect();
    let start = with_params(&base, &guess);
    let ph = phases::from_scene(&start, 3.0).unwrap();
    let fit = identify(
        &start,
        &m,
        &ph,
        &FitOptions {
            fixed: vec![5],
            ..FitOptions::default()
        },
    )
    .unwrap();
    let floor = 0.01 * (2.0 / std::f64::consts::PI).sqrt();
    eprintln!(
        "bulk {:.4e} Pa for {:.4e} (1 sigma {:.2} %), error {:.4} N / floor {floor:.4} N, {} simulations",
        fit.params[6],
        truth[6],
        100.0 * (fit.log_sigma[6].exp() - 1.0),
        fit.mae_overall_n,
        fit.evaluations
    );
    assert!(
        fit.free.contains(&6) && !fit.free.contains(&7),
        "{:?}",
        fit.free
    );
    assert!(
        fit.mae_overall_n < 1.5 * floor,
        "error {}",
        fit.mae_overall_n
    );
    for &i in &fit.free {
        let offset = fit.params[i] / truth[i] - 1.0;
        let determined = fit.log_sigma[i].exp() - 1.0 < 0.1 / 3.0;
        assert!(
            !determined || offset.abs() < 0.1,
            "{} {:.4e} for {:.4e}",
            PARAM_NAMES[i],
            fit.params[i],
            truth[i]
        );
    }
    assert!(
        fit.flagged(6) || (fit.params[6] / truth[6] - 1.0).abs() < 0.1,
        "bulk {:.4e} unflagged",
        fit.params[6]
    );
    // Held when asked: the start's value stays.
    let held = identify(
        &start,
        &m,
        &ph,
        &FitOptions {
            fixed: vec![5, 6],
            max_iters: 2,
            starts: 1,
            ..FitOptions::default()
        },
    )
    .unwrap();
    assert!(!held.free.contains(&6));
    assert_eq!(held.params[6], guess[6]);
    // A scene without the term has neither parameter.
    let plain = identify(
        &with_params(&Scene::default_scene(), &truth),
        &m,
        &ph,
        &FitOptions {
            fixed: vec![0, 1, 3, 4, 5],
            max_iters: 1,
            starts: 1,
            ..FitOptions::default()
        },
    );
    let p = plain.unwrap_or_else(|e| panic!("a fit of a scene without the term: {e}"));
    assert!(!p.free.contains(&6) && !p.free.contains(&7) && !p.present[6]);
}

#[test]
fn bad_volume_settings_are_refused_with_the_key() {
    let base = rheotouch::scene::DEFAULT_SCENE_TOML;
    let with = |k: &str| {
        base.replacen(
            "link_weights = \"cell\"\n",
            &format!("link_weights = \"cell\"\n{k}\n"),
            1,
        )
    };
    for (k, words) in [
        ("bulk = -1.0", "material.bulk"),
        ("bulk_viscosity = -2.0", "material.bulk_viscosity"),
        ("bulk = nan", "material.bulk"),
    ] {
        let e = Scene::from_toml_str(&with(k), "s.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains(words), "{k}: {e}");
    }
    let flat = with("bulk = 1e5").replace("divisions = [10, 5, 7]", "divisions = [10, 5, 0]");
    let e = Scene::from_toml_str(&flat, "f.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("material.bulk") && e.contains("3D"), "{e}");
    // Absent is today's model: no volume term, no cell pass.
    assert!(
        Model::from_scene(&Scene::default_scene())
            .unwrap()
            .volume
            .is_none()
    );
}
