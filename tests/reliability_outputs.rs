//! Every output is written whole or not at all, against the binary: a full disk (a
//! file-size limit, `RLIMIT_FSIZE`, stands in for it) leaves the file that was there and no
//! temporary, a streamed CSV keeps its whole rows beside it, two writers of one path leave
//! one whole file, two outputs of one command on one path and an output in a folder that
//! cannot be written are refused before the work. `docs/reliability.md` states the rules.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::{bin, default_scene_file as default_scene};

fn tmp(name: &str) -> PathBuf {
    common::scratch("out", name)
}

/// Runs `cmd` with every file it writes limited to `limit` bytes (writes past it fail
/// with EFBIG, as on a full disk; SIGXFSZ is ignored so that they fail instead of killing
/// the process).
fn with_file_limit(cmd: &mut Command, limit: u64) -> Output {
    use std::os::unix::process::CommandExt;
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            let r = libc::rlimit {
                rlim_cur: limit,
                rlim_max: limit,
            };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &r) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    cmd.output().unwrap()
}

/// The names in `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn no_temporaries(dir: &Path) {
    let left: Vec<String> = names(dir)
        .into_iter()
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(
        left.is_empty(),
        "temporaries left in {}: {left:?}",
        dir.display()
    );
}

#[test]
fn a_full_disk_keeps_the_old_csv_and_the_whole_rows_beside_it() {
    let d = tmp("csv");
    let scene = default_scene(&d, 2.0);
    let out = d.join("f.csv");
    std::fs::write(&out, "the old record\n").unwrap();
    // The record is about 300 kB (2001 rows); the limit cuts it a fifth of the way in.
    let o = with_file_limit(
        bin()
            .args(["run", "--quiet", "--backend", "cpu"])
            .arg(&scene)
            .arg("--out")
            .arg(&out),
        64 << 10,
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(
        std::fs::read_to_string(&out).unwrap(),
        "the old record\n",
        "the file that was there is kept: {err}"
    );
    let partial = d.join("f.csv.partial");
    let text = std::fs::read_to_string(&partial).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let fields = lines[0].split(',').count();
    assert!(lines.len() > 100, "{} lines kept", lines.len());
    for (i, l) in lines.iter().enumerate().skip(1) {
        assert_eq!(l.split(',').count(), fields, "line {} is cut: {l:?}", i + 1);
        let t: f64 = l.split(',').next().unwrap().parse().unwrap();
        assert!(
            (t - (i - 1) as f64 * 1e-3).abs() < 1e-9,
            "line {}: t = {t}",
            i + 1
        );
    }
    assert!(text.ends_with('\n'));
    let said = format!(
        "the {} whole rows that reached the disk are kept in",
        lines.len() - 1
    );
    assert!(err.contains(&said), "no {said:?} in {err}");
    assert!(err.contains("was left as it was"), "{err}");
    assert!(
        !err.contains("rows computed before the error are kept in"),
        "{err}"
    );
    no_temporaries(&d);
}

#[test]
fn a_full_disk_leaves_every_other_output_as_it_was() {
    let d = tmp("others");
    let scene = default_scene(&d, 0.5);
    let old = "the old contents\n";
    // Each output is larger than the limit; each was there before with other contents.
    let plot = d.join("p.svg");
    let synth = d.join("m.csv");
    let vtk = d.join("vtk");
    std::fs::create_dir_all(&vtk).unwrap();
    let snapshot = vtk.join("lattice_00000.vtk");
    for p in [&plot, &synth, &snapshot] {
        std::fs::write(p, old).unwrap();
    }
    let runs: Vec<(&str, Vec<std::ffi::OsString>, &Path)> = vec![
        (
            "run --plot",
            vec![
                "run".into(),
                "--backend".into(),
                "cpu".into(),
                scene.clone().into(),
                "--plot".into(),
                plot.clone().into(),
            ],
            &plot,
        ),
        (
            "run --vtk",
            vec![
                "run".into(),
                "--backend".into(),
                "cpu".into(),
                scene.clone().into(),
                "--vtk".into(),
                vtk.clone().into(),
            ],
            &snapshot,
        ),
        (
            "synth --out",
            vec![
                "synth".into(),
                "--scene".into(),
                scene.clone().into(),
                "--rate".into(),
                "2000".into(),
                "--out".into(),
                synth.clone().into(),
            ],
            &synth,
        ),
    ];
    for (what, args, path) in runs {
        let o = with_file_limit(bin().args(&args), 4 << 10);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{what} succeeded: {err}");
        assert!(!err.contains("panicked"), "{what}: {err}");
        assert!(
            err.contains("File too large"),
            "{what}: the OS error is named: {err}"
        );
        assert_eq!(
            std::fs::read_to_string(path).unwrap(),
            old,
            "{what}: {} was kept",
            path.display()
        );
        no_temporaries(path.parent().unwrap());
    }
}

#[test]
fn two_writers_of_one_path_leave_one_whole_file() {
    let d = tmp("two");
    let short = default_scene(&d, 0.3);
    let long = d.join("long.toml");
    std::fs::write(
        &long,
        std::fs::read_to_string(&short)
            .unwrap()
            .replace("duration = 0.3", "duration = 0.6"),
    )
    .unwrap();
    let out = d.join("f.csv");
    let start = |s: &Path| {
        bin()
            .args(["run", "--quiet", "--backend", "cpu"])
            .arg(s)
            .arg("--out")
            .arg(&out)
            .spawn()
            .unwrap()
    };
    let (mut a, mut b) = (start(&short), start(&long));
    assert!(a.wait().unwrap().success());
    assert!(b.wait().unwrap().success());
    // Whichever rename came last is the file: one run's record, whole, not a mix.
    let text = std::fs::read_to_string(&out).unwrap();
    let rows = text.lines().count() - 1;
    assert!(
        rows == 301 || rows == 601,
        "{rows} rows: a mix of the two runs"
    );
    let times: Vec<f64> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    for (i, t) in times.iter().enumerate() {
        assert!((t - i as f64 * 1e-3).abs() < 1e-9, "row {i}: t = {t}");
    }
    no_temporaries(&d);
}

#[test]
fn two_outputs_of_one_command_on_one_path_are_refused_naming_both_flags() {
    let d = tmp("same");
    let scene = default_scene(&d, 0.2);
    let s = scene.to_str().unwrap();
    let m = d.join("m.csv");
    assert!(
        bin()
            .args(["synth", "--scene", s, "--out"])
            .arg(&m)
            .status()
            .unwrap()
            .success()
    );
    let m = m.to_str().unwrap();
    std::fs::create_dir_all(d.join("r")).unwrap();
    let cases: Vec<(Vec<&str>, [&str; 2])> = vec![
        (
            vec!["run", s, "--out", "x.svg", "--plot", "x.svg"],
            ["--out x.svg", "--plot x.svg"],
        ),
        (
            vec!["run", s, "--out", "x.svg", "--plot", "./x.svg"],
            ["--out x.svg", "--plot ./x.svg"],
        ),
        (
            vec![
                "identify",
                m,
                "--scene",
                s,
                "--out",
                "r/report.md",
                "--report",
                "r",
            ],
            ["--out r/report.md", "--report (report.md)"],
        ),
        (
            vec![
                "identify",
                m,
                "--scene",
                s,
                "--out",
                "r/fit.svg",
                "--report",
                "r",
            ],
            ["--out r/fit.svg", "--report (fit.svg)"],
        ),
        (
            vec![
                "haptic", "--device", "scripted", "--ticks", "t.csv", "--stats", "t.csv",
            ],
            ["--ticks t.csv", "--stats t.csv"],
        ),
        (
            vec!["view", "--csv", "v.json", "--stats", "v.json"],
            ["--csv v.json", "--stats v.json"],
        ),
    ];
    for (args, flags) in cases {
        let o = bin().args(&args).current_dir(&d).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} succeeded");
        for f in flags {
            assert!(err.contains(f), "{args:?}: no {f:?} in {err}");
        }
        assert!(err.contains("are the same file"), "{args:?}: {err}");
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(
            !stdout.contains("link-updates/s") && !stdout.contains("wrote"),
            "{args:?}: refused only after the work: {stdout}"
        );
    }
    for f in ["x.svg", "t.csv", "v.json", "r/report.md", "r/fit.svg"] {
        assert!(!d.join(f).exists(), "{f} was written");
    }
}

#[test]
fn an_output_in_a_folder_that_cannot_be_written_is_refused_before_the_run() {
    let d = tmp("unwritable");
    // 30 s of simulation: refused before it, nothing on stdout (the run's first line).
    let scene = default_scene(&d, 30.0);
    let s = scene.to_str().unwrap();
    // /proc takes no new files, for root as for anyone.
    for args in [
        vec!["run", s, "--plot", "/proc/p.svg"],
        vec!["run", s, "--out", "/proc/f.csv"],
        vec!["synth", "--scene", s, "--out", "/proc/m.csv"],
    ] {
        let o = bin().args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(
            err.contains("cannot write in the folder /proc"),
            "{args:?}: {err}"
        );
        assert!(
            String::from_utf8_lossy(&o.stdout).is_empty(),
            "{args:?}: the run started"
        );
    }
}
