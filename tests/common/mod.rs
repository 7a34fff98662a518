//! Helpers shared by the integration tests.
#![allow(dead_code)]

use rheotouch::{CpuStepper, Model, Scene};

/// The `rheotouch` binary of this build.
pub fn bin() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_rheotouch"))
}

/// A fresh, empty scratch folder for test `name` of the test binary `tag`.
pub fn scratch(tag: &str, name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("rheotouch-{tag}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The default scene's text, as `rheotouch scene` prints it, with its duration set (s).
pub fn default_scene_text(duration_s: f64) -> String {
    let out = bin().arg("scene").output().unwrap();
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("duration = 5.0"));
    text.replace("duration = 5.0", &format!("duration = {duration_s}"))
}

/// [`default_scene_text`] written to `dir/scene.toml`; returns its path.
pub fn default_scene_file(dir: &std::path::Path, duration_s: f64) -> std::path::PathBuf {
    let p = dir.join("scene.toml");
    std::fs::write(&p, default_scene_text(duration_s)).unwrap();
    p
}

/// Edge of the block of [`block_scene`], m.
pub const SIDE: f64 = 0.04;

/// A 4 cm cube in 4 x 4 x 4 cells with one extra tool table; all nodes fixed when `fixed`.
pub fn block_scene(tool: &str, fixed: bool) -> Scene {
    let constraint = if fixed {
        "[[constraint]]\nname = \"hold\"\nnodes = \"all\"\nkind = \"fixed\"\n"
    } else {
        ""
    };
    let text = format!(
        r#"
[object]
size = [{SIDE}, {SIDE}, {SIDE}]
divisions = [4, 4, 4]
mass = 0.1
[material]
k = 100.0
c1 = 0.1
c2 = 10.0
{constraint}
[[tool]]
{tool}
[simulation]
dt = 1e-4
duration = 0.01
"#
    );
    scene(&text)
}

/// Parses and validates a scene, panicking with the error on failure.
pub fn scene(toml: &str) -> Scene {
    Scene::from_toml_str(toml, "test").unwrap_or_else(|e| panic!("{e}"))
}

/// A 5 mm sphere (0.5 mm voxels, `lambda` N/m^3, `mu` 0.5 N*s/m) pressed 3 mm over 0.3 s
/// into the middle of the top face of the default block (the paper's moduli, the `-z`
/// face held) on `divisions` intervals, then held until 0.6 s; `simulation` is the
/// `[simulation]` table's body, and samples come every millisecond.
pub fn sphere_press(divisions: [u64; 3], lambda: f64, simulation: &str) -> Scene {
    scene(&format!(
        r#"
        [object]
        size = [0.10, 0.05, 0.07]
        divisions = [{}, {}, {}]
        mass = 0.510
        [material]
        young = 10800.0
        eta1 = 54.0
        eta2 = 8100.0
        [[constraint]]
        name = "base"
        nodes = "-z"
        kind = "fixed"
        [[tool]]
        name = "sphere"
        shape = {{ kind = "sphere", radius = 0.005 }}
        keyframes = [[0.0, 0.05, 0.025, 0.075], [0.3, 0.05, 0.025, 0.072], [0.6, 0.05, 0.025, 0.072]]
        penalty = "volume"
        voxel = 0.0005
        lambda = {lambda}
        mu = 0.5
        [simulation]
        {simulation}
        [output]
        every = 1e-3
        "#,
        divisions[0], divisions[1], divisions[2]
    ))
}

/// A stepper for a scene.
pub fn stepper(scene: &Scene) -> CpuStepper {
    CpuStepper::new(Model::from_scene(scene).unwrap_or_else(|e| panic!("{e}")))
}

/// The default scene with its duration shortened to `duration_s`.
pub fn default_scene_until(duration_s: f64) -> Scene {
    let mut s = Scene::default_scene();
    s.simulation.duration = duration_s;
    s
}

/// A small deterministic PRNG (SplitMix64) for reproducible initial conditions.
pub struct SplitMix(pub u64);

impl SplitMix {
    /// Next value uniform in [-1, 1).
    pub fn next_signed(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

/// Records that the running test skipped (a part of) itself because `what` is missing
/// (`why`): prints `skipped: <test>: <what> (<why>)` on stderr and adds the test's name to
/// `skipped.txt` in cargo's test scratch folder, which `scripts/test.sh` counts as
/// skipped, not passed. In CI (the `CI` variable set) a thing CI installs (`ci_installs`:
/// the GPU adapter, Xvfb, `/dev/full`) must be there: the skip is a failure.
pub fn skip(what: &str, why: &str, ci_installs: bool) {
    let name = std::thread::current()
        .name()
        .unwrap_or("a test")
        .to_string();
    if ci_installs && std::env::var_os("CI").is_some() {
        panic!("CI must have {what} (scripts/test.sh installs it): {why}");
    }
    eprintln!("skipped: {name}: {what} ({why})");
    let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("skipped.txt");
    if let Ok(mut f) = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
    {
        use std::io::Write;
        let _ = writeln!(f, "{name}");
    }
}

/// The GPU adapter, shared by the tests of one binary. In CI a missing adapter fails the
/// test; elsewhere the GPU half of a test is skipped and recorded ([`skip`]).
pub fn gpu() -> Option<std::sync::Arc<rheotouch::gpu::GpuContext>> {
    let ctx = adapter();
    if ctx.is_none() {
        skip("a GPU adapter", "none found", true);
    }
    ctx
}

fn adapter() -> Option<std::sync::Arc<rheotouch::gpu::GpuContext>> {
    static CTX: std::sync::OnceLock<Option<std::sync::Arc<rheotouch::gpu::GpuContext>>> =
        std::sync::OnceLock::new();
    CTX.get_or_init(|| match rheotouch::gpu::GpuContext::new() {
        Ok(c) => Some(std::sync::Arc::new(c)),
        Err(e) => {
            if std::env::var_os("CI").is_some() {
                panic!(
                    "CI must have a GPU adapter (lavapipe: apt-get install mesa-vulkan-drivers): {e}"
                );
            }
            eprintln!("no GPU adapter, the GPU halves of tests are skipped: {e}");
            None
        }
    })
    .clone()
}

/// Every backend and integrator a hard case runs on: the CPU and (when there is an
/// adapter) the GPU, each with the symplectic integrator at the scene's step and the
/// implicit one at `implicit_dt_factor` times it (the larger steps it is for).
pub fn variants(
    scene: &Scene,
    implicit_dt_factor: f64,
) -> Vec<(String, Scene, Box<dyn rheotouch::Stepper>)> {
    variants_on(scene, implicit_dt_factor, true)
}

/// [`variants`], the GPU ones only when `with_gpu` (a CPU-only test asks for none, and
/// records no GPU skip).
pub fn variants_on(
    scene: &Scene,
    implicit_dt_factor: f64,
    with_gpu: bool,
) -> Vec<(String, Scene, Box<dyn rheotouch::Stepper>)> {
    use rheotouch::scene::IntegratorKind;
    let mut out: Vec<(String, Scene, Box<dyn rheotouch::Stepper>)> = Vec::new();
    let gpu = if with_gpu { gpu() } else { None };
    for kind in [IntegratorKind::Symplectic, IntegratorKind::Implicit] {
        let mut s = scene.clone();
        s.simulation.integrator = kind;
        if kind == IntegratorKind::Implicit {
            s.simulation.dt *= implicit_dt_factor;
            if let Some(e) = s.output.every.as_mut() {
                *e = e.max(s.simulation.dt);
            }
        }
        let model = Model::from_scene(&s).unwrap_or_else(|e| panic!("{e}"));
        out.push((
            format!("cpu {}", kind.name()),
            s.clone(),
            Box::new(CpuStepper::new(model.clone())),
        ));
        if let Some(ctx) = &gpu {
            let st = rheotouch::gpu::GpuStepper::new(ctx.clone(), model)
                .unwrap_or_else(|e| panic!("{e}"));
            out.push((format!("gpu {}", kind.name()), s, Box::new(st)));
        }
    }
    out
}

/// A 4 x 4 x 2 cm block of 4 x 4 x 2 cells resting on a floor at z = 0 with Coulomb
/// friction `mu_c`, gravity (9.81 m/s^2) tilted by `theta` (rad) in the x-z plane: the
/// same as a floor tilted by theta.
pub fn slope_scene(theta: f64, mu_c: f64, integrator: &str, dt: f64, duration: f64) -> Scene {
    scene(&format!(
        r#"
        [object]
        size = [0.04, 0.04, 0.02]
        divisions = [4, 4, 2]
        mass = 0.05
        [material]
        k = 200.0
        c1 = 0.5
        c2 = 50.0
        [floor]
        point = [0.0, 0.0, 0.0]
        lambda = 500.0
        mu = 0.5
        friction = {mu_c}
        [simulation]
        dt = {dt:e}
        duration = {duration}
        gravity = [{gx:e}, 0.0, {gz:e}]
        integrator = "{integrator}"
        "#,
        gx = -9.81 * theta.sin(),
        gz = -9.81 * theta.cos(),
    ))
}

/// A 4 cm cube under gravity, no floor, gripped at mid-height by two tools pressed into
/// its -x and +x faces by `press` m from the start: `volume` boxes (1 x 2 x 2 cm,
/// `lambda` 3e6 N/m^3) or `distance` points (at the middle of a face, 1000 N/m); mass
/// 0.05 kg, both tools with `friction` (a TOML value) and `mu` 0.5 N*s/m.
pub fn grip_scene(kind: &str, friction: &str, integrator: &str, dt: f64, press: f64) -> Scene {
    let tool = |name: &str, x: f64| match kind {
        "volume" => format!(
            r#"
            [[tool]]
            name = "{name}"
            shape = {{ kind = "box", size = [0.01, 0.02, 0.02] }}
            keyframes = [[0.0, {x}, 0.02, 0.02]]
            penalty = "volume"
            voxel = 0.001
            lambda = 3.0e6
            mu = 0.5
            friction = {friction}
            "#
        ),
        _ => format!(
            r#"
            [[tool]]
            name = "{name}"
            shape = {{ kind = "point" }}
            keyframes = [[0.0, {x}, 0.025, 0.025]]
            penalty = "distance"
            lambda = 1000.0
            mu = 0.5
            friction = {friction}
            "#
        ),
    };
    let (xl, xr) = match kind {
        "volume" => (press - 0.005, 0.04 - press + 0.005),
        _ => (press, 0.04 - press),
    };
    scene(&format!(
        r#"
        [object]
        size = [0.04, 0.04, 0.04]
        divisions = [4, 4, 4]
        mass = 0.05
        [material]
        young = 20000.0
        eta1 = 50.0
        eta2 = 2.0e6
        {left}
        {right}
        [simulation]
        dt = {dt:e}
        duration = 2.0
        gravity = [0.0, 0.0, -9.81]
        integrator = "{integrator}"
        "#,
        left = tool("left", xl),
        right = tool("right", xr),
    ))
}

/// Builds a fake vendor library from `tests/data/{source}` with gcc as
/// `lib{name}-{tag}.so`, one copy per `tag` (each copy has its own state).
fn fake_library(source: &str, name: &str, tag: &str, libs: &[&str]) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "rheotouch-fake{}-{}",
        name.to_lowercase(),
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join(format!("lib{name}-{tag}.so"));
    let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(source);
    let st = std::process::Command::new("gcc")
        .args(["-shared", "-fPIC", "-O2", "-o"])
        .arg(&out)
        .arg(src)
        .args(libs)
        .status()
        .unwrap_or_else(|e| panic!("gcc (the test suite builds a fake lib{name} with it): {e}"));
    assert!(st.success());
    out
}

/// Builds the fake OpenHaptics library (`tests/data/fake_hd.c`), one copy per `tag` (its
/// log goes where `FAKE_HD_LOG` says when it is called).
pub fn fake_libhd(tag: &str) -> std::path::PathBuf {
    fake_library("fake_hd.c", "HD", tag, &["-lpthread", "-lm"])
}

/// Builds the fake Force Dimension library (`tests/data/fake_dhd.c`), one copy per `tag`
/// (its log goes where `FAKE_DHD_LOG` says).
pub fn fake_libdhd(tag: &str) -> std::path::PathBuf {
    fake_library("fake_dhd.c", "dhd", tag, &["-lm"])
}

/// The sRGB encoding (0 to 255) of a linear colour channel, as the renderer's sRGB
/// target stores it.
pub fn srgb(c: f64) -> f64 {
    let c = c.clamp(0.0, 1.0);
    255.0
        * if c <= 0.003_130_8 {
            12.92 * c
        } else {
            1.055 * c.powf(1.0 / 2.4) - 0.055
        }
}
