//! Hard cases for contact and the lattice: fast and passing-through tools, a tool starting
//! inside, cells inverted by a large compression, the smallest lattices. Each runs on every
//! backend and integrator (`common::variants`: CPU and GPU, symplectic at the scene's step
//! and implicit at a larger one) and must stay finite and bounded, or stop with a clear
//! error (never a panic, never a NaN in the record). The material and time-step cases are
//! in `tests/stability.rs`.

mod common;

use rheotouch::{Error, Sample, Scene};

/// Runs `scene` on every variant, handing each outcome to `check` with the variant's name.
fn run_all(
    scene: &Scene,
    implicit_dt_factor: f64,
    check: impl Fn(&str, &Scene, Result<Vec<Sample>, Error>),
) {
    for (name, s, mut st) in common::variants(scene, implicit_dt_factor) {
        let r = rheotouch::run::record_samples(&s, st.as_mut()).map(|(x, _)| x);
        check(&name, &s, r);
    }
}

fn all_finite(samples: &[rheotouch::Sample]) -> bool {
    samples.iter().all(|s| s.is_finite())
}

/// The 4 cm block, free (no constraint), with a tool table.
fn free_block(tool: &str, duration: f64) -> Scene {
    let mut s = common::block_scene(tool, false);
    s.simulation.duration = duration;
    s
}

/// The 4 cm block held at its -x and +x faces, with a tool table.
fn held_block(tool: &str, duration: f64) -> Scene {
    let mut s = free_block(tool, duration);
    for (name, face) in [("hold_minus_x", "-x"), ("hold_plus_x", "+x")] {
        s.constraints.push(rheotouch::scene::ConstraintSpec {
            name: name.into(),
            nodes: rheotouch::scene::NodeSelector::Named(face.into()),
            kind: rheotouch::scene::ConstraintKind::Fixed,
            keyframes: None,
        });
    }
    s.validate().unwrap();
    s
}

#[test]
fn tools_at_one_metre_per_second_and_passing_right_through() {
    // A sphere driven through the whole (held) block at 1 m/s, 0.1 mm per step.
    let sphere = "name = \"ball\"\nshape = { kind = \"sphere\", radius = 0.006 }\n\
                  keyframes = [[0.0, 0.02, 0.02, 0.05], [0.08, 0.02, 0.02, -0.03]]\n\
                  penalty = \"volume\"\nlambda = 2e5\nmu = 0.1\nvoxel = 1e-3\n";
    // A point driven through at 1 m/s.
    let point = "name = \"probe\"\nshape = { kind = \"point\" }\n\
                 keyframes = [[0.0, 0.021, 0.019, 0.05], [0.08, 0.021, 0.019, -0.03]]\n\
                 penalty = \"distance\"\nlambda = 200.0\nmu = 0.1\n";
    for tool in [sphere, point] {
        // The implicit runs take 0.5 mm steps.
        run_all(&held_block(tool, 0.1), 5.0, |name, _, r| match r {
            Ok(samples) => {
                assert!(all_finite(&samples), "{name}");
                let peak = samples.iter().map(|x| x.peak_force_n()).fold(0.0, f64::max);
                assert!(peak > 0.0, "{name}: the tool never touched: {tool}");
                // Once through and gone, the tool feels nothing.
                assert_eq!(samples.last().unwrap().tool_force_n[0], [0.0; 3], "{name}");
            }
            Err(e @ Error::Diverged { .. }) => {
                panic!("{name}: a 1 m/s tool made the block diverge: {e}")
            }
            Err(e) => panic!("{name}: {e}"),
        });
    }
}

#[test]
fn a_tool_starting_inside_pushes_out() {
    let tool = "name = \"ball\"\nshape = { kind = \"sphere\", radius = 0.004 }\n\
                keyframes = [[0.0, 0.02, 0.02, 0.035]]\n\
                penalty = \"volume\"\nlambda = 2e5\nmu = 0.1\nvoxel = 1e-3\n";
    run_all(&free_block(tool, 0.05), 10.0, |name, _, r| {
        let samples = r.unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(all_finite(&samples), "{name}");
        // The first sample sees the ball inside, pushed up through the nearest side (the
        // top); f32 on the GPU leaves a sideways residue of roundoff size.
        let f = samples[0].tool_force_n[0];
        assert!(f[2] > 0.0 && f[0].abs() < 1e-5 * f[2], "{name}: {f:?}");
    });
}

#[test]
fn compression_that_inverts_cells_stays_finite() {
    // Two plates squeeze the block to a tenth of its height in 0.1 s, with a prism pressed in
    // from the side: cells next to the plates fold over. Soft links, so nothing resists.
    let text = r#"
[object]
size = [0.04, 0.04, 0.04]
divisions = [4, 4, 4]
mass = 0.1
[material]
k = 5.0
c1 = 0.05
c2 = 5.0
[[tool]]
name = "bottom"
shape = { kind = "plate", normal = [0.0, 0.0, 1.0] }
keyframes = [[0.0, 0.0, 0.0, 0.0], [0.1, 0.0, 0.0, 0.018]]
penalty = "nodes"
lambda = 500.0
mu = 0.1
[[tool]]
name = "top"
shape = { kind = "plate", normal = [0.0, 0.0, -1.0] }
keyframes = [[0.0, 0.0, 0.0, 0.04], [0.1, 0.0, 0.0, 0.022]]
penalty = "nodes"
lambda = 500.0
mu = 0.1
[[tool]]
name = "prism"
shape = { kind = "box", size = [0.02, 0.01, 0.01] }
keyframes = [[0.0, 0.05, 0.02, 0.02], [0.1, 0.035, 0.02, 0.02]]
penalty = "volume"
lambda = 1e5
mu = 0.1
voxel = 1e-3
[simulation]
dt = 1e-4
duration = 0.15
"#;
    run_all(&common::scene(text), 10.0, |name, _, r| match r {
        Ok(samples) => assert!(all_finite(&samples), "{name}"),
        // Divergence is an acceptable outcome only as the clear error, never a NaN.
        Err(Error::Diverged { what, .. }) => assert!(!what.is_empty(), "{name}"),
        Err(e) => panic!("{name}: {e}"),
    });
}

#[test]
fn the_smallest_lattices_run() {
    // One cell, with a volume tool in it.
    let one = r#"
[object]
size = [0.01, 0.01, 0.01]
divisions = [1, 1, 1]
mass = 0.008
[material]
k = 50.0
c1 = 0.1
c2 = 10.0
[[tool]]
name = "ball"
shape = { kind = "sphere", radius = 0.003 }
keyframes = [[0.0, 0.005, 0.005, 0.012], [0.05, 0.005, 0.005, 0.009]]
penalty = "volume"
lambda = 1e5
mu = 0.0
voxel = 5e-4
[[constraint]]
name = "base"
nodes = "-z"
kind = "fixed"
[simulation]
dt = 1e-4
duration = 0.06
"#;
    run_all(&common::scene(one), 10.0, |name, _, r| {
        let samples = r.unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(all_finite(&samples), "{name}");
        let last = samples.last().unwrap();
        assert!(last.tool_force_n[0][2] > 0.0, "{name}");
        // The base carries the tool's push (plus inertia, small by now).
        assert!(last.constraint_force_n[0][2] < 0.0, "{name}");
    });

    // A chain of 1000 links, clamped at one end and pulled at the other.
    let chain = r#"
[object]
size = [1.0, 0.0, 0.0]
divisions = [1000, 0, 0]
mass = 1.0
[material]
k = 1000.0
c1 = 0.01
c2 = 10.0
[[constraint]]
name = "clamp"
nodes = "-x"
kind = "fixed"
[[constraint]]
name = "pull"
nodes = "+x"
kind = "moving"
keyframes = [[0.0, 0.0, 0.0, 0.0], [0.05, 0.01, 0.0, 0.0]]
[simulation]
dt = 1e-5
duration = 0.05
[output]
every = 1e-3
"#;
    let s = common::scene(chain);
    assert_eq!(
        rheotouch::Model::from_scene(&s).unwrap().lattice.link_count,
        1000
    );
    run_all(&s, 10.0, |name, _, r| {
        let samples = r.unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(all_finite(&samples), "{name}");
        // Pulled +x, the chain pulls the handle back (-x); the wave (about 1 m/s here) has
        // not reached the clamp 1 m away yet, so the clamp feels nothing.
        let last = samples.last().unwrap();
        let (clamp, pull) = (last.constraint_force_n[0][0], last.constraint_force_n[1][0]);
        assert!(
            pull < 0.0 && clamp.abs() < 1e-3 * pull.abs(),
            "{name}: {clamp} {pull}"
        );
    });
}

#[test]
fn a_lattice_over_the_memory_budget_is_refused() {
    let mut s = common::block_scene(
        "name = \"p\"\nshape = { kind = \"point\" }\nkeyframes = [[0.0, 0.0, 0.0, 1.0]]\npenalty = \"distance\"\nlambda = 1.0\nmu = 0.0\n",
        false,
    );
    s.object.divisions = [2000, 2000, 2000];
    let e = rheotouch::Model::from_scene(&s).unwrap_err().to_string();
    assert!(
        e.contains("lattice too large") && e.contains("memory budget"),
        "{e}"
    );
}
