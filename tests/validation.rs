//! Every validation error has a clear message naming the problem.

use rheotouch::{Error, Model, Scene};

const BASE: &str = r#"
[object]
size = [0.10, 0.05, 0.07]
divisions = [4, 2, 3]
mass = 0.5
[material]
k = 40.0
c1 = 2.0
c2 = 30.0
[[constraint]]
name = "left"
nodes = "-x"
kind = "fixed"
[[tool]]
name = "plate"
shape = { kind = "plate", normal = [-1.0, 0.0, 0.0] }
keyframes = [[0.0, 0.1, 0.0, 0.0], [1.0, 0.09, 0.0, 0.0]]
penalty = "nodes"
lambda = 100.0
mu = 1.0
[simulation]
dt = 1e-4
duration = 1.0
[output]
every = 1e-3
"#;

fn err_of(toml: &str) -> String {
    match Scene::from_toml_str(toml, "test.toml").and_then(|s| Model::from_scene(&s).map(|_| s)) {
        Ok(_) => panic!("expected an error for:\n{toml}"),
        Err(e) => e.to_string(),
    }
}

fn with(from: &str, to: &str) -> String {
    assert!(BASE.contains(from), "{from} not in the base scene");
    BASE.replacen(from, to, 1)
}

fn expect(toml: &str, parts: &[&str]) {
    let msg = err_of(toml);
    for p in parts {
        assert!(msg.contains(p), "message {msg:?} lacks {p:?}");
    }
}

#[test]
fn base_scene_is_valid() {
    let s = Scene::from_toml_str(BASE, "base").unwrap();
    Model::from_scene(&s).unwrap();
}

#[test]
fn non_positive_mass_size_dt() {
    expect(
        &with("mass = 0.5", "mass = -0.5"),
        &["object.mass", "-0.5", "positive"],
    );
    expect(
        &with("mass = 0.5", "mass = 0.0"),
        &["object.mass", "positive"],
    );
    expect(
        &with("size = [0.10,", "size = [0.0,"),
        &["object.size", "x edge", "positive"],
    );
    expect(
        &with("dt = 1e-4", "dt = -1e-4"),
        &["simulation.dt", "positive"],
    );
    expect(
        &with("duration = 1.0", "duration = 0.0"),
        &["simulation.duration", "positive"],
    );
}

#[test]
fn size_is_ignored_on_an_axis_without_divisions() {
    let s = with("divisions = [4, 2, 3]", "divisions = [4, 2, 0]")
        .replace("size = [0.10, 0.05, 0.07]", "size = [0.10, 0.05, 0.0]");
    Scene::from_toml_str(&s, "flat").unwrap();
}

#[test]
fn negative_material_and_zero_dampers() {
    expect(&with("k = 40.0", "k = -40.0"), &["material.k", "negative"]);
    expect(&with("c1 = 2.0", "c1 = -2.0"), &["material.c1", "negative"]);
    expect(
        &with("c2 = 30.0", "c2 = -1.0"),
        &["material.c2", "negative"],
    );
    expect(
        &with("c1 = 2.0\nc2 = 30.0", "c1 = 0.0\nc2 = 0.0"),
        &["c1 + material.c2", "positive"],
    );
    expect(
        &with("k = 40.0", "young = 40.0"),
        &["either per-link", "not both"],
    );
    expect(&with("c2 = 30.0", ""), &["material.c2", "missing"]);
}

#[test]
fn keyframes_out_of_order() {
    expect(
        &with(
            "[[0.0, 0.1, 0.0, 0.0], [1.0, 0.09",
            "[[1.0, 0.1, 0.0, 0.0], [0.5, 0.09",
        ),
        &["tool[0] (plate).keyframes[1]", "out of order", "0.5"],
    );
    expect(
        &with(
            "[[0.0, 0.1, 0.0, 0.0], [1.0, 0.09",
            "[[0.0, 0.1, 0.0, 0.0], [0.0, 0.09",
        ),
        &["out of order"],
    );
}

#[test]
fn nan_anywhere() {
    expect(
        &with("mass = 0.5", "mass = nan"),
        &["object.mass", "not a finite number"],
    );
    expect(
        &with("k = 40.0", "k = nan"),
        &["material.k", "not a finite"],
    );
    expect(
        &with("lambda = 100.0", "lambda = nan"),
        &["tool[0] (plate).lambda", "not a finite"],
    );
    expect(
        &with("[1.0, 0.09, 0.0, 0.0]", "[1.0, nan, 0.0, 0.0]"),
        &["keyframes[1]", "not a finite"],
    );
    expect(
        &with("size = [0.10,", "size = [inf,"),
        &["object.size", "not a finite"],
    );
    expect(
        &with("dt = 1e-4", "dt = 1e-4\ngravity = [0.0, nan, -9.8]"),
        &["simulation.gravity[1]", "not a finite"],
    );
}

#[test]
fn lattice_over_the_memory_budget() {
    expect(
        &with("divisions = [4, 2, 3]", "divisions = [400, 200, 300]"),
        &[
            "lattice too large",
            "24260901 nodes",
            "memory budget of 4.0 GiB",
            "memory_budget",
        ],
    );
    expect(
        &with("dt = 1e-4", "dt = 1e-4\nmemory_budget = 1000.0"),
        &["lattice too large", "60 nodes"],
    );
    // Sizes whose node count overflows are refused, not allocated.
    expect(
        &with(
            "divisions = [4, 2, 3]",
            "divisions = [4000000, 4000000, 4000000]",
        ),
        &["lattice too large"],
    );
}

#[test]
fn unknown_keys_name_the_key_and_line() {
    let msg = err_of(&with("mass = 0.5", "mass = 0.5\nmas = 0.4"));
    assert!(msg.contains("unknown field `mas`"), "{msg}");
    assert!(msg.contains("line 6"), "{msg}");
    assert!(msg.contains("test.toml"), "{msg}");
    let msg = err_of(&with("lambda = 100.0", "lambda = 100.0\nradius = 3.0"));
    assert!(
        msg.contains("unknown field `radius`") && msg.contains("line 20"),
        "{msg}"
    );
}

#[test]
fn other_mistakes() {
    expect(
        &with("nodes = \"-x\"", "nodes = \"left\""),
        &["constraint[0] (left).nodes", "not a node set"],
    );
    expect(
        &with("nodes = \"-x\"", "nodes = [0, 999]"),
        &["node index 999 is out of range", "60 nodes"],
    );
    expect(
        &with("kind = \"fixed\"", "kind = \"moving\""),
        &["keyframes", "moving constraint needs"],
    );
    expect(
        &with("name = \"plate\"", "name = \"left\""),
        &["\"left\" is used twice"],
    );
    expect(
        &with("normal = [-1.0, 0.0, 0.0]", "normal = [0.0, 0.0, 0.0]"),
        &["shape.normal", "zero length"],
    );
    expect(
        &with("every = 1e-3", "every = 1.5e-4"),
        &["output.every", "whole number of dt"],
    );
    expect(
        &with("mu = 1.0", "mu = -1.0"),
        &["tool[0] (plate).mu", "negative"],
    );
    expect(
        &with("dt = 1e-4", "dt = 1e-4\nsubsteps = 0"),
        &["simulation.substeps"],
    );
    expect(
        &with("dt = 1e-4", "dt = 1e-4\ngravity = \"down\""),
        &["gravity", "false, true"],
    );
    let overlap =
        format!("{BASE}\n[[constraint]]\nname = \"again\"\nnodes = \"-z\"\nkind = \"fixed\"\n");
    expect(&overlap, &["already constrained by \"left\""]);
    let moduli = with(
        "k = 40.0\nc1 = 2.0\nc2 = 30.0",
        "young = 4000.0\neta1 = 20.0\neta2 = 300.0",
    )
    .replace("divisions = [4, 2, 3]", "divisions = [4, 2, 0]");
    expect(&moduli, &["moduli need a 3D lattice"]);
}

#[test]
fn errors_are_the_library_enum() {
    let e = Scene::from_toml_str("[object]\n", "x").unwrap_err();
    assert!(matches!(e, Error::SceneParse { .. }));
}

#[test]
fn a_relative_mesh_path_is_the_scene_files_and_the_mesh_is_read_once() {
    // The scene and its mesh in a folder of their own; the working directory is elsewhere.
    let dir = std::env::temp_dir().join(format!("rheotouch_mesh_rel_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mesh = dir.join("cube.stl");
    std::fs::copy(
        concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/cube_10mm.stl"),
        &mesh,
    )
    .unwrap();
    let mut text = rheotouch::scene::DEFAULT_SCENE_TOML.to_string();
    text = text.replacen("substeps = 1", "substeps = \"auto\"", 1);
    text.push_str(
        "\n[[tool]]\nname = \"stamp\"\nshape = { kind = \"mesh\", path = \"cube.stl\", scale = 0.001 }\n\
         penalty = \"volume\"\nvoxel = 0.002\nlambda = 1e6\nmu = 0.5\n\
         keyframes = [[0.0, 0.05, 0.025, 0.08]]\n",
    );
    let path = dir.join("scene.toml");
    std::fs::write(&path, &text).unwrap();
    let scene = rheotouch::Scene::from_path(&path).unwrap_or_else(|e| panic!("{e}"));
    // The loader keeps the scene as written: "auto" is the model's to resolve.
    assert!(matches!(
        scene.simulation.substeps,
        rheotouch::scene::Substeps::Auto(_)
    ));
    // Resolved before use: against the scene's folder, not the working directory.
    let rheotouch::scene::ShapeSpec::Mesh { path: p, .. } = &scene.tools.last().unwrap().shape
    else {
        panic!("not a mesh")
    };
    assert_eq!(std::path::Path::new(p), mesh.as_path());
    // Read once, when the model is built (its "auto" substeps build it twice): a second
    // model builds with the file gone.
    assert!(scene.meshes.is_empty());
    let model = rheotouch::Model::from_scene(&scene).unwrap_or_else(|e| panic!("{e}"));
    assert!(model.substeps_auto);
    assert_eq!(scene.meshes.len(), 1);
    std::fs::remove_file(&mesh).unwrap();
    rheotouch::Model::from_scene(&scene).unwrap_or_else(|e| panic!("{e}"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_haptic_coupling_and_buttons_are_refused_with_the_key() {
    let haptic = |body: &str| format!("{BASE}[haptic]\n{body}\n");
    expect(&haptic("tool_mass = -0.01"), &["haptic.tool_mass", "kg"]);
    expect(
        &haptic("tool_mass = 1e300"),
        &["haptic.tool_mass", "at most 10 kg", "1e300"],
    );
    expect(
        &haptic("max_lag = 1e300"),
        &["haptic.max_lag", "at most 60 s"],
    );
    expect(
        &haptic("ramp_in = -1"),
        &["haptic.ramp_in", "0 to 60 s", "-1"],
    );
    expect(&haptic("ramp_in = nan"), &["haptic.ramp_in", "0 to 60 s"]);
    assert!(
        Scene::from_toml_str(
            &haptic("ramp_in = 0.0\nmax_lag = 60.0\ntool_mass = 10.0"),
            "t"
        )
        .is_ok()
    );
    expect(&haptic("max_torque = 0.0"), &["haptic.max_torque", "N*m"]);
    expect(
        &haptic("clutch_button = 40"),
        &["haptic.clutch_button", "1 to 32"],
    );
    expect(
        &haptic("clutch_button = 2\npause_button = 2"),
        &["haptic.pause_button", "clutch button"],
    );
    expect(
        &haptic("coupling = \"springy\""),
        &["coupling", "direct", "virtual"],
    );
    // Good values pass.
    let ok =
        haptic("coupling = \"virtual\"\ntool_mass = 0.01\nclutch_button = 0\npause_button = 1");
    Scene::from_toml_str(&ok, "ok").unwrap();
}

/// A voxel that cannot resolve its tool (fewer than two across the smallest extent) is
/// refused when the model is built, with the rule and the largest voxel that would do; two
/// across is accepted.
#[test]
fn a_voxel_too_coarse_for_its_tool_is_refused_with_the_rule() {
    let with_tool = |shape: &str, voxel: f64| {
        let mut text = rheotouch::scene::DEFAULT_SCENE_TOML.to_string();
        text.push_str(&format!(
            "\n[[tool]]\nname = \"prism\"\nshape = {shape}\npenalty = \"volume\"\n\
             voxel = {voxel}\nlambda = 2e6\nmu = 1.0\nkeyframes = [[0.0, 0.106, 0.025, 0.035]]\n"
        ));
        Scene::from_toml_str(&text, "t").and_then(|s| Model::from_scene(&s).map(|_| ()))
    };
    let prism = "{ kind = \"box\", size = [0.012, 0.01, 0.01] }";
    let e = with_tool(prism, 0.05).unwrap_err().to_string();
    for part in [
        "tool[2] (prism).voxel",
        "does not resolve the box",
        "0.01 m across",
        "voxel <= 0.005 m",
    ] {
        assert!(e.contains(part), "no {part:?} in {e}");
    }
    assert!(
        with_tool(prism, 0.005).is_ok(),
        "two voxels across are enough"
    );
    let e = with_tool("{ kind = \"sphere\", radius = 0.004 }", 0.0041)
        .unwrap_err()
        .to_string();
    assert!(e.contains("sphere") && e.contains("0.008 m across"), "{e}");
    let capsule = "{ kind = \"capsule\", radius = 0.002, length = 0.02 }";
    assert!(
        with_tool(capsule, 0.003).is_err(),
        "a capsule's smallest extent is its diameter"
    );
}
