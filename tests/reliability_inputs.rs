//! Bad inputs against the binary, by kind: every file input is read with a cap that fits
//! its kind, data files (trajectories, measurements) are refused at the row that is not
//! physical or not well formed, a step or sample interval that does not fit the duration
//! is refused, a free fall is told apart from a numerical divergence, a flag's error names
//! the flag and the value given, and values far outside what they model get a notice.
//! `docs/reliability.md` states the rules.

mod common;

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

use common::{bin, default_scene_text as default_text};

fn tmp(name: &str) -> PathBuf {
    common::scratch("in", name)
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// Runs the binary in `dir`, asserting it succeeds; returns its stderr.
fn accepted(args: &[&str], dir: &Path) -> String {
    let out = bin().args(args).current_dir(dir).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{args:?}: {err}");
    err
}

/// Runs the binary in `dir`, asserting it fails with one message containing every part of
/// `want`, and no panic; returns its stderr.
fn refused(args: &[&str], dir: &Path, want: &[&str]) -> String {
    let out = bin().args(args).current_dir(dir).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "{args:?} succeeded");
    for w in want {
        assert!(err.contains(w), "{args:?}: no {w:?} in {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
    assert_ne!(out.status.code(), Some(101), "{err}");
    err
}

#[test]
fn every_file_input_is_read_with_a_cap() {
    let d = tmp("caps");
    refused(
        &[
            "haptic",
            "--device",
            "scripted",
            "--trajectory",
            "/dev/zero",
        ],
        &d,
        &["/dev/zero", "more than 256 MiB", "a trajectory"],
    );
    refused(
        &["identify", "/dev/zero", "--out", "fit.toml"],
        &d,
        &["/dev/zero", "more than 256 MiB", "a measured-force CSV"],
    );
    let text = default_text(0.2).replace(
        "[simulation]",
        "[[tool]]\nname = \"m\"\nshape = { kind = \"mesh\", path = \"/dev/zero\" }\n\
         keyframes = [[0.0, 0.05, 0.025, 0.2]]\npenalty = \"volume\"\nlambda = 1e6\n\
         mu = 0.0\nvoxel = 0.002\n\n[simulation]",
    );
    write(&d, "mesh.toml", &text);
    refused(
        &["run", "mesh.toml"],
        &d,
        &["/dev/zero", "more than 512 MiB", "a mesh (STL)"],
    );
}

#[test]
fn a_trajectory_on_another_clock_is_refused_at_its_first_row() {
    let d = tmp("trajectory");
    write(&d, "late.csv", "t,x,y,z\n100,0,0,0\n101,0.001,0,0\n");
    refused(
        &["haptic", "--device", "scripted", "--trajectory", "late.csv"],
        &d,
        &["late.csv", "row 2", "starts at t = 100 s", "subtract 100 s"],
    );
    write(&d, "negative.csv", "t,x,y,z\n-1,0,0,0\n0.5,0.001,0,0\n");
    refused(
        &[
            "haptic",
            "--device",
            "scripted",
            "--trajectory",
            "negative.csv",
        ],
        &d,
        &["negative.csv", "row 2", "-1 s is negative"],
    );
    write(
        &d,
        "back.csv",
        "t,x,y,z\n0,0,0,0\n0.5,0.001,0,0\n0.2,0,0,0\n",
    );
    refused(
        &["haptic", "--device", "scripted", "--trajectory", "back.csv"],
        &d,
        &["back.csv", "row 4", "time does not increase"],
    );
}

#[test]
fn a_measurement_is_refused_at_the_row_that_is_not_physical_or_not_well_formed() {
    let d = tmp("measured");
    let m = "Time (s),Force (N)\n";
    let rows = |f: &dyn Fn(usize) -> String| (0..50).map(f).collect::<String>();
    write(
        &d,
        "negative.csv",
        &(m.to_string() + &rows(&|i| format!("{},{}\n", -10.0 + i as f64 * 0.1, 0.01 * i as f64))),
    );
    refused(
        &["identify", "negative.csv", "--out", "fit.toml"],
        &d,
        &[
            "negative.csv",
            "every sample is at or before t = 0",
            "-5.1 s",
        ],
    );
    let huge = m.to_string() + "0,0\n0.1,1e300\n0.2,0.5\n";
    write(&d, "huge.csv", &huge);
    refused(
        &["identify", "huge.csv", "--out", "fit.toml"],
        &d,
        &[
            "huge.csv",
            "line 3",
            "force 1e300 N is not a physical sample",
            "1000000 N",
        ],
    );
    write(&d, "ok.csv", &(m.to_string() + "0,0\n0.1,0.2\n0.2,0.3\n"));
    refused(
        &[
            "identify",
            "ok.csv",
            "--time-col",
            "0",
            "--force-col",
            "0",
            "--out",
            "fit.toml",
        ],
        &d,
        &[
            "the time and force columns are both column 1 (\"time\")",
            "two different",
        ],
    );
    write(
        &d,
        "comma.csv",
        "Time (s),Force (N),Distance (mm)\n0,0,0,0\n0,1,0,5,0,2\n",
    );
    refused(
        &["identify", "comma.csv", "--out", "fit.toml"],
        &d,
        &["line 2", "4 fields where the header has 3", "decimal comma"],
    );
    assert!(!d.join("fit.toml").exists());
}

#[test]
fn a_step_longer_than_the_duration_is_refused_and_a_record_stops_at_it() {
    let d = tmp("fit");
    let text = default_text(5.0);
    write(
        &d,
        "dt.toml",
        &text
            .replace("dt = 1e-4", "dt = 6.0")
            .replace("every = 1e-3", "every = 6.0"),
    );
    refused(
        &["run", "dt.toml"],
        &d,
        &[
            "simulation.dt",
            "6 s is longer than simulation.duration = 5 s",
        ],
    );
    // An interval that does not divide the duration: the record stops at the last whole
    // one, and says so.
    let text = default_text(0.5);
    write(
        &d,
        "every.toml",
        &text.replace("every = 1e-3", "every = 0.3"),
    );
    let err = accepted(
        &[
            "run",
            "every.toml",
            "--backend",
            "cpu",
            "--quiet",
            "--out",
            "e.csv",
        ],
        &d,
    );
    assert!(
        err.contains(
            "notice: simulation.duration = 0.5 s is not a whole number of output.every = 0.3 s \
             (1.66667 of them): the record stops at the last whole one, t = 0.3 s"
        ),
        "{err}"
    );
    let csv = std::fs::read_to_string(d.join("e.csv")).unwrap();
    let times: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(times.len(), 2, "{times:?}");
    assert!((times[1] - 0.3).abs() < 1e-9, "{times:?}");
}

#[test]
fn a_floor_inside_the_object_is_refused_and_a_free_fall_is_not_called_a_divergence() {
    let d = tmp("fall");
    let text = default_text(3.0);
    write(
        &d,
        "floor.toml",
        &text.replace(
            "[simulation]",
            "[floor]\npoint = [0.0, 0.0, 0.01]\nlambda = 1000.0\nmu = 1.0\n\n[simulation]",
        ),
    );
    refused(
        &["run", "floor.toml"],
        &d,
        &["floor.point", "cuts the object", "0.01 m below the plane"],
    );
    // Gravity and nothing under the block: it falls, hardly deformed, as it should.
    write(
        &d,
        "fall.toml",
        &text.replace("gravity = false", "gravity = true"),
    );
    let err = refused(
        &["run", "fall.toml", "--backend", "cpu", "--quiet"],
        &d,
        &[
            "left its place",
            "it fell",
            "free fall",
            "not a numerical divergence",
            "[floor]",
        ],
    );
    assert!(!err.contains("diverged"), "{err}");
    // The fall it reports is the free fall's g t^2 / 2 at the time it reports.
    let num_after = |key: &str| -> f64 {
        let i = err.find(key).unwrap() + key.len();
        err[i..]
            .split_whitespace()
            .next()
            .unwrap()
            .trim_end_matches(':')
            .parse()
            .unwrap()
    };
    let (t, fell) = (num_after("at t = "), num_after("it fell "));
    let free = 0.5 * 9.81 * t * t;
    assert!(
        (fell - free).abs() < 0.02 * free,
        "fell {fell} m in {t} s, free fall {free} m"
    );
}

#[test]
fn a_flag_error_names_the_flag_and_the_value_given() {
    let d = tmp("flags");
    refused(
        &["haptic", "--device", "scripted", "--rate", "0"],
        &d,
        &["--rate 0:"],
    );
    let err = refused(
        &["synth", "--out", "m.csv", "--noise", "nan"],
        &d,
        &["synth --noise", "NaN N"],
    );
    assert!(!err.contains("invalid scene"), "{err}");
    for c in ["--compliance=-1e-4", "--compliance=nan", "--compliance=2"] {
        refused(
            &["synth", "--out", "m.csv", c],
            &d,
            &["synth --compliance", "m/N"],
        );
    }
    let err = refused(
        &["bench", "--dispatch", "--refine", "0"],
        &d,
        &["bench --refine 0:"],
    );
    assert!(!err.contains("invalid scene"), "{err}");
    // A name with an escape character: the message escapes it, never drives the terminal.
    let text = default_text(0.1).replace("name = \"plate_left\"", "name = \"pl\\u001bate\"");
    write(&d, "esc.toml", &text);
    let err = refused(&["run", "esc.toml"], &d, &["\\u{1b}", "ASCII letters"]);
    assert!(!err.contains('\u{1b}'), "{err:?}");
    let text = default_text(0.1).replace("name = \"plate_left\"", "name = \"plätte\"");
    write(&d, "umlaut.toml", &text);
    refused(
        &["run", "umlaut.toml"],
        &d,
        &["plätte", "only ASCII letters and digits"],
    );
    let out = bin()
        .args(["run", "--backend", "gpu"])
        .env("WGPU_BACKEND", "bogus")
        .current_dir(&d)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("WGPU_BACKEND=\"bogus\""), "{err}");
    assert!(!err.contains("install lavapipe"), "{err}");
}

#[test]
fn values_far_outside_what_they_model_get_a_notice() {
    let d = tmp("notices");
    let text = default_text(0.1).replace(
        "lambda = 2000.0                # N/m, per node (a whole one, inside the face)",
        "lambda = 2000.0\nfriction = 100.0",
    );
    write(&d, "friction.toml", &text);
    let err = accepted(&["run", "friction.toml", "--backend", "cpu", "--quiet"], &d);
    assert!(
        err.contains("notice: tool[0] (plate_left).friction = 100: real contacts"),
        "{err}"
    );
    // A sweep flag that changes nothing for the scene given.
    write(&d, "short.toml", &default_text(0.05));
    let err = accepted(
        &[
            "sweep",
            "short.toml",
            "--integrator",
            "symplectic",
            "--backend",
            "cpu",
            "--refine",
            "1",
            "--dt",
            "1e-4",
            "--voxel",
            "0.001",
            "--reference-refine",
            "1",
            "--out",
            "sw",
        ],
        &d,
    );
    assert!(
        err.contains("notice: --voxel: short has no volume tool"),
        "{err}"
    );
}

/// Resident memory of process `pid`, bytes.
fn rss_bytes(pid: u32) -> u64 {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    s.lines()
        .find(|l| l.starts_with("VmRSS:"))
        .and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
}

#[test]
fn a_sweep_of_an_endless_duration_says_so_and_keeps_its_memory_bounded() {
    let d = tmp("endless");
    write(&d, "s.toml", &default_text(0.1));
    let mut child = bin()
        .args([
            "sweep",
            "s.toml",
            "--integrator",
            "symplectic",
            "--backend",
            "cpu",
            "--refine",
            "1",
            "--dt",
            "1e-4",
            "--reference-refine",
            "1",
            "--duration",
            "1e9",
            "--out",
            "sw",
        ])
        .current_dir(&d)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The reference's record is thinned to at most 20 000 rows (a few MB): after the first
    // seconds, memory stays flat however long it runs (a full record grew 44 MB/s).
    std::thread::sleep(Duration::from_secs(3));
    let early = rss_bytes(child.id());
    std::thread::sleep(Duration::from_secs(5));
    let late = rss_bytes(child.id());
    // SAFETY: a signal to our own child.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
    let mut err = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
    let status = child.wait().unwrap();
    assert!(err.contains("notice: the reference run:"), "{err}");
    assert!(err.contains("integration steps"), "{err}");
    assert_eq!(status.code(), Some(130), "{err}");
    assert!(early > 0 && late > 0);
    assert!(
        late < early + (20 << 20),
        "memory grew from {} MB to {} MB in 5 s",
        early >> 20,
        late >> 20
    );
}

#[test]
fn magnitudes_past_any_meaning_are_refused_with_the_key_not_run_into_a_divergence() {
    let d = tmp("magnitudes");
    let text = default_text(0.1);
    for (from, to, want) in [
        (
            "k = 40.0",
            "k = 1e300",
            ["material.k", "1e300 N/m is past any meaning"],
        ),
        (
            "mass = 0.510",
            "mass = 1e-300",
            ["object.mass", "below 1e-9 kg"],
        ),
        (
            "gravity = false",
            "gravity = [0.0, 0.0, -1e300]",
            ["simulation.gravity[2]", "at most 10000"],
        ),
        (
            "lambda = 2000.0",
            "lambda = 1e300",
            ["tool[0] (plate_left).lambda", "at most 1e15"],
        ),
        (
            "size = [0.10, 0.05, 0.07]",
            "size = [1e300, 0.05, 0.07]",
            ["object.size (x)", "at most 100"],
        ),
    ] {
        assert!(text.contains(from), "{from}");
        write(&d, "m.toml", &text.replacen(from, to, 1));
        let err = refused(&["run", "m.toml"], &d, &want);
        assert!(!err.contains("diverged"), "{err}");
        assert!(err.len() < 400, "a short message: {err}");
    }
}
