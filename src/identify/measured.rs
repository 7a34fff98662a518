//! Measured force waveforms from CSV files as texture analysers and robot force sensors
//! export them: a header row with named columns, units in the header (`Force (N)`,
//! `Force (g)`, `Force (kg)`, `Time (s)`, `Time (ms)`, `Distance (mm)`), separated by
//! commas, tabs or semicolons. Grams-force and kilograms-force become newtons.

use std::path::Path;

use crate::error::{Error, Result};

/// Standard gravity, m/s^2 (for gram- and kilogram-force).
pub const STANDARD_GRAVITY: f64 = 9.80665;

/// A measured waveform in SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct Measured {
    /// Sample times, s, strictly increasing.
    pub time_s: Vec<f64>,
    /// Force, N.
    pub force_n: Vec<f64>,
    /// Tool displacement, m, when the file has it.
    pub displacement_m: Option<Vec<f64>>,
}

/// Which columns to read: a header name (case-insensitive, units ignored) or a 0-based
/// index; `None` finds the column by its name (`time`/`t`, `force`/`load`,
/// `distance`/`displacement`/`position`).
#[derive(Debug, Clone, Default)]
pub struct Columns {
    /// Time column.
    pub time: Option<String>,
    /// Force column.
    pub force: Option<String>,
    /// Displacement column (optional in the file).
    pub displacement: Option<String>,
}

fn err(source: &str, msg: String) -> Error {
    Error::Data {
        path: source.to_string(),
        message: msg,
    }
}

/// Splits `Force (g)` or `Force [g]` into (`force`, Some(`g`)).
fn name_and_unit(h: &str) -> (String, Option<String>) {
    let h = h.trim().trim_start_matches('\u{feff}');
    for (open, close) in [('(', ')'), ('[', ']')] {
        if let (Some(a), Some(b)) = (h.find(open), h.rfind(close))
            && a < b
        {
            return (
                h[..a].trim().to_lowercase(),
                Some(h[a + 1..b].trim().to_string()),
            );
        }
    }
    (h.to_lowercase(), None)
}

fn time_scale(unit: Option<&str>) -> Option<f64> {
    match unit.map(|u| u.to_lowercase()) {
        None => Some(1.0),
        Some(u) => match u.as_str() {
            "s" | "sec" | "secs" | "second" | "seconds" => Some(1.0),
            "ms" | "msec" => Some(1e-3),
            "us" | "µs" => Some(1e-6),
            "min" => Some(60.0),
            _ => None,
        },
    }
}

fn force_scale(unit: Option<&str>) -> Option<f64> {
    match unit {
        None => Some(1.0),
        Some(u) => match u.to_lowercase().as_str() {
            "n" | "newton" | "newtons" => Some(1.0),
            "kn" => Some(1e3),
            "mn" if u == "mN" => Some(1e-3),
            "g" | "gf" | "grams" | "gram" => Some(1e-3 * STANDARD_GRAVITY),
            "kg" | "kgf" => Some(STANDARD_GRAVITY),
            _ => None,
        },
    }
}

fn length_scale(unit: Option<&str>) -> Option<f64> {
    match unit.map(|u| u.to_lowercase()) {
        None => Some(1.0),
        Some(u) => match u.as_str() {
            "m" => Some(1.0),
            "cm" => Some(1e-2),
            "mm" => Some(1e-3),
            "um" | "µm" => Some(1e-6),
            _ => None,
        },
    }
}

impl Measured {
    /// Reads a CSV file.
    pub fn from_path(path: &Path, cols: &Columns) -> Result<Measured> {
        let text = crate::files::read_capped_text(
            path,
            crate::files::MAX_CSV_BYTES,
            "a measured-force CSV",
        )?;
        Measured::from_csv_str(&text, &path.display().to_string(), cols)
    }

    /// Parses CSV text; `source` names it in messages.
    pub fn from_csv_str(text: &str, source: &str, cols: &Columns) -> Result<Measured> {
        if text.trim().is_empty() {
            return Err(err(
                source,
                "the file is empty: expected a header row and samples".into(),
            ));
        }
        // Exports often start with a few lines about the test; the header is the first
        // line naming a time and a force column (or, failing that, the first line).
        let lines: Vec<&str> = text.lines().collect();
        let looks_like_header = |l: &str| {
            let low = l.to_lowercase();
            low.contains("time") && (low.contains("force") || low.contains("load"))
        };
        let skip = lines
            .iter()
            .take(50)
            .position(|l| looks_like_header(l))
            .unwrap_or_else(|| lines.iter().position(|l| !l.trim().is_empty()).unwrap_or(0));
        let header_line = lines[skip];
        let body: String = lines[skip..].join("\n");
        let delimiter = [b',', b'\t', b';']
            .into_iter()
            .max_by_key(|&d| header_line.bytes().filter(|&b| b == d).count())
            .unwrap_or(b',');
        let mut reader = csv::ReaderBuilder::new()
            .delimiter(delimiter)
            .flexible(true)
            .trim(csv::Trim::All)
            .from_reader(body.as_bytes());
        let headers: Vec<(String, Option<String>)> = reader
            .headers()
            .map_err(|e| err(source, format!("cannot read the header row: {e}")))?
            .iter()
            .map(name_and_unit)
            .collect();
        let names: Vec<String> = headers.iter().map(|h| h.0.clone()).collect();
        let find = |wanted: &Option<String>,
                    keys: &[&str],
                    what: &str,
                    required: bool|
         -> Result<Option<usize>> {
            if let Some(w) = wanted {
                if let Ok(i) = w.parse::<usize>() {
                    return if i < headers.len() {
                        Ok(Some(i))
                    } else {
                        Err(err(
                            source,
                            format!(
                                "{what} column {i} does not exist: the file has {} columns",
                                headers.len()
                            ),
                        ))
                    };
                }
                let lw = name_and_unit(w).0;
                return headers
                    .iter()
                    .position(|h| h.0 == lw)
                    .map(Some)
                    .ok_or_else(|| {
                        err(
                            source,
                            format!("no {what} column named {w:?}; the columns are {names:?}"),
                        )
                    });
            }
            let found = headers.iter().position(|h| {
                keys.iter()
                    .any(|k| h.0 == *k || h.0.starts_with(&format!("{k} ")))
            });
            match (found, required) {
                (Some(i), _) => Ok(Some(i)),
                (None, false) => Ok(None),
                (None, true) => Err(err(
                    source,
                    format!(
                        "missing {what} column: none of {names:?} looks like one (name it {keys:?}, or choose it with a flag)"
                    ),
                )),
            }
        };
        let ti = find(&cols.time, &["time", "t", "time s"], "time", true)?.expect("required");
        let fi = find(&cols.force, &["force", "load", "f"], "force", true)?.expect("required");
        let di = find(
            &cols.displacement,
            &["distance", "displacement", "position", "travel"],
            "displacement",
            false,
        )?;
        let label = |i: usize| format!("column {} ({:?})", i + 1, names[i]);
        for (a, b, ca, cb) in [
            ("time", "force", Some(ti), Some(fi)),
            ("time", "displacement", Some(ti), di),
            ("force", "displacement", Some(fi), di),
        ] {
            if let (Some(x), Some(y)) = (ca, cb)
                && x == y
            {
                return Err(err(
                    source,
                    format!(
                        "the {a} and {b} columns are both {}: choose two different columns",
                        label(x)
                    ),
                ));
            }
        }
        let unit_of = |i: usize| headers[i].1.as_deref();
        let ts = time_scale(unit_of(ti)).ok_or_else(|| {
            err(
                source,
                format!(
                    "unknown time unit {:?} (use s or ms)",
                    unit_of(ti).unwrap_or("")
                ),
            )
        })?;
        let fs = force_scale(unit_of(fi)).ok_or_else(|| {
            err(
                source,
                format!(
                    "unknown force unit {:?} (use N, kN, mN, g or kg)",
                    unit_of(fi).unwrap_or("")
                ),
            )
        })?;
        let ds = match di {
            Some(i) => Some(length_scale(unit_of(i)).ok_or_else(|| {
                err(
                    source,
                    format!(
                        "unknown distance unit {:?} (use m, cm, mm)",
                        unit_of(i).unwrap_or("")
                    ),
                )
            })?),
            None => None,
        };
        let mut m = Measured {
            time_s: Vec::new(),
            force_n: Vec::new(),
            displacement_m: ds.map(|_| Vec::new()),
        };
        for (k, rec) in reader.records().enumerate() {
            let line = skip + k + 2;
            let rec = rec.map_err(|e| err(source, format!("line {line}: {e}")))?;
            if rec.iter().all(|c| c.is_empty()) {
                continue;
            }
            if rec.iter().skip(headers.len()).any(|c| !c.is_empty()) {
                let hint = if delimiter == b','
                    && rec.iter().any(|c| c.chars().all(|ch| ch.is_ascii_digit()))
                {
                    " (a decimal comma? in a comma-separated file write 0.5, not 0,5)"
                } else {
                    ""
                };
                return Err(err(
                    source,
                    format!(
                        "line {line}: {} fields where the header has {}{hint}",
                        rec.len(),
                        headers.len()
                    ),
                ));
            }
            let cell = |i: usize, what: &str| -> Result<f64> {
                let c = rec.get(i).ok_or_else(|| {
                    err(
                        source,
                        format!("line {line}: no {what} value (column {})", i + 1),
                    )
                })?;
                let v: f64 = c.parse().map_err(|_| {
                    err(
                        source,
                        format!("line {line}: {what} value {c:?} is not a number"),
                    )
                })?;
                if v.is_finite() {
                    Ok(v)
                } else {
                    Err(err(
                        source,
                        format!("line {line}: {what} value {c:?} is not finite"),
                    ))
                }
            };
            let t = cell(ti, "time")? * ts;
            if let Some(&prev) = m.time_s.last()
                && t <= prev
            {
                return Err(err(
                    source,
                    format!(
                        "line {line}: time {t} s does not come after {prev} s (times must increase)"
                    ),
                ));
            }
            let f = cell(fi, "force")? * fs;
            let within = |v: f64, max: f64, what: &str, unit: &str| -> Result<f64> {
                if v.abs() <= max {
                    Ok(v)
                } else {
                    Err(err(
                        source,
                        format!(
                            "line {line}: {what} {} {unit} is not a physical sample (a \
                             compression test stays within {} {unit})",
                            crate::scene::validate::num(v),
                            crate::scene::validate::num(max)
                        ),
                    ))
                }
            };
            m.time_s.push(within(t, MAX_TIME_S, "time", "s")?);
            m.force_n.push(within(f, MAX_FORCE_N, "force", "N")?);
            if let (Some(i), Some(d), Some(s)) = (di, m.displacement_m.as_mut(), ds) {
                let x = cell(i, "displacement")? * s;
                d.push(within(x, MAX_DISPLACEMENT_M, "displacement", "m")?);
            }
        }
        if m.time_s.len() < 2 {
            return Err(err(source, "the file has fewer than two samples".into()));
        }
        let last = m.time_s[m.time_s.len() - 1];
        if last <= 0.0 {
            return Err(err(
                source,
                format!(
                    "every sample is at or before t = 0 (the last at {} s): a measurement's \
                     times count from the start of the test, as the scene's keyframes do",
                    crate::scene::validate::num(last)
                ),
            ));
        }
        Ok(m)
    }

    /// The force at time `t_s` by linear interpolation (held at the ends), N.
    pub fn force_at(&self, t_s: f64) -> f64 {
        interpolate(&self.time_s, &self.force_n, t_s)
    }
}

/// Largest force magnitude accepted in a measurement, N.
pub const MAX_FORCE_N: f64 = 1e6;
/// Largest time magnitude accepted in a measurement, s (about 11 days).
pub const MAX_TIME_S: f64 = 1e6;
/// Largest displacement magnitude accepted in a measurement, m.
pub const MAX_DISPLACEMENT_M: f64 = 10.0;

/// Linear interpolation of `(xs, ys)` at `x`, held constant outside.
pub fn interpolate(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    let n = xs.len();
    if n == 0 {
        return 0.0;
    }
    if x <= xs[0] {
        return ys[0];
    }
    if x >= xs[n - 1] {
        return ys[n - 1];
    }
    let j = xs.partition_point(|&v| v <= x);
    let w = (x - xs[j - 1]) / (xs[j] - xs[j - 1]);
    ys[j - 1] + w * (ys[j] - ys[j - 1])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Result<Measured> {
        Measured::from_csv_str(s, "m.csv", &Columns::default())
    }

    #[test]
    fn units_and_separators() {
        let m = parse("Time (ms);Force (g);Distance (mm)\n0;100;0\n500;200;1.5\n").unwrap();
        assert_eq!(m.time_s, vec![0.0, 0.5]);
        assert!((m.force_n[1] - 0.2 * STANDARD_GRAVITY).abs() < 1e-12);
        assert!((m.displacement_m.as_ref().unwrap()[1] - 0.0015).abs() < 1e-15);
        let m = parse("t\tForce [kg]\n0\t1\n1\t2\n").unwrap();
        assert!((m.force_n[0] - STANDARD_GRAVITY).abs() < 1e-12 && m.displacement_m.is_none());
        let m = parse("Time (s),Force (N)\n0,1\n1,3\n").unwrap();
        assert_eq!(m.force_at(0.5), 2.0);
        // A preamble before the header, as texture-analyser exports have.
        let m = parse("Test: dough 2:1\nOperator: x\n\nTime (s)\tForce (g)\n0\t1\n1\t2\n").unwrap();
        assert_eq!(m.time_s, vec![0.0, 1.0]);
        let e = parse("Test: dough\nTime (s),Force (N)\n0,1\n1,x\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 4: force value \"x\""), "{e}");
    }

    #[test]
    fn malformed_inputs_are_named() {
        let e = |s: &str| parse(s).unwrap_err().to_string();
        assert!(e("").contains("empty"));
        assert!(e("Time (s),Pressure (Pa)\n0,1\n1,2\n").contains("missing force column"));
        assert!(
            e("Time (s),Force (N)\n0,1\n0.5,abc\n")
                .contains("line 3: force value \"abc\" is not a number")
        );
        assert!(
            e("Time (s),Force (N)\n0,1\n1,2\n0.5,3\n")
                .contains("line 4: time 0.5 s does not come after 1 s")
        );
        assert!(e("Time (h),Force (N)\n0,1\n1,2\n").contains("unknown time unit \"h\""));
        assert!(e("Time (s),Force (lbf)\n0,1\n1,2\n").contains("unknown force unit \"lbf\""));
        assert!(e("Time (s),Force (N)\n").contains("fewer than two samples"));
        let cols = Columns {
            force: Some("Load".into()),
            ..Columns::default()
        };
        let msg = Measured::from_csv_str("Time (s),Force (N)\n0,1\n1,2\n", "m.csv", &cols)
            .unwrap_err()
            .to_string();
        assert!(msg.contains("no force column named \"Load\""), "{msg}");
    }
}
