//! Bad input and faults against the binary: signals stop at a clean point and
//! keep what was written, a full disk is an error and not a panic, inputs are never
//! overwritten, outputs are checked before the work, arrays longer than their shape and an
//! output interval longer than the run are refused. `docs/reliability.md` lists each case.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{bin, default_scene_file as default_scene};

fn tmp(name: &str) -> PathBuf {
    common::scratch("rel", name)
}

/// Runs the binary, asserting it fails with one message containing every part of
/// `want`, before any run finished, and no panic.
fn refused(args: &[&str], dir: &Path, want: &[&str]) {
    let out = bin().args(args).current_dir(dir).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{args:?} succeeded");
    // Refused before the work: no run finished (its summary line is missing).
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        !stdout.contains("link-updates/s"),
        "{args:?} ran first: {stdout}"
    );
    for w in want {
        assert!(err.contains(w), "{args:?}: no {w:?} in {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
}

/// The temporary an output `path` is being written to (`.<name>.<pid>.<n>.tmp` beside it),
/// if there is one.
fn temporary_of(path: &Path) -> Option<PathBuf> {
    let name = path.file_name()?.to_string_lossy().into_owned();
    std::fs::read_dir(path.parent()?).ok()?.find_map(|e| {
        let n = e.ok()?.file_name().to_string_lossy().into_owned();
        (n.starts_with(&format!(".{name}.")) && n.ends_with(".tmp")).then(|| path.with_file_name(n))
    })
}

/// Waits until the output `path` being written (its temporary) holds at least `bytes`
/// bytes (at most 60 s); the path itself appears only when the output is whole.
fn wait_for(path: &Path, bytes: u64) {
    let t0 = Instant::now();
    while temporary_of(path)
        .and_then(|t| std::fs::metadata(t).ok())
        .map_or(0, |m| m.len())
        < bytes
    {
        assert!(
            !path.exists(),
            "{} appeared before it was whole",
            path.display()
        );
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "{} never grew",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn signal(child: &std::process::Child, sig: libc::c_int) {
    // SAFETY: sending a signal to our own child process.
    unsafe {
        libc::kill(child.id() as libc::pid_t, sig);
    }
}

/// Starts `cmd` (stdout discarded, stderr read), sends it `sig` once a line of its stderr
/// satisfies `ready`, then waits for it; returns its exit code and its stderr before and
/// after the signal.
fn signal_when(
    cmd: &mut Command,
    sig: libc::c_int,
    ready: impl Fn(&str) -> bool,
) -> (Option<i32>, String, String) {
    use std::io::{BufRead, BufReader};
    let mut child = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut log = String::new();
    loop {
        let mut line = String::new();
        assert!(err.read_line(&mut line).unwrap() > 0, "ended early: {log}");
        log.push_str(&line);
        if ready(&line) {
            break;
        }
    }
    signal(&child, sig);
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut err, &mut rest).unwrap();
    let status = child.wait().unwrap();
    (status.code(), log, rest)
}

#[test]
fn a_signal_stops_a_run_at_a_row_boundary_and_keeps_the_rows() {
    for sig in [libc::SIGTERM, libc::SIGINT, libc::SIGHUP] {
        let d = tmp(&format!("sig{sig}"));
        let scene = default_scene(&d, 600.0);
        let csv = d.join("out.csv");
        let child = bin()
            .arg("run")
            .arg(&scene)
            .args(["--backend", "cpu", "-q", "--out"])
            .arg(&csv)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Past the writer's first 64 KiB block, so a cut row would show.
        wait_for(&csv, 70_000);
        signal(&child, sig);
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(130), "signal {sig}: {err}");
        assert!(err.contains("stopped by a signal at t ="), "{err}");
        assert!(
            err.contains("rows computed before the error are kept"),
            "{err}"
        );
        let text = std::fs::read_to_string(&csv).unwrap();
        assert!(text.ends_with('\n'), "the last row is cut");
        let fields: Vec<usize> = text.lines().map(|l| l.split(',').count()).collect();
        assert!(fields.len() > 100, "{} rows", fields.len());
        assert!(fields.iter().all(|&n| n == fields[0]), "a row is cut");
        // The message's row count is the file's.
        let rows = fields.len() - 1;
        assert!(
            err.contains(&format!("the {rows} rows")),
            "{rows} rows: {err}"
        );
    }
}

#[test]
fn sigterm_zeroes_the_haptic_force_and_writes_the_statistics() {
    let d = tmp("haptic");
    let (stats, ticks) = (d.join("stats.json"), d.join("ticks.csv"));
    // A coarse lattice (4 x 2 x 3 at 0.5 ms): the session runs in real time, and its physics
    // must keep up while the other tests of this binary share the two cores; this test is
    // about the signal, not the speed (the default lattice fell behind here under load).
    let scene = d.join("coarse.toml");
    let text = rheotouch::scene::DEFAULT_SCENE_TOML
        .replace("divisions = [10, 5, 7]", "divisions = [4, 2, 3]")
        .replace("dt = 1e-4 ", "dt = 5e-4 ")
        // Not about keeping up: a loaded CI machine may put the physics behind real time.
        + "\n[haptic]\nmax_lag = 30.0\n";
    std::fs::write(&scene, text).unwrap();
    let mut child = bin()
        .arg("haptic")
        .arg(&scene)
        .args([
            "--device",
            "scripted",
            "--backend",
            "cpu",
            "--duration",
            "120",
        ])
        .arg("--stats")
        .arg(&stats)
        .arg("--ticks")
        .arg(&ticks)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = child.stdout.take().unwrap();
    // The session has started when it says so.
    let mut seen = Vec::new();
    let t0 = Instant::now();
    while !String::from_utf8_lossy(&seen).contains("to stop") {
        use std::io::Read;
        let mut buf = [0u8; 256];
        let n = stdout.read(&mut buf).unwrap();
        assert!(
            n > 0 && t0.elapsed() < Duration::from_secs(60),
            "no start line"
        );
        seen.extend_from_slice(&buf[..n]);
    }
    std::thread::sleep(Duration::from_millis(500));
    signal(&child, libc::SIGTERM);
    let status = child.wait().unwrap();
    let mut rest = String::new();
    use std::io::Read;
    stdout.read_to_string(&mut rest).unwrap();
    assert!(status.success(), "{status:?} {rest}");
    assert!(rest.contains("force zeroed"), "{rest}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    // Some ticks ran before the signal (how many in the 500 ms is the machine's business).
    assert!(s["ticks"].as_u64().unwrap() > 0, "{s}");
    let text = std::fs::read_to_string(&ticks).unwrap();
    let last: Vec<f64> = text
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!(
        &last[7..10],
        &[0.0, 0.0, 0.0],
        "the last force sent is not zero"
    );
}

#[test]
fn a_full_disk_on_stdout_is_an_error_not_a_panic() {
    let full = match std::fs::OpenOptions::new().write(true).open("/dev/full") {
        Ok(f) => f,
        Err(e) => {
            common::skip("/dev/full", &e.to_string(), true);
            return;
        }
    };
    for args in [&["scene"][..], &["run", "--backend", "cpu"][..]] {
        let out = bin()
            .args(args)
            .stdout(full.try_clone().unwrap())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}");
        assert!(err.contains("cannot write to standard output"), "{err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}

#[test]
fn an_output_that_is_an_input_is_refused_and_the_input_kept() {
    let d = tmp("same");
    let scene = default_scene(&d, 0.01);
    let before = std::fs::read(&scene).unwrap();
    refused(
        &["run", "scene.toml", "--out", "scene.toml"],
        &d,
        &["--out", "would be overwritten"],
    );
    refused(
        &["run", "scene.toml", "--plot", "./scene.toml"],
        &d,
        &["--plot"],
    );
    let m = d.join("m.csv");
    let out = bin()
        .args([
            "synth",
            "--scene",
            "scene.toml",
            "--out",
            "m.csv",
            "--until",
            "0.01",
        ])
        .current_dir(&d)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let measured = std::fs::read(&m).unwrap();
    refused(
        &[
            "identify",
            "m.csv",
            "--scene",
            "scene.toml",
            "--out",
            "m.csv",
        ],
        &d,
        &["--out", "would be overwritten"],
    );
    refused(
        &[
            "identify",
            "m.csv",
            "--scene",
            "scene.toml",
            "--out",
            "scene.toml",
        ],
        &d,
        &["would be overwritten"],
    );
    assert_eq!(std::fs::read(&scene).unwrap(), before);
    assert_eq!(std::fs::read(&m).unwrap(), measured);
}

#[test]
fn outputs_are_checked_before_the_work() {
    let d = tmp("outputs");
    default_scene(&d, 30.0);
    // Each refusal comes before the 30 s run (`refused` finds no run summary).
    refused(
        &["run", "scene.toml", "--plot", "missing/f.svg"],
        &d,
        &["--plot", "does not exist"],
    );
    refused(&["run", "scene.toml", "--plot", "f.png"], &d, &[".svg"]);
    refused(
        &["run", "scene.toml", "--out", "missing/f.csv"],
        &d,
        &["--out", "does not exist"],
    );
    refused(
        &[
            "haptic",
            "scene.toml",
            "--device",
            "scripted",
            "--stats",
            "missing/s.json",
        ],
        &d,
        &["--stats", "does not exist"],
    );
    refused(
        &[
            "haptic",
            "scene.toml",
            "--device",
            "scripted",
            "--ticks",
            "missing/t.csv",
        ],
        &d,
        &["--ticks", "does not exist"],
    );
    refused(
        &[
            "identify",
            "m.csv",
            "--scene",
            "scene.toml",
            "--out",
            "missing/f.toml",
        ],
        &d,
        &["--out", "does not exist"],
    );
    refused(
        &[
            "identify",
            "m.csv",
            "--scene",
            "scene.toml",
            "--report",
            "missing/r/",
        ],
        &d,
        &["--report", "does not exist"],
    );
    refused(&["synth", "--out", "missing/m.csv"], &d, &["--out"]);
}

#[test]
fn arrays_longer_than_their_shape_and_a_late_first_sample_are_refused() {
    let d = tmp("arrays");
    let scene = default_scene(&d, 0.01);
    let text = std::fs::read_to_string(&scene).unwrap();
    let cases = [
        (
            "size = [0.10, 0.05, 0.07]",
            "size = [0.10, 0.05, 0.07, 0.2]",
            "object.size",
        ),
        (
            "divisions = [10, 5, 7]",
            "divisions = [10, 5, 7, 3]",
            "object.divisions",
        ),
    ];
    for (from, to, key) in cases {
        assert!(text.contains(from), "the default scene has no {from}");
        std::fs::write(d.join("bad.toml"), text.replace(from, to)).unwrap();
        refused(&["run", "bad.toml"], &d, &[key, "has 4 values; it takes 3"]);
    }
    let tool = "\n[[tool]]\nname = \"p\"\nshape = { kind = \"point\" }\n\
                keyframes = [[0.0, 0.05, 0.025, 0.08, 9.0]]\npenalty = \"distance\"\n\
                lambda = 100.0\nmu = 0.0\n";
    std::fs::write(d.join("bad.toml"), text.clone() + tool).unwrap();
    refused(
        &["run", "bad.toml"],
        &d,
        &["keyframes[0]", "has 5 values; it takes 4"],
    );
    let tool = "\n[[tool]]\nname = \"p\"\nshape = { kind = \"box\", size = [0.01, 0.01, 0.01] }\n\
                keyframes = [[0.0, 0.05, 0.025, 0.08]]\norientation = [[0.0, 1.0, 0.0, 0.0, 0.0, 5.0]]\n\
                penalty = \"volume\"\nvoxel = 0.002\nlambda = 100.0\nmu = 0.0\n";
    std::fs::write(d.join("bad.toml"), text.clone() + tool).unwrap();
    refused(
        &["run", "bad.toml"],
        &d,
        &["orientation[0]", "has 6 values; it takes 5"],
    );
    assert!(text.contains("every = 1e-3"));
    std::fs::write(
        d.join("bad.toml"),
        text.replace("every = 1e-3", "every = 1.0"),
    )
    .unwrap();
    refused(
        &["run", "bad.toml"],
        &d,
        &["output.every", "longer than simulation.duration"],
    );
}

#[test]
fn unbounded_inputs_are_refused_or_announced() {
    let d = tmp("unbounded");
    // A scene "file" without end, and one that is not text.
    refused(
        &["run", "/dev/zero"],
        &d,
        &["/dev/zero", "more than 16 MiB"],
    );
    std::fs::write(d.join("bin.toml"), b"a = 1\nb = \"\xff\"\n").unwrap();
    refused(&["run", "bin.toml"], &d, &["not UTF-8", "line 2, byte 6"]);
    // A measurement of 5e12 samples, and times that are not a duration.
    refused(
        &["synth", "--out", "m.csv", "--rate", "1e12"],
        &d,
        &["synth --rate", "samples"],
    );
    refused(
        &["synth", "--out", "m.csv", "--until", "nan"],
        &d,
        &["synth --until", "positive"],
    );
    refused(
        &["synth", "--out", "m.csv", "--until=-1"],
        &d,
        &["synth --until", "positive"],
    );
    assert!(!d.join("m.csv").exists());
    // A run of 5e9 steps says so before it starts (then a signal stops it).
    let scene = default_scene(&d, 5.0);
    let text = std::fs::read_to_string(&scene).unwrap();
    assert!(text.contains("dt = 1e-4"));
    std::fs::write(d.join("tiny.toml"), text.replace("dt = 1e-4", "dt = 1e-9")).unwrap();
    // Signalled once it has said so (an event, not a fixed wait).
    let mut cmd = bin();
    cmd.args(["run", "tiny.toml", "--backend", "cpu"])
        .current_dir(&d);
    let (code, log, rest) =
        signal_when(&mut cmd, libc::SIGINT, |l| l.contains("integration steps"));
    assert!(log.contains("5.00e9 integration steps"), "{log}");
    assert_eq!(code, Some(130), "{log}{rest}");
}

#[test]
fn messages_say_what_is_wrong_once_and_plainly() {
    let d = tmp("messages");
    // An OS error once, not "X (os error 2): X (os error 2)".
    let out = bin()
        .args(["run", "missing.toml"])
        .current_dir(&d)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.matches("os error 2").count(), 1, "{err}");
    // [[object]] is about the section, not a key inside it.
    std::fs::write(d.join("obj.toml"), "[[object]]\nsize = [1, 1, 1]\n").unwrap();
    refused(&["run", "obj.toml"], &d, &["[[object]]", "write [object]"]);
    std::fs::write(d.join("tool.toml"), "[tool]\nname = \"t\"\n").unwrap();
    refused(&["run", "tool.toml"], &d, &["[tool]", "write [[tool]]"]);
    // A missing trajectory is an input that cannot be read, not an "output".
    let out = bin()
        .args([
            "haptic",
            "--device",
            "scripted",
            "--trajectory",
            "nothere.csv",
        ])
        .current_dir(&d)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("nothere.csv: cannot read the trajectory"),
        "{err}"
    );
    assert!(!err.contains("output"), "{err}");
    // A --libhd that is not a library says why the loader refused it.
    std::fs::write(d.join("fake.so"), "not a library\n".repeat(20)).unwrap();
    refused(
        &["haptic", "--device", "openhaptics", "--libhd", "./fake.so"],
        &d,
        &["fake.so", "invalid ELF header"],
    );
    // A CSV's problem is the file's, not the scene's.
    std::fs::write(d.join("m.csv"), "Time (s),Force (N)\n0,1\nx,2\n").unwrap();
    refused(
        &["identify", "m.csv", "--out", "f.toml"],
        &d,
        &["m.csv: line 3: time value \"x\" is not a number"],
    );
    let out = bin()
        .args(["identify", "m.csv", "--out", "f.toml"])
        .current_dir(&d)
        .output()
        .unwrap();
    assert!(!String::from_utf8_lossy(&out.stderr).contains("invalid scene"));
    // A tiny memory budget in bytes, not "0.0 MiB".
    let scene = default_scene(&d, 0.01);
    let text = std::fs::read_to_string(&scene).unwrap();
    let text = text.replace("[simulation]", "[simulation]\nmemory_budget = 10");
    std::fs::write(d.join("budget.toml"), text).unwrap();
    refused(
        &["run", "budget.toml"],
        &d,
        &["over the memory budget of 10 bytes"],
    );
}

#[test]
fn a_measurement_that_misses_the_loading_phase_is_refused() {
    let d = tmp("phases");
    let lines: Vec<String> = (0..=100)
        .map(|i| format!("{},{}", 4.0 + i as f64 * 0.01, 1.0))
        .collect();
    std::fs::write(
        d.join("late.csv"),
        format!("Time (s),Force (N)\n{}\n", lines.join("\n")),
    )
    .unwrap();
    refused(
        &["identify", "late.csv", "--out", "f.toml"],
        &d,
        &[
            "0 samples in the loading phase",
            "the data cover 4.000-5.000 s",
        ],
    );
    assert!(!d.join("f.toml").exists());
}

#[test]
fn a_signal_during_a_sweep_keeps_the_finished_runs() {
    let d = tmp("sweep");
    let out_dir = d.join("sw");
    let mut cmd = bin();
    cmd.args(["sweep", "--refine", "1", "--reference-refine", "1"])
        .args(["--dt", "1e-4,5e-5,2.5e-5,1.25e-5", "--backend", "cpu"])
        .args(["--duration", "1.0", "--out"])
        .arg(&out_dir);
    // Stop once the first run has finished.
    let (code, log, rest) = signal_when(&mut cmd, libc::SIGINT, |l| l.contains("s per s"));
    assert_eq!(code, Some(130), "{log}{rest}");
    assert!(rest.contains("runs finished before it are kept"), "{rest}");
    let csv = std::fs::read_to_string(out_dir.join("sweep.csv")).unwrap();
    let rows = csv.lines().count() - 1;
    assert!((1..4).contains(&rows), "{rows} rows:\n{csv}");
    assert!(out_dir.join("sweep.md").exists() && out_dir.join("sweep.svg").exists());
}

#[test]
fn a_signal_during_identify_writes_the_best_fit_so_far() {
    let d = tmp("identify");
    let out = bin()
        .args(["synth", "--out", "m.csv", "--noise", "0.01", "--until", "3"])
        .current_dir(&d)
        .output()
        .unwrap();
    assert!(out.status.success());
    // A start far off, so that the fit takes many iterations.
    let scene = bin().arg("scene").output().unwrap();
    let text = String::from_utf8(scene.stdout)
        .unwrap()
        .replace("k = 40.0 ", "k = 80.0 ")
        .replace("c2 = 30.0 ", "c2 = 10.0 ");
    std::fs::write(d.join("guess.toml"), text).unwrap();
    let mut cmd = bin();
    cmd.args([
        "identify",
        "m.csv",
        "--scene",
        "guess.toml",
        "--out",
        "f.toml",
    ])
    .args(["--report", "rep", "--fix", "mass", "--trace"])
    .current_dir(&d);
    // Stop once the fit has taken a step.
    let (code, log, rest) = signal_when(&mut cmd, libc::SIGINT, |l| l.starts_with("iteration 2:"));
    assert_eq!(code, Some(130), "{log}{rest}");
    assert!(rest.contains("the best fit so far"), "{rest}");
    let fitted = std::fs::read_to_string(d.join("f.toml")).unwrap();
    assert!(fitted.contains("INTERRUPTED"), "{fitted}");
    // The fitted scene is the step taken (closer than the start), and runnable.
    let f = rheotouch::Scene::from_path(&d.join("f.toml")).unwrap();
    let k = f.material.k.unwrap();
    assert!(k < 80.0, "k {k}");
    let report = std::fs::read_to_string(d.join("rep/report.md")).unwrap();
    assert!(report.contains("Interrupted by a signal"), "{report}");
}

#[test]
fn a_long_run_keeps_a_bounded_record_and_a_short_table() {
    // 300 s at 1 ms on one cell: 300 001 rows streamed to the CSV, while the copy kept for
    // the table and the plot is thinned (it does not grow with the duration).
    let d = tmp("long");
    let text = "[object]\nsize = [0.01, 0.01, 0.01]\ndivisions = [1, 1, 1]\nmass = 0.01\n\
                [material]\nk = 40.0\nc1 = 0.2\nc2 = 30.0\n\
                [[tool]]\nname = \"plate\"\nshape = { kind = \"plate\", normal = [1.0, 0.0, 0.0] }\n\
                keyframes = [[0.0, 0.0, 0.0, 0.0], [300.0, 0.002, 0.0, 0.0]]\n\
                penalty = \"nodes\"\nlambda = 500.0\nmu = 0.5\n\
                [simulation]\ndt = 1e-3\nduration = 300.0\n[output]\nevery = 1e-3\n";
    std::fs::write(d.join("long.toml"), text).unwrap();
    let out = bin()
        .args([
            "run",
            "long.toml",
            "--backend",
            "cpu",
            "--out",
            "f.csv",
            "--plot",
            "f.svg",
        ])
        .current_dir(&d)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows = std::fs::read_to_string(d.join("f.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert_eq!(rows, 300_001, "the CSV has every row");
    assert!(stdout.contains("wrote 300001 rows"), "{stdout}");
    assert!(
        stdout.contains("(every 16th of the 300001 rows)"),
        "{stdout}"
    );
    // The table: about 40 lines at a round interval (10 s), not 600 at 0.5 s.
    let table = stdout
        .lines()
        .filter(|l| l.trim_start().starts_with(|c: char| c.is_ascii_digit()))
        .count();
    assert!((25..=45).contains(&table), "{table} table lines:\n{stdout}");
    assert!(stdout.contains("\n  10.000 "), "{stdout}");
}

#[test]
fn sweep_flags_are_refused_with_their_value_not_as_a_scene() {
    let d = tmp("sweepflags");
    for (args, want) in [
        (&["--refine", "nan"][..], "sweep --refine: NaN"),
        (&["--dt", "nan"][..], "sweep --dt: NaN"),
        (&["--voxel", "nan"][..], "sweep --voxel: NaN"),
        (
            &["--reference-refine", "inf"][..],
            "sweep --reference-refine: inf",
        ),
        (&["--duration=-1"][..], "sweep --duration: -1"),
    ] {
        let mut a = vec!["sweep", "--backend", "cpu", "--out", "sw"];
        a.extend_from_slice(args);
        refused(&a, &d, &[want]);
        let out = bin().args(&a).current_dir(&d).output().unwrap();
        assert!(
            !String::from_utf8_lossy(&out.stderr).contains("invalid scene"),
            "{args:?}"
        );
    }
    assert!(!d.join("sw").exists());
}

/// A bench timed for a long time stops at the first signal (within one timing block) with
/// the signal's exit code, and a `--min-time` past an hour per row is refused.
#[test]
fn a_signal_stops_a_bench_and_an_endless_min_time_is_refused() {
    let d = tmp("bench-stop");
    let mut cmd = bin();
    cmd.args(["bench", "--divisions", "3,3,3", "--backend", "cpu"])
        .args(["--min-time", "1000"]);
    let t0 = Instant::now();
    let (code, log, rest) = signal_when(&mut cmd, libc::SIGTERM, |l| l.starts_with("machine:"));
    assert_eq!(code, Some(130), "{log}{rest}");
    assert!(rest.contains("stopped by a signal"), "{rest}");
    // A hang guard, not a speed claim: without the stop it would time each row for 1000 s.
    assert!(
        t0.elapsed() < Duration::from_secs(300),
        "took {:?} to stop",
        t0.elapsed()
    );
    for bad in ["1e300", "3601", "0", "nan"] {
        refused(
            &[
                "bench",
                "--divisions",
                "3,3,3",
                "--backend",
                "cpu",
                "--min-time",
                bad,
            ],
            &d,
            &["--min-time", "at most 3600"],
        );
    }
}

/// Flags past any meaning are refused before the work, naming the flag and the bound:
/// thousands of busy threads, a fit of zero iterations (before the measurement is even
/// read), noise of 1e300 N.
#[test]
fn flags_past_their_meaning_are_refused() {
    let d = tmp("flags");
    refused(
        &["bench", "--pacing", "--load", "100000"],
        &d,
        &["--load 100000", "at most 256"],
    );
    refused(
        &["synth", "--noise", "1e300", "--out", "m.csv"],
        &d,
        &["--noise", "1e300 N", "at most 1000 N"],
    );
    assert!(!d.join("m.csv").exists(), "nothing written");
    refused(
        &["identify", "m.csv", "--iters", "0", "--out", "fit.toml"],
        &d,
        &["--iters 0", "at least one iteration"],
    );
    assert!(!d.join("fit.toml").exists(), "nothing written");
}
