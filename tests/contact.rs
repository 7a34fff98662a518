//! Contact: the distance and volume penalties against closed forms on an undeformed
//! block, bilinear weights, Newton's third law on a deformed lattice, tool shapes and the
//! hard cases (CPU reference path; `tests/gpu.rs` checks the GPU path against it).

mod common;

use glam::DVec3;
use rheotouch::cpu::kernels::contact_common::bilinear_weights;
use rheotouch::{CpuStepper, Model, Scene, Stepper};

use common::{SIDE, block_scene};

const TOP: f64 = SIDE;

fn sample_at_start(scene: &Scene) -> (CpuStepper, rheotouch::Sample) {
    let mut st = common::stepper(scene);
    let s = st.sample().unwrap();
    (st, s)
}

fn volume_tool(shape: &str, centre: DVec3, voxel: f64) -> String {
    format!(
        "name = \"tool\"\nshape = {shape}\nkeyframes = [[0.0, {}, {}, {}]]\npenalty = \"volume\"\nlambda = 1e6\nmu = 0.0\nvoxel = {voxel}\n",
        centre.x, centre.y, centre.z
    )
}

fn f3(v: [f64; 3]) -> DVec3 {
    DVec3::from_array(v)
}

/// Least-squares slope of log(err) against log(h).
fn rate(h: &[f64], err: &[f64]) -> f64 {
    let xs: Vec<f64> = h.iter().map(|x| x.ln()).collect();
    let ys: Vec<f64> = err.iter().map(|x| x.max(1e-300).ln()).collect();
    let n = xs.len() as f64;
    let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let sxy: f64 = xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = xs.iter().map(|x| (x - mx) * (x - mx)).sum();
    sxy / sxx
}

#[test]
fn box_overlap_is_area_times_depth_and_continuous() {
    let area = 1e-4;
    // Occupancy-weighted voxels make V exact across a flat face, at any voxel edge.
    for (depth, v) in [
        (0.0033, 2e-3),
        (0.0033, 1e-3),
        (0.00317, 5e-4),
        (0.0029, 2.5e-4),
    ] {
        let exact = area * depth;
        let c = DVec3::new(0.0213, 0.0187, TOP + 0.01 - depth);
        let s = block_scene(
            &volume_tool("{ kind = \"box\", size = [0.01, 0.01, 0.02] }", c, v),
            true,
        );
        let (_, smp) = sample_at_start(&s);
        let vol = smp.tool_penetration[0];
        assert!(
            (vol - exact).abs() <= 1e-12 * exact,
            "voxel {v}: V {vol} vs {exact}"
        );
        let f = f3(smp.tool_force_n[0]);
        assert!(
            (f - DVec3::new(0.0, 0.0, 1e6 * vol)).length() < 1e-9 * f.length(),
            "{f}"
        );
        // The fixed nodes carry the whole reaction: Newton's third law through the supports.
        let r = f3(smp.constraint_force_n[0]);
        assert!((r + f).length() < 1e-12 * f.length(), "{r} vs {f}");
    }
    // Pressed in by 1/7 of a voxel at a time, V grows by area times the step each time:
    // no voxel layer jumps in at once.
    let v = 1e-3;
    let mut last: Option<f64> = None;
    for k in 0..15 {
        let depth = 0.002 + k as f64 * v / 7.0;
        let c = DVec3::new(0.0213, 0.0187, TOP + 0.01 - depth);
        let s = block_scene(
            &volume_tool("{ kind = \"box\", size = [0.01, 0.01, 0.02] }", c, v),
            true,
        );
        let vol = sample_at_start(&s).1.tool_penetration[0];
        if let Some(prev) = last {
            let step = vol - prev;
            assert!(
                (step - area * v / 7.0).abs() < 1e-9 * area * v,
                "step {step}"
            );
        }
        last = Some(vol);
    }
}

#[test]
fn sphere_overlap_is_the_spherical_cap_and_converges() {
    let (r, depth) = (0.008, 0.0035);
    let exact = std::f64::consts::PI * depth * depth * (3.0 * r - depth) / 3.0;
    let voxels = [1e-3, 5e-4, 2.5e-4, 1.25e-4];
    let mut errs = Vec::new();
    for &v in &voxels {
        let c = DVec3::new(0.0201, 0.0196, TOP + r - depth);
        let s = block_scene(
            &volume_tool(&format!("{{ kind = \"sphere\", radius = {r} }}"), c, v),
            true,
        );
        let (_, smp) = sample_at_start(&s);
        errs.push((smp.tool_penetration[0] - exact).abs() / exact);
        // The overlap's gradient of a cap is along the face normal: the force is vertical.
        let f = f3(smp.tool_force_n[0]);
        assert!(f.z > 0.0 && f.truncate().length() < 0.05 * f.z, "{f}");
    }
    let p = rate(&voxels, &errs);
    eprintln!("spherical cap relative errors {errs:?}: observed order {p:.2}");
    assert!(errs[3] < 0.01, "{errs:?}");
    assert!(p > 0.7, "order {p}");
}

#[test]
fn capsule_and_rotated_box_volumes() {
    // A capsule lying along x (rotated 90 degrees about y) sunk by its radius: half of it.
    let (r, l) = (0.004, 0.012);
    let half = std::f64::consts::FRAC_1_SQRT_2;
    let tool = format!(
        "name = \"tool\"\nshape = {{ kind = \"capsule\", radius = {r}, length = {l} }}\n\
         keyframes = [[0.0, 0.0201, 0.0198, {TOP}]]\norientation = [[0.0, {half}, 0.0, {half}, 0.0]]\n\
         penalty = \"volume\"\nlambda = 1e6\nmu = 0.0\nvoxel = 2.5e-4\n"
    );
    let (_, smp) = sample_at_start(&block_scene(&tool, true));
    let exact = 0.5 * std::f64::consts::PI * r * r * (l + 4.0 / 3.0 * r);
    let err = (smp.tool_penetration[0] - exact).abs() / exact;
    assert!(
        err < 0.02,
        "capsule V {} vs {exact}",
        smp.tool_penetration[0]
    );
    let f = f3(smp.tool_force_n[0]);
    assert!(f.z > 0.0 && f.truncate().length() < 0.02 * f.z, "{f}");

    // A prism turned 30 degrees about z keeps its base flat: V = area * depth still.
    let (a, depth) = (std::f64::consts::PI / 12.0, 0.003);
    let tool = format!(
        "name = \"tool\"\nshape = {{ kind = \"box\", size = [0.01, 0.01, 0.02] }}\n\
         keyframes = [[0.0, 0.0201, 0.0198, {}]]\norientation = [[0.0, {}, 0.0, 0.0, {}]]\n\
         penalty = \"volume\"\nlambda = 1e6\nmu = 0.0\nvoxel = 2.5e-4\n",
        TOP + 0.01 - depth,
        a.cos(),
        a.sin()
    );
    let (_, smp) = sample_at_start(&block_scene(&tool, true));
    let exact = 1e-4 * depth;
    assert!((smp.tool_penetration[0] - exact).abs() / exact < 0.05);
    let f = f3(smp.tool_force_n[0]);
    assert!((f.normalize() - DVec3::Z).length() < 1e-9, "{f}");
}

#[test]
fn point_depth_is_exact_and_the_force_is_spread_bilinearly() {
    let (x, y, depth) = (0.013, 0.017, 0.0025);
    let tool = format!(
        "name = \"probe\"\nshape = {{ kind = \"point\" }}\nkeyframes = [[0.0, {x}, {y}, {}]]\n\
         penalty = \"distance\"\nlambda = 400.0\nmu = 0.0\n",
        TOP - depth
    );
    let s = block_scene(&tool, true);
    let (st, smp) = sample_at_start(&s);
    assert!((smp.tool_penetration[0] - depth).abs() < 1e-15);
    let f = f3(smp.tool_force_n[0]);
    assert!((f - DVec3::new(0.0, 0.0, 400.0 * depth)).length() < 1e-12);
    let c = smp.tool_point_m[0].unwrap();
    assert!((f3(c) - DVec3::new(x, y, TOP)).length() < 1e-15);
    // Face (1, 1) of the top side: u = 0.3 along x, v = 0.7 along y.
    let w = bilinear_weights(0.3, 0.7);
    let lat = &st.model().lattice;
    let node = |ix: u32, iy: u32| (ix + 5 * (iy + 5 * 4)) as usize;
    let corners = [node(1, 1), node(2, 1), node(2, 2), node(1, 2)];
    let nf = st.contact_node_forces_n();
    for (k, &n) in corners.iter().enumerate() {
        assert!(lat.rest_m[n][2] == TOP);
        let want = -w[k] * f;
        assert!((f3(nf[n]) - want).length() < 1e-12, "corner {k}");
    }
    let total: DVec3 = nf.iter().map(|v| f3(*v)).sum();
    assert!((total + f).length() < 1e-15);
}

#[test]
fn bilinear_weights_are_the_opposite_areas() {
    let (a, b) = (0.02, 0.01);
    for &(x, y) in &[(0.005, 0.002), (0.0137, 0.0091), (0.01, 0.005)] {
        let w = bilinear_weights(x / a, y / b);
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        // Corner (0,0) gets the area of the sub-rectangle at (1,1), and so on.
        let opposite = [(a - x) * (b - y), x * (b - y), x * y, (a - x) * y];
        for k in 0..4 {
            assert!((w[k] - opposite[k] / (a * b)).abs() < 1e-14);
        }
    }
    assert_eq!(bilinear_weights(0.0, 0.0), [1.0, 0.0, 0.0, 0.0]);
    assert_eq!(bilinear_weights(1.0, 1.0), [0.0, 0.0, 1.0, 0.0]);
}

/// A free (unconstrained) block deformed at random, with the tool moving.
fn deformed(tool: &str) -> (CpuStepper, rheotouch::Sample) {
    let s = block_scene(tool, false);
    let mut st = common::stepper(&s);
    let n = st.model().lattice.node_count();
    let slots = st.model().lattice.slot_count();
    let mut rng = common::SplitMix(7);
    let u: Vec<[f64; 3]> = (0..n)
        .map(|_| std::array::from_fn(|_| 6e-4 * rng.next_signed()))
        .collect();
    let v: Vec<[f64; 3]> = (0..n)
        .map(|_| std::array::from_fn(|_| 0.05 * rng.next_signed()))
        .collect();
    st.set_state(&u, &v, &vec![0.0; slots]).unwrap();
    let smp = st.sample().unwrap();
    (st, smp)
}

#[test]
fn newton_third_law_on_a_deformed_lattice() {
    let moving =
        |z0: f64, z1: f64| format!("[[0.0, 0.0203, 0.0191, {z0}], [1.0, 0.0213, 0.0191, {z1}]]");
    let tools = [
        format!(
            "name = \"t\"\nshape = {{ kind = \"box\", size = [0.01, 0.01, 0.02] }}\nkeyframes = {}\n\
             orientation = [[0.0, 0.98, 0.1, 0.15, 0.05]]\npenalty = \"volume\"\nlambda = 1e6\nmu = 2.0\nvoxel = 5e-4\n",
            moving(TOP + 0.007, TOP)
        ),
        format!(
            "name = \"t\"\nshape = {{ kind = \"sphere\", radius = 0.006 }}\nkeyframes = {}\n\
             penalty = \"volume\"\nlambda = 1e6\nmu = 2.0\nvoxel = 5e-4\n",
            moving(TOP + 0.003, TOP)
        ),
        format!(
            "name = \"t\"\nshape = {{ kind = \"point\" }}\nkeyframes = {}\n\
             penalty = \"distance\"\nlambda = 400.0\nmu = 2.0\n",
            moving(TOP - 0.002, TOP - 0.003)
        ),
    ];
    for tool in &tools {
        let (st, smp) = deformed(tool);
        let f = f3(smp.tool_force_n[0]);
        assert!(f.length() > 1e-3, "no contact with {tool}");
        let total: DVec3 = st.contact_node_forces_n().iter().map(|v| f3(*v)).sum();
        assert!(
            (total + f).length() <= 1e-13 * f.length(),
            "object {total} vs tool {f}"
        );
    }
}

#[test]
fn mesh_cube_matches_the_box_and_a_rotated_octahedron_is_exact_enough() {
    let c = DVec3::new(0.0203, 0.0188, TOP + 0.005 - 0.0031);
    let boxed = block_scene(
        &volume_tool("{ kind = \"box\", size = [0.01, 0.01, 0.01] }", c, 5e-4),
        true,
    );
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/cube_10mm.stl");
    let meshed = block_scene(
        &volume_tool(
            &format!("{{ kind = \"mesh\", path = \"{path}\", scale = 0.001 }}"),
            c,
            5e-4,
        ),
        true,
    );
    let (_, a) = sample_at_start(&boxed);
    let (_, b) = sample_at_start(&meshed);
    assert_eq!(a.tool_penetration, b.tool_penetration);
    assert_eq!(a.tool_force_n, b.tool_force_n);

    // An octahedron of half-diagonal 6 mm fully inside: V = 4/3 r^3.
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/octahedron_6mm.stl");
    let s = block_scene(
        &volume_tool(
            &format!("{{ kind = \"mesh\", path = \"{path}\", scale = 0.001 }}"),
            DVec3::new(0.0201, 0.0199, 0.0202),
            2.5e-4,
        ),
        true,
    );
    let (_, smp) = sample_at_start(&s);
    let exact = 4.0 / 3.0 * 0.006f64.powi(3);
    assert!((smp.tool_penetration[0] - exact).abs() / exact < 0.03);
}

#[test]
fn tool_wholly_inside_pushes_out_through_the_nearest_side() {
    let r: f64 = 0.004;
    let c = DVec3::new(0.02, 0.02, 0.03);
    let s = block_scene(
        &volume_tool(&format!("{{ kind = \"sphere\", radius = {r} }}"), c, 5e-4),
        true,
    );
    let (_, smp) = sample_at_start(&s);
    let exact = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
    assert!((smp.tool_penetration[0] - exact).abs() / exact < 0.03);
    let f = f3(smp.tool_force_n[0]);
    // Nearest side of the box is the top (1 cm away): the tool is pushed up.
    assert!((f.normalize() - DVec3::Z).length() < 1e-12, "{f}");
    assert!((f.length() - 1e6 * smp.tool_penetration[0]).abs() < 1e-9 * f.length());
}

#[test]
fn tool_on_a_corner_sees_an_octant_pushed_along_the_diagonal() {
    let s = block_scene(
        &volume_tool(
            "{ kind = \"box\", size = [0.01, 0.01, 0.01] }",
            DVec3::splat(SIDE),
            5e-4,
        ),
        true,
    );
    let (_, smp) = sample_at_start(&s);
    assert!((smp.tool_penetration[0] - 1.25e-7).abs() < 1e-18);
    let f = f3(smp.tool_force_n[0]);
    assert!(
        (f.normalize() - DVec3::ONE.normalize()).length() < 1e-12,
        "{f}"
    );

    // A point just inside an edge: contact with one of the two faces there, finite.
    let tool = "name = \"p\"\nshape = { kind = \"point\" }\nkeyframes = [[0.0, 0.0399, 0.02, 0.03995]]\n\
                penalty = \"distance\"\nlambda = 400.0\nmu = 0.0\n";
    let (_, smp) = sample_at_start(&block_scene(tool, true));
    let f = f3(smp.tool_force_n[0]);
    assert!(
        f.is_finite() && (f.length() - 400.0 * 5e-5).abs() < 1e-12,
        "{f}"
    );
    assert!((f.normalize() - DVec3::Z).length() < 1e-12);
}

#[test]
fn a_fast_point_enters_through_the_face_it_crossed() {
    // In one step the point goes from 5 mm above the top to 1 cm below it, 2 mm from the
    // -x side: the nearest side is -x, but it came in through the top.
    let tool = "name = \"p\"\nshape = { kind = \"point\" }\n\
                keyframes = [[0.0, 0.002, 0.021, 0.045], [1e-4, 0.002, 0.021, 0.030], [1.0, 0.002, 0.021, 0.030]]\n\
                penalty = \"distance\"\nlambda = 400.0\nmu = 0.0\n";
    let s = block_scene(tool, true);
    let mut st = common::stepper(&s);
    st.advance(1).unwrap();
    let smp = st.sample().unwrap();
    let f = f3(smp.tool_force_n[0]);
    assert!(
        (f - DVec3::new(0.0, 0.0, 400.0 * 0.01)).length() < 1e-12,
        "{f}"
    );
    // Leaving upwards ends the contact; the point is free again.
    let f_out = {
        let tool = "name = \"p\"\nshape = { kind = \"point\" }\n\
                    keyframes = [[0.0, 0.002, 0.021, 0.030], [1e-4, 0.002, 0.021, 0.05]]\n\
                    penalty = \"distance\"\nlambda = 400.0\nmu = 0.0\n";
        let mut st = common::stepper(&block_scene(tool, true));
        // Starting inside, 2 mm from the -x side: pushed out through it.
        let f0 = st.sample().unwrap().tool_force_n[0];
        assert!((f0[0] + 400.0 * 0.002).abs() < 1e-12, "{f0:?}");
        st.advance(1).unwrap();
        st.sample().unwrap().tool_force_n[0]
    };
    assert_eq!(f_out, [0.0; 3]);
}

#[test]
fn a_far_tool_has_no_contact_and_the_csv_has_its_columns() {
    let s = block_scene(
        &volume_tool(
            "{ kind = \"sphere\", radius = 0.005 }",
            DVec3::new(0.5, 0.5, 0.5),
            5e-4,
        ),
        true,
    );
    let (_, smp) = sample_at_start(&s);
    assert_eq!(smp.tool_force_n[0], [0.0; 3]);
    assert_eq!(smp.tool_point_m[0], None);
    let model = Model::from_scene(&s).unwrap();
    let h = rheotouch::output::csv_out::header(&model);
    assert_eq!(
        &h[1..8],
        [
            "tool_fx", "tool_fy", "tool_fz", "tool_pen", "tool_cx", "tool_cy", "tool_cz"
        ]
    );
    let row = rheotouch::output::csv_out::row(&model, &smp);
    assert_eq!(row.len(), h.len());
    assert!(row[5].is_nan());
}

fn model_error(tool: &str) -> String {
    let text = block_scene("name = \"x\"\nshape = { kind = \"point\" }\nkeyframes = [[0.0, 0.0, 0.0, 1.0]]\npenalty = \"distance\"\nlambda = 1.0\nmu = 0.0\n", true)
        .to_toml();
    let mut s: Scene = toml::from_str(&text).unwrap();
    let t: rheotouch::scene::ToolSpec = toml::from_str(tool).unwrap();
    s.tools = vec![t];
    match s.validate().and_then(|_| Model::from_scene(&s).map(|_| ())) {
        Ok(()) => panic!("accepted {tool}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_tools_are_refused_with_a_message() {
    let data = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data");
    let base = "name = \"t\"\nkeyframes = [[0.0, 0.0, 0.0, 1.0]]\nlambda = 1.0\nmu = 0.0\n";
    let cases = [
        (
            format!(
                "{base}shape = {{ kind = \"mesh\", path = \"{data}/cube_open.stl\" }}\npenalty = \"volume\"\nvoxel = 0.001\n"
            ),
            "not watertight",
        ),
        (
            format!(
                "{base}shape = {{ kind = \"mesh\", path = \"{data}/broken.stl\" }}\npenalty = \"volume\"\nvoxel = 0.001\n"
            ),
            "not an STL",
        ),
        (
            format!(
                "{base}shape = {{ kind = \"mesh\", path = \"{data}/missing.stl\" }}\npenalty = \"volume\"\nvoxel = 0.001\n"
            ),
            "missing.stl",
        ),
        (
            format!("{base}shape = {{ kind = \"sphere\", radius = 0.01 }}\npenalty = \"volume\"\n"),
            "needs a voxel edge",
        ),
        (
            format!(
                "{base}shape = {{ kind = \"sphere\", radius = 0.01 }}\npenalty = \"distance\"\n"
            ),
            "does not fit shape",
        ),
        (
            format!(
                "{base}shape = {{ kind = \"sphere\", radius = -0.01 }}\npenalty = \"volume\"\nvoxel = 0.001\n"
            ),
            "radius",
        ),
        (
            format!(
                "{base}shape = {{ kind = \"sphere\", radius = 0.01 }}\npenalty = \"volume\"\nvoxel = 1e-6\n"
            ),
            "over the limit",
        ),
        (
            format!(
                "{base}shape = {{ kind = \"point\" }}\npenalty = \"distance\"\norientation = [[0.0, 0.0, 0.0, 0.0, 0.0]]\n"
            ),
            "zero length",
        ),
    ];
    for (tool, want) in &cases {
        let e = model_error(tool);
        assert!(e.contains(want), "{tool}\n gave: {e}");
    }
}

#[test]
fn the_proxy_keeps_its_face_when_deep_and_hands_over_when_sliding() {
    // Enter the top 2 mm from the -x side and sink 15 mm slowly: the face is kept (the
    // -x side would be nearer), so the depth is measured from the top all the way.
    let tool = format!(
        "name = \"p\"\nshape = {{ kind = \"point\" }}\n\
         keyframes = [[0.0, 0.002, 0.021, {}], [0.01, 0.002, 0.021, {}]]\n\
         penalty = \"distance\"\nlambda = 400.0\nmu = 0.0\n",
        TOP + 0.001,
        TOP - 0.015
    );
    let mut st = common::stepper(&block_scene(&tool, true));
    st.advance(100).unwrap();
    let f = f3(st.sample().unwrap().tool_force_n[0]);
    assert!(
        (f - DVec3::new(0.0, 0.0, 400.0 * 0.015)).length() < 1e-9,
        "{f}"
    );

    // Slide 2.5 mm deep along x across the edge between faces (1, 1) and (2, 1) of the top.
    let depth = 0.0025;
    let tool = format!(
        "name = \"p\"\nshape = {{ kind = \"point\" }}\n\
         keyframes = [[0.0, 0.013, 0.017, {z}], [0.01, 0.027, 0.017, {z}]]\n\
         penalty = \"distance\"\nlambda = 400.0\nmu = 0.0\n",
        z = TOP - depth
    );
    let s = block_scene(&tool, true);
    let mut st = common::stepper(&s);
    for _ in 0..10 {
        st.advance_sampled(10).unwrap();
    }
    st.finish().unwrap();
    for smp in st.poll_samples().unwrap() {
        let f = f3(smp.tool_force_n[0]);
        assert!(
            (f - DVec3::new(0.0, 0.0, 400.0 * depth)).length() < 1e-12,
            "{f}"
        );
    }
    // At the end (x = 0.027) the reaction sits on face (2, 1): u = 0.7, v = 0.7.
    st.sample().unwrap();
    let w = bilinear_weights(0.7, 0.7);
    let node = |ix: u32, iy: u32| (ix + 5 * (iy + 5 * 4)) as usize;
    let nf = st.contact_node_forces_n();
    for (k, n) in [node(2, 1), node(3, 1), node(3, 2), node(2, 2)]
        .iter()
        .enumerate()
    {
        assert!(
            (nf[*n][2] + w[k] * 400.0 * depth).abs() < 1e-12,
            "corner {k}"
        );
    }
}

#[test]
fn the_example_prism_scene_is_the_table1_scene() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/prism.toml");
    let file = Scene::from_path(std::path::Path::new(path)).unwrap();
    let built = rheotouch::bench::contact::table1_scene(
        rheotouch::scene::PenaltyKind::Volume,
        1,
        1e-3,
        None,
    )
    .unwrap();
    let (a, b) = (&file.tools[0], &built.tools[0]);
    assert_eq!(
        (&a.shape, a.penalty, a.lambda, a.mu, a.voxel),
        (&b.shape, b.penalty, b.lambda, b.mu, b.voxel)
    );
    for (x, y) in a.keyframes.iter().zip(&b.keyframes) {
        assert!(x.iter().zip(y).all(|(p, q)| (p - q).abs() < 1e-12));
    }
    assert_eq!(file.object, built.object);
    assert_eq!(file.constraints, built.constraints);
    assert_eq!(file.simulation.duration, built.simulation.duration);
    let m = |s: &Scene| Model::from_scene(s).unwrap().params;
    let (a, b) = (m(&file), m(&built));
    assert!((a.k - b.k).abs() < 1e-9 * b.k && (a.c2 - b.c2).abs() < 1e-9 * b.c2);
}
