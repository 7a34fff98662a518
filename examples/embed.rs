//! Embedding rheotouch in a program: open a scene through the front door, step it, read the
//! force on a tool, then set that tool's pose from outside (as a haptic device does) and
//! feel the object push back harder. Run: `cargo run --release --example embed`.

use rheotouch::{Backend, Scene, Simulation, ToolState};

fn main() -> rheotouch::Result<()> {
    // The paper's experiment: two plates squeeze a 10 x 5 x 7 cm block of dough.
    let scene = Scene::default_scene();
    // Auto: a hardware GPU where there is one, else the CPU; the notices say which.
    let sim = Simulation::open(&scene, Backend::Auto)?;
    for notice in &sim.notices {
        eprintln!("{notice}");
    }
    let mut stepper = sim.into_stepper();
    println!("backend: {}", stepper.backend_name());

    // Half a second of the keyframed press (the left plate moves 2 cm/s in +x).
    let steps = |seconds: f64, h_s: f64| (seconds / h_s).round() as u64;
    stepper.advance(steps(0.5, stepper.step_s()))?;
    let tool = stepper
        .model()
        .tool_names()
        .iter()
        .position(|&n| n == "plate_left")
        .expect("the default scene has plate_left");
    let before = stepper.sample()?;
    let f0 = before.tool_force_n[tool][0].abs();
    println!("t = {:.3} s: |F_x| on plate_left {f0:.4} N", before.time_s);

    // Take the plate over: 2 mm deeper than its keyframes put it (x = 10 mm at 0.5 s),
    // held still there.
    let pose = ToolState::at_position([0.012, 0.025, 0.035], [0.0; 3], stepper.time_s());
    stepper.set_tool_state(tool, Some(pose));
    stepper.advance(steps(0.1, stepper.step_s()))?;
    let after = stepper.sample()?;
    let f1 = after.tool_force_n[tool][0].abs();
    println!(
        "t = {:.3} s: |F_x| on plate_left {f1:.4} N (held 2 mm deeper)",
        after.time_s
    );

    if !(f1 > f0 && after.is_finite()) {
        return Err(rheotouch::Error::BadOption {
            option: "example".into(),
            message: format!("pressing deeper should push back harder: {f0} N, then {f1} N"),
        });
    }
    Ok(())
}
