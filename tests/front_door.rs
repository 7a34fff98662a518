//! The front door, `Simulation::open`: the backend rule (cpu is the f64 reference, gpu
//! insists on an adapter, auto takes only a hardware one), the notices it returns, the
//! validation of a scene changed in code, and that what it opens steps exactly as the
//! backend built by hand does.

mod common;

use rheotouch::scene::{AutoWord, Substeps};
use rheotouch::{Backend, CpuStepper, Error, GpuSource, Model, Notice, Scene, Simulation, Stepper};

/// The CPU through the front door is the CPU stepper built by hand, to the bit, and says
/// nothing (no adapter was looked for).
#[test]
fn cpu_is_the_reference_stepper_and_opens_silently() {
    let scene = common::default_scene_until(0.05);
    let sim = Simulation::open(&scene, Backend::Cpu).unwrap();
    assert!(sim.notices.is_empty(), "{:?}", sim.notices);
    let mut door = sim.into_stepper();
    let mut hand = CpuStepper::new(Model::from_scene(&scene).unwrap());
    assert_eq!(door.backend_name(), hand.backend_name());
    door.advance(300).unwrap();
    hand.advance(300).unwrap();
    let (a, b) = (door.sample().unwrap(), hand.sample().unwrap());
    assert!(a.tool_force_n[0][0] != 0.0, "the plates press by 0.03 s");
    assert_eq!(a.time_s.to_bits(), b.time_s.to_bits());
    for (fa, fb) in a.tool_force_n.iter().zip(&b.tool_force_n) {
        for k in 0..3 {
            assert_eq!(fa[k].to_bits(), fb[k].to_bits(), "force {fa:?} vs {fb:?}");
        }
    }
}

/// Backend names: the three words round-trip, case and spaces aside; anything else is an
/// error naming the option and the words allowed.
#[test]
fn backend_names_round_trip_and_unknown_ones_are_refused() {
    for b in [Backend::Auto, Backend::Gpu, Backend::Cpu] {
        assert_eq!(b.name().parse::<Backend>().unwrap(), b);
        assert_eq!(
            format!(" {} ", b.name().to_uppercase())
                .parse::<Backend>()
                .unwrap(),
            b
        );
    }
    let e = "cuda".parse::<Backend>().unwrap_err().to_string();
    assert!(e.contains("backend") && e.contains("\"cuda\""), "{e}");
    assert!(
        e.contains("auto") && e.contains("cpu") && e.contains("gpu"),
        "{e}"
    );
}

/// A scene changed in code is validated at the door as a loaded one is: a negative mass,
/// a NaN step and zero substeps are refused with the key that has them, on every backend.
#[test]
fn a_scene_changed_in_code_is_validated() {
    type Change = fn(&mut Scene);
    let cases: [(&str, Change); 3] = [
        ("object.mass", |s| s.object.mass = -1.0),
        ("simulation.dt", |s| s.simulation.dt = f64::NAN),
        ("simulation.substeps", |s| {
            s.simulation.substeps = Substeps::Count(0)
        }),
    ];
    for (field, change) in cases {
        let mut scene = Scene::default_scene();
        change(&mut scene);
        for backend in [Backend::Cpu, Backend::Auto, Backend::Gpu] {
            match Simulation::open(&scene, backend) {
                Err(Error::Invalid { field: f, message }) => {
                    assert_eq!(f, field, "{message}");
                    assert!(!message.is_empty());
                }
                Err(e) => panic!("{field} on {backend:?}: not an invalid-scene error: {e}"),
                Ok(_) => panic!("{field} on {backend:?}: opened"),
            }
        }
    }
}

/// `substeps = "auto"` is resolved when the model is built and said in a notice: the
/// count times the step is `dt`, and the step is under 0.9 of the critical step while one
/// substep fewer would not be.
#[test]
fn auto_substeps_are_resolved_and_reported() {
    let mut scene = common::default_scene_until(0.01);
    scene.simulation.dt = 1e-3;
    scene.simulation.substeps = Substeps::Auto(AutoWord::Auto);
    assert_eq!(scene.simulation.substeps.count(), None);
    let sim = Simulation::open(&scene, Backend::Cpu).unwrap();
    let [
        Notice::AutoSubsteps {
            count,
            step_s,
            critical_s,
        },
    ] = sim.notices.as_slice()
    else {
        panic!("one AutoSubsteps notice expected: {:?}", sim.notices);
    };
    let (count, step_s, critical_s) = (*count, *step_s, *critical_s);
    assert!(
        count > 1,
        "1 ms is over the default lattice's critical step"
    );
    assert!((count as f64 * step_s - 1e-3).abs() < 1e-15);
    assert!(step_s <= 0.9 * critical_s);
    assert!(1e-3 / (count - 1) as f64 > 0.9 * critical_s);
    assert_eq!(sim.stepper.model().substeps, count);
    let line = sim.notices[0].to_string();
    assert!(line.contains(&format!("{count} per dt")), "{line}");
}

/// `auto` never fails for want of an adapter and never takes a software one: with no
/// adapter it says so and runs on the CPU; with lavapipe it says that and runs on the CPU;
/// with a hardware adapter it names it and runs on the GPU.
#[test]
fn auto_takes_only_a_hardware_adapter() {
    let scene = common::default_scene_until(0.01);
    let sim = Simulation::open(&scene, Backend::Auto).unwrap();
    let name = sim.stepper.backend_name();
    match sim.notices.as_slice() {
        [Notice::NoAdapter { fallback, .. }] => {
            assert!(name.starts_with("cpu"), "{name}");
            assert!(fallback.contains("CPU"), "{fallback}");
        }
        [Notice::SoftwareAdapter(d)] => {
            assert!(name.starts_with("cpu"), "{name}");
            assert!(sim.notices[0].to_string().contains("--backend gpu"), "{d}");
        }
        [Notice::Adapter(d)] => assert!(!name.starts_with("cpu"), "{name} with {d}"),
        other => panic!("one adapter notice expected: {other:?}"),
    }
}

/// `gpu` insists: on the shared test adapter (lavapipe in CI) it opens the GPU stepper and
/// names the adapter, whatever kind it is.
#[test]
fn gpu_opens_the_adapter_it_is_given() {
    let Some(ctx) = common::gpu() else { return };
    let scene = common::default_scene_until(0.01);
    let sim = Simulation::open_with(&scene, Backend::Gpu, GpuSource::Context(ctx.clone())).unwrap();
    assert!(!sim.stepper.backend_name().starts_with("cpu"));
    assert!(sim.stepper.gpu().is_some());
    assert_eq!(sim.notices, vec![Notice::Adapter(ctx.describe())]);
    // auto with the same (software or hardware) adapter follows the rule above.
    let auto =
        Simulation::open_with(&scene, Backend::Auto, GpuSource::Context(ctx.clone())).unwrap();
    let software = ctx.info.device_type == wgpu::DeviceType::Cpu;
    assert_eq!(auto.stepper.backend_name().starts_with("cpu"), software);
}
