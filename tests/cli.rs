//! The `rheotouch` binary end to end.

mod common;

use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_rheotouch"))
}

/// Runs the binary with `args`, which must succeed, and parses each line of its output as
/// JSON; returns the rows and the output (for messages).
fn json_rows(args: &[&str]) -> (Vec<serde_json::Value>, String) {
    let (rows, stdout, _) = json_rows_and_stderr(args);
    (rows, stdout)
}

/// [`json_rows`] and what the command wrote to stderr.
fn json_rows_and_stderr(args: &[&str]) -> (Vec<serde_json::Value>, String, String) {
    let out = bin().args(args).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{stdout}{stderr}");
    let rows = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    (rows, stdout, stderr)
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rheotouch-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn short_default(dir: &std::path::Path, duration: f64) -> PathBuf {
    let out = bin().arg("scene").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("PLACEHOLDERS"),
        "the default scene says its parameters are placeholders"
    );
    let text = text.replace("duration = 5.0", &format!("duration = {duration}"));
    let p = dir.join("scene.toml");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn run_writes_csv_vtk_and_plot() {
    let d = tmp("run");
    let scene = short_default(&d, 0.2);
    let csv = d.join("f.csv");
    let out = bin()
        .args(["run"])
        .arg(&scene)
        .arg("--out")
        .arg(&csv)
        .arg("--vtk")
        .arg(d.join("vtk"))
        .arg("--plot")
        .arg(d.join("f.svg"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("steps 2000")
            && stdout.contains("steps/s")
            && stdout.contains("peak force"),
        "{stdout}"
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t,plate_left_fx,plate_left_fy,plate_left_fz,plate_left_pen,plate_right_fx,plate_right_fy,plate_right_fz,plate_right_pen"
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 201);
    assert!((rows[200][0] - 0.2).abs() < 1e-12);
    assert!(
        rows[200][1] < 0.0 && rows[200][5] > 0.0,
        "plates pushed apart: {:?}",
        rows[200]
    );
    // The chatter line: each plate's largest second difference of force between rows, of
    // its peak, as recomputed here from the rows written.
    let line = stdout
        .lines()
        .find(|l| l.starts_with("chatter ("))
        .unwrap_or_else(|| panic!("no chatter line: {stdout}"));
    for (name, col) in [("plate_left", 1), ("plate_right", 5)] {
        let norm = |r: &Vec<f64>| (r[col].powi(2) + r[col + 1].powi(2) + r[col + 2].powi(2)).sqrt();
        let peak = rows.iter().map(norm).fold(0.0, f64::max);
        let (mut worst, mut at) = (0.0f64, 0.0);
        for w in rows.windows(3) {
            let d = (0..3)
                .map(|k| (w[2][col + k] - 2.0 * w[1][col + k] + w[0][col + k]).powi(2))
                .sum::<f64>()
                .sqrt();
            if d > worst {
                (worst, at) = (d, w[1][0]);
            }
        }
        let expect = format!(
            "{name} {:.2} % of {:.4} N at t = {:.3} s",
            100.0 * worst / peak,
            peak,
            at
        );
        assert!(line.contains(&expect), "{line}\nexpected {expect}");
    }
    let vtk = std::fs::read_dir(d.join("vtk")).unwrap().count();
    assert_eq!(vtk, 3, "snapshots at 0, 0.1, 0.2 s");
    let first = std::fs::read_to_string(d.join("vtk/lattice_00000.vtk")).unwrap();
    assert!(first.contains("DIMENSIONS 11 6 8") && first.contains("POINTS 528 double"));
    let svg = std::fs::read_to_string(d.join("f.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("plate_left_fx") && svg.contains("polyline"));
}

#[test]
fn bad_scene_is_a_clear_error_not_a_panic() {
    let d = tmp("bad");
    let p = d.join("bad.toml");
    let text = rheotouch::scene::DEFAULT_SCENE_TOML.replace("mass = 0.510", "mass = -0.510");
    std::fs::write(&p, text).unwrap();
    let out = bin().arg("run").arg(&p).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr.starts_with("error: invalid scene: object.mass"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"));

    let out = bin()
        .arg("run")
        .arg(d.join("missing.toml"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr.contains("missing.toml") && stderr.contains("No such file"),
        "{stderr}"
    );
}

#[test]
fn divergence_stops_with_advice_and_keeps_good_rows() {
    let d = tmp("diverge");
    let p = d.join("stiff.toml");
    // Explicit damping far beyond the stable step: c_eff * links / m >> 2 / dt.
    let text = rheotouch::scene::DEFAULT_SCENE_TOML
        .replace("c1 = 0.2 ", "c1 = 50.0 ")
        .replace("duration = 5.0", "duration = 0.5");
    std::fs::write(&p, text).unwrap();
    let csv = d.join("f.csv");
    let out = bin()
        .arg("run")
        .arg(&p)
        .arg("--out")
        .arg(&csv)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("diverged at step") && stderr.contains("smaller dt"),
        "{stderr}"
    );
    assert!(
        stderr.contains("rows computed before the error are kept"),
        "{stderr}"
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    let rows: Vec<&str> = text.lines().skip(1).collect();
    assert!(!rows.is_empty());
    for r in rows {
        for v in r.split(',') {
            let x: f64 = v.parse().unwrap();
            assert!(x.is_finite(), "garbage written: {r}");
        }
    }
}

#[test]
fn no_command_runs_the_default_scene() {
    let d = tmp("plain");
    // Without XDG_RUNTIME_DIR (as under sudo or in CI) Mesa's loader would print two
    // `error:` lines on a successful run; the binary gives it a folder of its own.
    let out = bin()
        .current_dir(&d)
        .env_remove("XDG_RUNTIME_DIR")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success());
    assert!(
        stdout.contains("paper experiment") && stdout.contains("steps 50000"),
        "{stdout}"
    );
    assert!(
        !stderr
            .lines()
            .chain(stdout.lines())
            .any(|l| l.starts_with("error")),
        "a successful run printed an error line:\n{stderr}"
    );
}

/// Whether there is a GPU adapter; without one the GPU half of the test is skipped and
/// recorded (a failure in CI).
fn have_gpu() -> bool {
    match rheotouch::gpu::GpuContext::new() {
        Ok(_) => true,
        Err(e) => {
            common::skip("a GPU adapter", &e.to_string(), true);
            false
        }
    }
}

#[test]
fn auto_backend_falls_back_to_cpu_without_an_adapter() {
    let d = tmp("fallback");
    let scene = short_default(&d, 0.05);
    // No Metal adapter exists on Linux: the search finds nothing.
    let out = bin()
        .env("WGPU_BACKEND", "metal")
        .arg("run")
        .arg(&scene)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("notice: no GPU adapter") && stderr.contains("CPU backend"),
        "{stderr}"
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("backend: cpu"));

    let out = bin()
        .env("WGPU_BACKEND", "metal")
        .args(["run", "--backend", "gpu"])
        .arg(&scene)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("error: no GPU adapter"), "{stderr}");
    assert!(!stderr.contains("panicked"));
}

#[test]
fn unknown_adapter_name_is_a_clear_error() {
    if !have_gpu() {
        return;
    }
    let d = tmp("adaptername");
    let scene = short_default(&d, 0.05);
    let out = bin()
        .env("WGPU_ADAPTER_NAME", "no-such-gpu-9000")
        .args(["run", "--backend", "gpu"])
        .arg(&scene)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("no-such-gpu-9000") && stderr.contains("matches none"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"));
}

#[test]
fn check_and_bench_run_on_both_backends() {
    if !have_gpu() {
        return;
    }
    let d = tmp("check");
    let scene = short_default(&d, 0.3);
    let out = bin().arg("check").arg(&scene).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("PASS")
            && stdout.contains("node positions")
            && stdout.contains("tolerance"),
        "{stdout}"
    );

    let csv = d.join("gpu.csv");
    let out = bin()
        .args(["run", "--backend", "gpu", "--vtk-every", "0.1", "--out"])
        .arg(&csv)
        .arg("--vtk")
        .arg(d.join("vtk"))
        .arg(&scene)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("backend: gpu (f32") && stdout.contains("wrote 301 rows"),
        "{stdout}"
    );
    assert_eq!(std::fs::read_dir(d.join("vtk")).unwrap().count(), 4);

    let (rows, stdout) = json_rows(&[
        "bench",
        "--divisions",
        "3,4,5",
        "--min-time",
        "0.05",
        "--json",
    ]);
    assert_eq!(rows.len(), 2, "{stdout}");
    for r in &rows {
        assert_eq!(r["nodes"], 120);
        assert!(r["steps_per_s"].as_f64().unwrap() > 0.0);
        assert!(r["bandwidth_gb_s"].as_f64().unwrap() > 0.0);
    }
    assert!(rows[1]["backend"].as_str().unwrap().starts_with("gpu"));
}

#[test]
fn contact_report_gives_both_penalties_and_the_growth_table() {
    let (rows, stdout) = json_rows(&[
        "bench",
        "--contact",
        "--backend",
        "cpu",
        "--min-time",
        "0.01",
        "--reference-refine",
        "1",
        "--json",
    ]);
    let table: Vec<&serde_json::Value> =
        rows.iter().filter(|r| r.get("penalty").is_some()).collect();
    assert_eq!(table.len(), 5, "{stdout}");
    for r in &table {
        let eval = r["contact_eval_us"].as_f64().unwrap();
        let step = r["lattice_step_us"].as_f64().unwrap();
        assert!(eval > 0.0 && step > 0.0, "{r}");
        // The ratio is printed for the reader; it is defined as eval / step, so comparing
        // it with that would test nothing: only that it is there and finite.
        assert!(r["eval_per_step"].as_f64().unwrap().is_finite(), "{r}");
        assert!(r["peak_n"].as_f64().unwrap() > 0.05, "{r}");
        assert!(r["mean_error_n"].as_f64().unwrap().is_finite());
    }
    // The volume run with the reference's own settings reproduces it exactly.
    let same = table
        .iter()
        .find(|r| r["penalty"] == "volume" && r["voxel_m"].as_f64() == Some(5e-4))
        .unwrap();
    assert_eq!(same["mean_error_n"].as_f64(), Some(0.0));
    let growth = rows.iter().filter(|r| r.get("refine").is_some()).count();
    assert_eq!(growth, 3);
}

#[test]
fn haptic_session_with_the_scripted_device_and_a_missing_libhd() {
    let d = tmp("haptic");
    // A coarse lattice (4 x 2 x 3 at 0.5 ms, as tests/reliability.rs's session): this test
    // is about the command's output and the missing library, not the speed, and the
    // default lattice at 0.1 ms fell behind real time in the debug build while the other
    // tests of this binary shared the two cores (7400 of 10 000 steps/s, one fresh run).
    let scene = short_default(&d, 0.4);
    let text = std::fs::read_to_string(&scene)
        .unwrap()
        .replace("divisions = [10, 5, 7]", "divisions = [4, 2, 3]")
        .replace("dt = 1e-4 ", "dt = 5e-4 ")
        // Not about keeping up: a loaded CI machine may put the physics behind real time.
        + "\n[haptic]\nmax_lag = 30.0\n";
    std::fs::write(&scene, text).unwrap();
    let (stats, ticks) = (d.join("stats.json"), d.join("ticks.csv"));
    let out = bin()
        .args(["haptic", "--backend", "cpu", "--duration", "0.4", "--stats"])
        .arg(&stats)
        .arg("--ticks")
        .arg(&ticks)
        .arg(&scene)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("servo:") && stdout.contains("pose-to-force lag"),
        "{stdout}"
    );
    let js: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    // What was written agrees with itself; how many ticks a busy machine fits into 0.4 s
    // of wall clock is the servo bench's business, not this test's.
    let ticks_run = js["ticks"].as_u64().unwrap();
    let rate = js["achieved_rate_hz"].as_f64().unwrap();
    assert!(ticks_run > 0 && rate.is_finite() && rate > 0.0, "{js}");
    assert!(js["fault"].is_null());
    let rows = std::fs::read_to_string(&ticks).unwrap();
    assert!(rows.starts_with("t,dev_x,dev_y,dev_z,x,y,z,fx,fy,fz"));
    assert_eq!(rows.lines().count() as u64, ticks_run + 1, "a row per tick");

    let out = bin()
        .args([
            "haptic",
            "--device",
            "openhaptics",
            "--libhd",
            "/nonexistent/libHD.so",
        ])
        .arg(&scene)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("cannot load the OpenHaptics library"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn sweep_writes_the_table_csv_and_plot_with_a_pareto_front() {
    let d = tmp("sweep");
    let scene = short_default(&d, 0.3);
    let out_dir = d.join("out");
    let out = bin()
        .arg("sweep")
        .arg(&scene)
        .args(["--refine", "0.5,1", "--dt", "1e-4,1e-3", "--backend", "cpu"])
        .arg("--out")
        .arg(&out_dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let md = std::fs::read_to_string(out_dir.join("sweep.md")).unwrap();
    // 2 lattices x 2 steps x 2 integrators on the CPU.
    // The scene file is scene.toml: the header and every row start alike.
    let lines = md.lines().filter(|l| l.starts_with("| scene |")).count();
    assert_eq!(lines, 1 + 8, "{md}");
    // Symplectic at 1 ms is over the default lattice's critical step: guarded, not run.
    assert!(
        md.contains("| symplectic | 1 |") && md.contains("unstable"),
        "{md}"
    );
    // The finest symplectic run at the smallest step is the reference itself: error 0.
    assert!(md.contains("0.00 (0.00)"), "{md}");
    assert!(md.contains('*'), "no Pareto front: {md}");
    assert!(md.contains("- cpu:"), "{md}");
    let csv = std::fs::read_to_string(out_dir.join("sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 9);
    assert!(csv.starts_with("scene,penalty,refinement"));
    // The plates press at a constant speed: off the contact's start the force bends
    // slowly, so between 1 ms samples its second difference is a small part of its peak.
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (status, chatter) = (col("status"), col("chatter"));
    let mut smooth = 0;
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f[status] == "ok" {
            let c: f64 = f[chatter].parse().unwrap();
            assert!((0.0..0.01).contains(&c), "chatter {c} in {line}");
            smooth += 1;
        }
    }
    assert!(smooth >= 4, "{csv}");
    let svg = std::fs::read_to_string(out_dir.join("sweep.svg")).unwrap();
    assert!(svg.contains("Pareto front") && svg.contains("<circle"));
    // A step that does not divide the output interval is refused by name.
    let out = bin()
        .arg("sweep")
        .arg(&scene)
        .args(["--dt", "3e-4", "--backend", "cpu"])
        .arg("--out")
        .arg(&out_dir)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("does not divide"));
}

/// An X server on a free display number, killed on drop.
struct Xvfb(std::process::Child, String);

impl Drop for Xvfb {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn xvfb() -> Option<Xvfb> {
    let found = std::process::Command::new("Xvfb")
        .arg("-help")
        .stderr(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .status()
        .is_ok();
    if !found {
        common::skip("Xvfb", "apt-get install xvfb", true);
        return None;
    }
    for n in 0..20u32 {
        let d = 90 + (std::process::id() + n) % 400;
        if std::path::Path::new(&format!("/tmp/.X11-unix/X{d}")).exists() {
            continue;
        }
        let child = std::process::Command::new("Xvfb")
            .args([
                format!(":{d}"),
                "-screen".into(),
                "0".into(),
                "1024x768x24".into(),
            ])
            .args(["-nolisten", "tcp"])
            .stderr(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .spawn()
            .ok()?;
        let x = Xvfb(child, format!(":{d}"));
        for _ in 0..100 {
            if std::path::Path::new(&format!("/tmp/.X11-unix/X{d}")).exists() {
                return Some(x);
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
    }
    panic!("Xvfb did not start");
}

#[test]
fn view_says_when_there_is_no_display_and_opens_a_window_under_xvfb() {
    // No display: one line naming the problem and pointing to --frames; no panic.
    let out = bin()
        .arg("view")
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("no display") && err.contains("--frames"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    if !have_gpu() {
        return;
    }
    let Some(x) = xvfb() else { return };
    let d = tmp("view");
    let stats = d.join("view.json");
    // The smoke test is about the window, not real time: a loaded CI machine running the
    // debug build may fall behind the servo loop's default 0.1 s lag limit.
    let scene = short_default(&d, 5.0);
    let mut text = std::fs::read_to_string(&scene).unwrap();
    text.push_str("\n[haptic]\nmax_lag = 30.0\n");
    std::fs::write(&scene, text).unwrap();
    for device in ["mouse", "scripted"] {
        let out = bin()
            .arg("view")
            .arg(&scene)
            .args([
                "--device",
                device,
                "--frames-limit",
                "20",
                "--size",
                "640x400",
            ])
            .arg("--stats")
            .arg(&stats)
            .arg("--csv")
            .arg(d.join("forces.csv"))
            .env("DISPLAY", &x.1)
            .env_remove("WAYLAND_DISPLAY")
            .output()
            .unwrap();
        let (so, se) = (
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr),
        );
        assert!(out.status.success(), "{device}: {so}\n{se}");
        assert!(so.contains("view: 20 frames"), "{so}");
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
        assert_eq!(v["frames"], 20);
        assert!(v["fault"].is_null(), "{v}");
        assert!(v["servo_hz"].as_f64().unwrap() > 0.0, "{v}");
        // Every character the window's overlay drew had a glyph (no empty boxes).
        assert_eq!(v["missing_glyphs"], serde_json::json!([]), "{v}");
    }
}

#[test]
fn frames_with_the_overlay() {
    // --overlay without --frames: one line saying what is missing.
    let out = bin().args(["run", "--overlay", "-q"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("--overlay") && err.contains("--frames"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    if !have_gpu() {
        return;
    }
    let d = tmp("overlay");
    let scene = short_default(&d, 0.2);
    let frames = d.join("frames");
    let out = bin()
        .arg("run")
        .arg(&scene)
        .arg("--frames")
        .arg(&frames)
        .args(["--overlay", "--frame-rate", "10", "--frame-size", "640x360"])
        .args(["--backend", "cpu", "-q"])
        .output()
        .unwrap();
    let (so, se) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "{so}{se}");
    assert!(so.contains("PNG frames"), "{so}");
    // Every character of the panel had a glyph (else a warning names them).
    assert!(!se.contains("glyph"), "{se}");
    let n = std::fs::read_dir(&frames).unwrap().count();
    assert!(n >= 2, "{n} frames");
}

#[test]
fn the_pacing_bench_reports_the_bare_loop_and_the_servo_loop_round_by_round() {
    let (rows, _) = json_rows(&[
        "bench",
        "--pacing",
        "--seconds",
        "0.3",
        "--rounds",
        "2",
        "--load",
        "1",
        "--json",
    ]);
    let kinds: Vec<(u64, &str)> = rows
        .iter()
        .map(|r| (r["round"].as_u64().unwrap(), r["kind"].as_str().unwrap()))
        .collect();
    assert_eq!(
        kinds,
        [(1, "bare"), (1, "servo"), (2, "bare"), (2, "servo")]
    );
    for r in &rows {
        // About 300 ticks at 1 kHz (the session's end is polled every 2 ms: a few more);
        // a loaded machine may lose some.
        let ticks = r["ticks"].as_u64().unwrap();
        assert!((100..=310).contains(&ticks), "{r}");
        assert_eq!(r["load_threads"], 1);
        let (p50, p99, max) = (
            r["jitter_p50_us"].as_f64().unwrap(),
            r["jitter_p99_us"].as_f64().unwrap(),
            r["jitter_max_us"].as_f64().unwrap(),
        );
        assert!(p50 <= p99 && p99 <= max, "{r}");
    }
    let bad = bin()
        .args(["bench", "--pacing", "--rounds", "0"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--rounds must be at least 1"));
}

#[test]
fn the_implicit_bench_reports_each_tolerance_with_its_force_deviation() {
    let (rows, stdout) = json_rows(&[
        "bench",
        "--implicit",
        "--backend",
        "cpu",
        "--refine",
        "1",
        "--tolerance",
        "1e-2",
        "--tolerance",
        "1e-6",
        "--min-time",
        "0.05",
        "--json",
    ]);
    assert_eq!(rows.len(), 2, "{stdout}");
    let get = |r: &serde_json::Value, k: &str| r[k].as_f64().unwrap();
    assert_eq!(get(&rows[0], "tolerance"), 1e-2);
    assert_eq!(get(&rows[1], "tolerance"), 1e-6);
    // A tighter solve takes more iterations and moves the force less from the reference
    // solve (1e-10); at 1e-6 the deviation is far under a part in a million of the peak.
    let (loose, tight) = (&rows[0], &rows[1]);
    assert!(get(tight, "cg_iterations_per_step") > get(loose, "cg_iterations_per_step"));
    let (dl, dt) = (get(loose, "force_deviation"), get(tight, "force_deviation"));
    assert!(dt < dl && dt < 1e-6, "deviations {dl:e} and {dt:e}");
    for r in &rows {
        assert_eq!(r["nodes"], 528);
        assert!(get(r, "wall_s_per_sim_s") > 0.0);
    }
    let bad = bin()
        .args(["bench", "--implicit", "--tolerance=-1"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let e = String::from_utf8_lossy(&bad.stderr);
    assert!(e.contains("simulation.tolerance"), "{e}");
}

#[test]
fn the_implicit_bench_times_a_fixed_window_in_each_solve_precision() {
    // 0.2 simulated seconds from 0.3 s, f64 and the f32 solve at 1e-3, f32 also at 1e-6
    // (left out: under its least tolerance, with a notice).
    let (rows, stdout, stderr) = json_rows_and_stderr(&[
        "bench",
        "--implicit",
        "--backend",
        "cpu",
        "--refine",
        "1",
        "--tolerance",
        "1e-3",
        "--tolerance",
        "1e-6",
        "--solve-precision",
        "f64",
        "--solve-precision",
        "f32",
        "--window",
        "0.2",
        "--json",
    ]);
    let backends: Vec<&str> = rows
        .iter()
        .map(|r| r["backend"].as_str().unwrap())
        .collect();
    assert_eq!(rows.len(), 3, "{stdout}");
    assert!(
        backends[1].contains("f32 solve") && !backends[0].contains("f32"),
        "{backends:?}"
    );
    assert!(stderr.contains("left out"), "{stderr}");
    for r in &rows {
        // A fixed window: 200 steps of 1 ms whatever the machine's speed.
        assert_eq!(r["steps"], 200, "{r}");
    }
    // The f32 solve's products change the force by rounding, not by the tolerance: its
    // deviation from the converged solve is the f64 solve's at the same tolerance.
    let dev = |r: &serde_json::Value| r["force_deviation"].as_f64().unwrap();
    let (d64, d32) = (dev(&rows[0]), dev(&rows[1]));
    assert!(d32 <= 1.5 * d64 + 1e-6, "f32 {d32:e} against f64 {d64:e}");
    let bad = bin()
        .args(["bench", "--implicit", "--window", "0"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--window must be"));
}
