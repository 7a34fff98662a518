//! Python bindings of rheotouch (PyO3, NumPy): scenes read and changed by key path, a
//! stepping simulation with NumPy arrays out, the force record of a run, identification
//! and synthetic measurements. The GIL is released while the simulation steps. Errors of
//! bad input raise `ValueError` with the message the CLI prints.

use std::path::PathBuf;
use std::sync::Mutex;

use numpy::ndarray::Array2;
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

use rheotouch::identify::fit::{self, PARAM_NAMES};
use rheotouch::identify::synth::{SynthOptions, synthesize};
use rheotouch::identify::{Measured, phases, report};
use rheotouch::output::columns::{self, Column};
use rheotouch::output::csv_out;
use rheotouch::{Stepper, ToolState};

/// A library error as a Python exception: bad input is a `ValueError` with the CLI's
/// message, a device or GPU failure a `RuntimeError`.
fn py_err(e: rheotouch::Error) -> PyErr {
    match e {
        rheotouch::Error::Gpu(_) | rheotouch::Error::Device(_) => {
            PyRuntimeError::new_err(e.to_string())
        }
        _ => PyValueError::new_err(e.to_string()),
    }
}

/// A scene (the TOML scene format of the CLI, validated the same way).
#[pyclass(name = "Scene", module = "rheotouch")]
#[derive(Clone)]
struct PyScene {
    inner: rheotouch::Scene,
}

/// The TOML value at `path` in `table` (parts separated by dots; an array element by its
/// index or, for arrays of tables such as `tool`, by its `name`).
fn lookup<'a>(table: &'a mut toml::Value, key: &str) -> PyResult<&'a mut toml::Value> {
    let mut v = table;
    for part in key.split('.') {
        v = match v {
            toml::Value::Table(t) => t
                .get_mut(part)
                .ok_or_else(|| PyValueError::new_err(format!("{key}: no key {part:?}")))?,
            toml::Value::Array(a) => {
                let i = match part.parse::<usize>() {
                    Ok(i) => i,
                    Err(_) => a
                        .iter()
                        .position(|e| e.get("name").and_then(|n| n.as_str()) == Some(part))
                        .ok_or_else(|| {
                            PyValueError::new_err(format!("{key}: no element named {part:?}"))
                        })?,
                };
                let n = a.len();
                a.get_mut(i).ok_or_else(|| {
                    PyValueError::new_err(format!("{key}: index {i} out of range ({n} elements)"))
                })?
            }
            _ => {
                return Err(PyValueError::new_err(format!(
                    "{key}: {part:?} is inside a value, not a table"
                )));
            }
        };
    }
    Ok(v)
}

fn to_py(py: Python<'_>, v: &toml::Value) -> PyResult<Py<PyAny>> {
    Ok(match v {
        toml::Value::String(s) => s.into_pyobject(py)?.into_any().unbind(),
        toml::Value::Integer(i) => i.into_pyobject(py)?.into_any().unbind(),
        toml::Value::Float(f) => f.into_pyobject(py)?.into_any().unbind(),
        toml::Value::Boolean(b) => PyBool::new(py, *b).to_owned().into_any().unbind(),
        toml::Value::Datetime(d) => d.to_string().into_pyobject(py)?.into_any().unbind(),
        toml::Value::Array(a) => {
            let items = a
                .iter()
                .map(|e| to_py(py, e))
                .collect::<PyResult<Vec<_>>>()?;
            PyList::new(py, items)?.into_any().unbind()
        }
        toml::Value::Table(t) => {
            let d = PyDict::new(py);
            for (k, e) in t {
                d.set_item(k, to_py(py, e)?)?;
            }
            d.into_any().unbind()
        }
    })
}

fn from_py(v: &Bound<'_, PyAny>) -> PyResult<toml::Value> {
    // NumPy arrays and scalars: through their Python equivalents.
    if v.hasattr("tolist")? && !v.is_instance_of::<PyString>() {
        return from_py(&v.call_method0("tolist")?);
    }
    if v.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        return Ok(toml::Value::Integer(v.extract()?));
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(v.extract()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(v.extract()?));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let items = v
            .try_iter()?
            .map(|e| from_py(&e?))
            .collect::<PyResult<Vec<_>>>()?;
        return Ok(toml::Value::Array(items));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let mut t = toml::Table::new();
        for (k, e) in d.iter() {
            t.insert(k.extract::<String>()?, from_py(&e)?);
        }
        return Ok(toml::Value::Table(t));
    }
    Err(PyValueError::new_err(format!(
        "cannot put a {} into a scene (use numbers, strings, booleans, lists, dicts)",
        v.get_type().name()?
    )))
}

impl PyScene {
    fn table(&self) -> PyResult<toml::Value> {
        toml::from_str::<toml::Table>(&self.inner.to_toml())
            .map(toml::Value::Table)
            .map_err(|e| PyRuntimeError::new_err(format!("scene as TOML: {e}")))
    }
}

#[pymethods]
impl PyScene {
    /// The paper's compression experiment (the CLI's default scene).
    #[staticmethod]
    fn default() -> Self {
        PyScene {
            inner: rheotouch::Scene::default_scene(),
        }
    }

    /// A scene from TOML text; a bad scene raises ValueError with the CLI's message.
    #[staticmethod]
    fn from_toml(text: &str) -> PyResult<Self> {
        rheotouch::Scene::from_toml_str(text, "<python>")
            .map(|inner| PyScene { inner })
            .map_err(py_err)
    }

    /// A scene from a TOML file (relative paths in it, such as STL meshes, from its folder).
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        rheotouch::Scene::from_path(&path)
            .map(|inner| PyScene { inner })
            .map_err(py_err)
    }

    /// The scene as TOML (runnable with `rheotouch run`).
    fn to_toml(&self) -> String {
        self.inner.to_toml()
    }

    /// A value by key path, e.g. `scene["material.k"]` (N/m), `scene["tool.plate_left.lambda"]`.
    fn __getitem__(&self, py: Python<'_>, key: &str) -> PyResult<Py<PyAny>> {
        let mut t = self.table()?;
        to_py(py, lookup(&mut t, key)?)
    }

    /// Changes a value by key path (a missing last key is added); the changed scene is
    /// validated as the CLI does, and a bad value raises ValueError leaving the scene as
    /// it was.
    fn __setitem__(&mut self, key: &str, value: &Bound<'_, PyAny>) -> PyResult<()> {
        // A value TOML cannot hold (an integer past 64 bits, an object) is refused naming
        // the key, as a scene file's would be.
        let new = from_py(value).map_err(|e| {
            let py = value.py();
            let what = if e.is_instance_of::<pyo3::exceptions::PyOverflowError>(py) {
                "an integer too large (at most 2^63 - 1)".to_string()
            } else {
                e.value(py).to_string()
            };
            PyValueError::new_err(format!("invalid scene: {key}: {what}"))
        })?;
        let mut t = self.table()?;
        let (parent, last) = match key.rsplit_once('.') {
            Some((p, l)) => (lookup(&mut t, p)?, l),
            None => (&mut t, key),
        };
        match parent {
            toml::Value::Table(tab) => {
                tab.insert(last.to_string(), new);
            }
            toml::Value::Array(a) => {
                let i: usize = last.parse().map_err(|_| {
                    PyValueError::new_err(format!("{key}: {last:?} is not an index"))
                })?;
                let n = a.len();
                *a.get_mut(i).ok_or_else(|| {
                    PyValueError::new_err(format!("{key}: index {i} out of range ({n} elements)"))
                })? = new;
            }
            _ => return Err(PyValueError::new_err(format!("{key}: not inside a table"))),
        }
        let text = toml::to_string(&t).map_err(|e| PyValueError::new_err(format!("{key}: {e}")))?;
        self.inner = rheotouch::Scene::from_toml_str(&text, "<python>").map_err(py_err)?;
        Ok(())
    }

    fn __repr__(&self) -> String {
        let o = &self.inner.object;
        format!(
            "Scene({} x {} x {} m, {:?} divisions, {} tools, {} s)",
            o.size[0],
            o.size[1],
            o.size[2],
            o.divisions,
            self.inner.tools.len(),
            self.inner.simulation.duration
        )
    }
}

/// Opens `scene` on `backend` (`auto`, `cpu` or `gpu`) through the library's front door
/// ([`rheotouch::Simulation::open`], the rule the CLI uses), with its notices (the adapter
/// chosen or the CPU fallback and why, the stability warning) as the lines the CLI prints.
fn open(
    scene: &rheotouch::Scene,
    backend: &str,
) -> rheotouch::Result<(Box<dyn Stepper>, Vec<String>)> {
    let sim = rheotouch::Simulation::open(scene, backend.parse()?)?;
    let notices = sim.notices.iter().map(|n| n.to_string()).collect();
    Ok((sim.into_stepper(), notices))
}

/// Writes the front door's notices to Python's `sys.stderr`, one line each, as the CLI
/// does on its stderr.
fn say_notices(py: Python<'_>, notices: &[String]) -> PyResult<()> {
    if notices.is_empty() {
        return Ok(());
    }
    let err = py.import("sys")?.getattr("stderr")?;
    for n in notices {
        err.call_method1("write", (format!("{n}\n"),))?;
    }
    Ok(())
}

/// Every row of a run's record (a run observer).
struct Rows(Vec<Vec<f64>>);

impl rheotouch::run::RunObserver for Rows {
    fn sample(&mut self, _sample: &rheotouch::Sample, row: &[f64]) -> rheotouch::Result<()> {
        self.0.push(row.to_vec());
        Ok(())
    }
}

/// Stops a run when Python has a signal to handle (Ctrl-C): looked at between samples
/// and every few thousand steps, at most every 20 ms of wall time; the signal's exception
/// (`KeyboardInterrupt`) is kept to be raised once the run has stopped.
struct Signals {
    last: std::time::Instant,
    raised: Option<PyErr>,
}

impl Signals {
    fn new() -> Self {
        Signals {
            last: std::time::Instant::now(),
            raised: None,
        }
    }

    /// Whether a signal handler raised (runs Python's handlers, so takes the GIL).
    fn check(&mut self) -> bool {
        if self.raised.is_some() {
            return true;
        }
        if self.last.elapsed() < std::time::Duration::from_millis(20) {
            return false;
        }
        self.last = std::time::Instant::now();
        self.raised = Python::attach(|py| py.check_signals().err());
        self.raised.is_some()
    }
}

impl rheotouch::run::RunObserver for Signals {
    fn wants_stop(&mut self) -> bool {
        self.check()
    }
}

/// A sample as a dict of the record's columns (the CSV header's names).
fn sample_dict<'py>(
    py: Python<'py>,
    cols: &[Column],
    s: &rheotouch::Sample,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for c in cols {
        d.set_item(c.name(), c.value(s))?;
    }
    Ok(d)
}

/// A simulation of a scene, stepped from Python.
#[pyclass(name = "Simulation", module = "rheotouch")]
struct PySimulation {
    scene: rheotouch::Scene,
    stepper: Mutex<Box<dyn Stepper>>,
    notices: Vec<String>,
    /// The record's columns (the keys of `sample()`'s dict).
    columns: Vec<Column>,
}

impl PySimulation {
    fn with<T>(&self, f: impl FnOnce(&mut dyn Stepper) -> rheotouch::Result<T>) -> PyResult<T> {
        let mut st = self
            .stepper
            .lock()
            .map_err(|_| PyRuntimeError::new_err("the simulation is broken (a step panicked)"))?;
        f(st.as_mut()).map_err(py_err)
    }

    fn nodes<'py>(py: Python<'py>, v: Vec<[f64; 3]>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let n = v.len();
        let a = Array2::from_shape_vec((n, 3), v.into_iter().flatten().collect())
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok(PyArray2::from_owned_array(py, a))
    }
}

#[pymethods]
impl PySimulation {
    /// `Simulation(scene, backend="auto")`: `auto` uses a hardware GPU when there is one,
    /// else the CPU (a software adapter such as lavapipe is passed over); `cpu` the f64
    /// reference; `gpu` the GPU (an error without an adapter). What was chosen and why is
    /// written to `sys.stderr` as the CLI prints it, and kept in `notices`.
    #[new]
    #[pyo3(signature = (scene, backend = "auto"))]
    fn new(py: Python<'_>, scene: &PyScene, backend: &str) -> PyResult<Self> {
        let s = scene.inner.clone();
        let b = backend.to_string();
        let (stepper, notices) = py.detach(move || open(&s, &b)).map_err(py_err)?;
        say_notices(py, &notices)?;
        Ok(PySimulation {
            scene: scene.inner.clone(),
            columns: columns::columns(stepper.model()),
            stepper: Mutex::new(stepper),
            notices,
        })
    }

    /// Advances by `seconds` of simulated time (rounded to whole steps), releasing the GIL.
    fn advance(&self, py: Python<'_>, seconds: f64) -> PyResult<()> {
        if !(seconds >= 0.0 && seconds.is_finite()) {
            return Err(PyValueError::new_err(format!(
                "advance: {seconds} s: must be a non-negative number of seconds"
            )));
        }
        // In batches of about 50 ms of wall time, Python's signal handlers run between
        // them: Ctrl-C raises KeyboardInterrupt at a whole step (`t` says how far it got).
        let mut left = self.with(|st| Ok((seconds / st.step_s()).round() as u64))?;
        let mut batch = 16u64;
        while left > 0 {
            let n = batch.min(left);
            let t0 = std::time::Instant::now();
            py.detach(|| self.with(|st| st.advance(n)))?;
            left -= n;
            py.check_signals()?;
            let took = t0.elapsed().as_secs_f64();
            batch = if took < 0.025 {
                batch.saturating_mul(2)
            } else if took > 0.1 {
                (batch / 2).max(1)
            } else {
                batch
            };
        }
        Ok(())
    }

    /// Simulated time, s.
    #[getter]
    fn t(&self) -> PyResult<f64> {
        self.with(|st| Ok(st.time_s()))
    }

    /// How the backend was chosen: the lines the CLI prints (`GPU adapter: ...`,
    /// `notice: ...`, `warning: ...`), in order.
    #[getter]
    fn notices(&self) -> Vec<String> {
        self.notices.clone()
    }

    /// The backend, e.g. `cpu (f64, 2 threads)`.
    #[getter]
    fn backend(&self) -> PyResult<String> {
        self.with(|st| Ok(st.backend_name()))
    }

    /// Node displacements from rest, an N x 3 array, m.
    fn displacements<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let v = py.detach(|| self.with(|st| st.displacements_m()))?;
        Self::nodes(py, v)
    }

    /// Node velocities, an N x 3 array, m/s.
    fn velocities<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let v = py.detach(|| self.with(|st| st.velocities_m_s()))?;
        Self::nodes(py, v)
    }

    /// The forces now: a dict with the CSV record's columns (`t` s, `<tool>_fx` N, ...).
    fn sample<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = py.detach(|| self.with(|st| st.sample()))?;
        sample_dict(py, &self.columns, &s)
    }

    /// Drives tool `name` from Python: its reference point at `position` (m) now, moving
    /// on at `velocity` (m/s, default still) for at most 10 ms until the next call.
    #[pyo3(signature = (name, position, velocity = [0.0, 0.0, 0.0]))]
    fn set_tool_pose(&self, name: &str, position: [f64; 3], velocity: [f64; 3]) -> PyResult<()> {
        let tool = self
            .scene
            .tools
            .iter()
            .position(|t| t.name == name)
            .ok_or_else(|| {
                let names: Vec<&str> = self.scene.tools.iter().map(|t| t.name.as_str()).collect();
                PyValueError::new_err(format!("no tool named {name:?}; the tools are {names:?}"))
            })?;
        if position.iter().chain(&velocity).any(|v| !v.is_finite()) {
            return Err(PyValueError::new_err(format!(
                "set_tool_pose {name}: position and velocity must be finite"
            )));
        }
        self.with(|st| {
            let time_s = st.time_s();
            st.set_tool_state(
                tool,
                Some(ToolState::at_position(position, velocity, time_s)),
            );
            Ok(())
        })
    }
}

/// Runs `scene` to its duration; returns one array per CSV column of the CLI's record
/// (same names, same numbers).
#[pyfunction]
#[pyo3(signature = (scene, backend = "cpu"))]
fn run<'py>(py: Python<'py>, scene: &PyScene, backend: &str) -> PyResult<Bound<'py, PyDict>> {
    let s = scene.inner.clone();
    let b = backend.to_string();
    let mut signals = Signals::new();
    let result = py.detach(|| -> rheotouch::Result<_> {
        let (mut st, notices) = open(&s, &b)?;
        let mut rows = Rows(Vec::new());
        rheotouch::run::run_scene(&s, st.as_mut(), &mut [&mut rows, &mut signals])?;
        Ok((csv_out::header(st.model()), rows.0, notices))
    });
    if let Some(e) = signals.raised.take() {
        return Err(e);
    }
    let (columns, rows, notices) = result.map_err(py_err)?;
    say_notices(py, &notices)?;
    let d = PyDict::new(py);
    for (j, c) in columns.iter().enumerate() {
        let col: Vec<f64> = rows.iter().map(|r| r[j]).collect();
        d.set_item(c, PyArray1::from_vec(py, col))?;
    }
    Ok(d)
}

/// A synthetic measurement of `scene`: `time_s`, `force_n` (the force on the first tool
/// against its normal, with Gaussian noise of `noise` N) and `displacement_m`; with
/// `compliance` (m/N) the tools give way by that times their force, as on a compliant
/// testing machine, while `displacement_m` records their commanded path.
#[pyfunction]
#[pyo3(signature = (scene, noise = 0.0, rate = 100.0, seed = 1, until = None, compliance = 0.0))]
fn synth<'py>(
    py: Python<'py>,
    scene: &PyScene,
    noise: f64,
    rate: f64,
    seed: u64,
    until: Option<f64>,
    compliance: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let s = scene.inner.clone();
    let m = py
        .detach(move || {
            synthesize(
                &s,
                &SynthOptions {
                    rate_hz: rate,
                    noise_n: noise,
                    seed,
                    tool: 0,
                    until_s: until,
                    compliance_m_per_n: compliance,
                },
            )
        })
        .map_err(py_err)?;
    let d = PyDict::new(py);
    d.set_item("time_s", PyArray1::from_vec(py, m.time_s))?;
    d.set_item("force_n", PyArray1::from_vec(py, m.force_n))?;
    match m.displacement_m {
        Some(x) => d.set_item("displacement_m", PyArray1::from_vec(py, x))?,
        None => d.set_item("displacement_m", py.None())?,
    }
    Ok(d)
}

fn param_index(what: &str, n: &str) -> PyResult<usize> {
    PARAM_NAMES
        .iter()
        .position(|p| p.eq_ignore_ascii_case(n.trim()))
        .ok_or_else(|| {
            PyValueError::new_err(format!(
                "{what} {n:?}: not a parameter; use {PARAM_NAMES:?}"
            ))
        })
}

/// Fits `[lambda, mu, k, c1, c2, mass]` of `scene` (default: the paper's experiment) to
/// a measured force waveform (`time_s` s, `force_n` N, the force on the first tool against
/// its normal); `fix` holds parameters (e.g. `["mass"]`). Returns the fitted scene and a
/// report dict (values, relative one-sigma errors, correlations, flags with reasons, the
/// error per phase against the noise floor, the Markdown report); `compliance` (m/N)
/// simulates the testing machine's compliance in series with the tools.
#[pyfunction]
#[pyo3(signature = (time_s, force_n, scene = None, fix = Vec::new(), method = "levenberg-marquardt", starts = 8, profile = Vec::new(), compliance = 0.0))]
#[allow(clippy::too_many_arguments)]
fn identify<'py>(
    py: Python<'py>,
    time_s: Vec<f64>,
    force_n: Vec<f64>,
    scene: Option<&PyScene>,
    fix: Vec<String>,
    method: &str,
    starts: usize,
    profile: Vec<String>,
    compliance: f64,
) -> PyResult<(PyScene, Bound<'py, PyDict>)> {
    if time_s.len() != force_n.len() || time_s.len() < 2 {
        return Err(PyValueError::new_err(format!(
            "identify: {} times and {} forces: give equally many, at least 2",
            time_s.len(),
            force_n.len()
        )));
    }
    if let Some(i) = (0..time_s.len()).find(|&i| !time_s[i].is_finite() || !force_n[i].is_finite())
    {
        return Err(PyValueError::new_err(format!(
            "identify: sample {i} is not finite (t = {}, f = {})",
            time_s[i], force_n[i]
        )));
    }
    if let Some(i) = (1..time_s.len()).find(|&i| time_s[i] <= time_s[i - 1]) {
        return Err(PyValueError::new_err(format!(
            "identify: times must increase: sample {i} at {} s follows {} s",
            time_s[i],
            time_s[i - 1]
        )));
    }
    let scene = scene.map_or_else(rheotouch::Scene::default_scene, |s| s.inner.clone());
    let fixed = fix
        .iter()
        .map(|n| param_index("fix", n))
        .collect::<PyResult<Vec<_>>>()?;
    let profiled = profile
        .iter()
        .map(|n| param_index("profile", n))
        .collect::<PyResult<Vec<_>>>()?;
    let method = match method {
        "levenberg-marquardt" | "lm" => fit::Method::LevenbergMarquardt,
        "nelder-mead" | "nm" => fit::Method::NelderMead,
        other => {
            return Err(PyValueError::new_err(format!(
                "method {other:?}: use \"levenberg-marquardt\" or \"nelder-mead\""
            )));
        }
    };
    let m = Measured {
        time_s,
        force_n,
        displacement_m: None,
    };
    let s = scene.clone();
    let (f, md) = py
        .detach(move || -> rheotouch::Result<_> {
            let end = *m.time_s.last().expect("checked");
            let ph = phases::from_scene(&s, end).unwrap_or_else(|| phases::from_data(&m));
            let opts = fit::FitOptions {
                fixed,
                method,
                starts: starts.max(1),
                max_iters: match method {
                    fit::Method::NelderMead => fit::NM_ITERATIONS,
                    fit::Method::LevenbergMarquardt => fit::LM_ITERATIONS,
                },
                profile: fit::ProfileRequest {
                    flagged: false,
                    params: profiled,
                },
                compliance_m_per_n: compliance,
                ..fit::FitOptions::default()
            };
            let t0 = std::time::Instant::now();
            let f = rheotouch::identify::identify(&s, &m, &ph, &opts)?;
            let md = report::markdown(&f, "the measurement", t0.elapsed().as_secs_f64());
            Ok((f, md))
        })
        .map_err(py_err)?;
    let d = PyDict::new(py);
    let named = |v: &[f64; fit::NP]| -> PyResult<Bound<'py, PyDict>> {
        let p = PyDict::new(py);
        for ((n, x), present) in PARAM_NAMES.iter().zip(v).zip(f.present) {
            if present {
                p.set_item(n, x)?;
            }
        }
        Ok(p)
    };
    d.set_item("params", named(&f.params)?)?;
    d.set_item("initial", named(&f.initial)?)?;
    d.set_item(
        "sigma_relative",
        named(&f.log_sigma.map(|s| s.exp() - 1.0))?,
    )?;
    // One entry per flagged parameter: its reasons joined where it has several.
    let flags = PyDict::new(py);
    for (i, name) in PARAM_NAMES.iter().enumerate() {
        let reasons: Vec<&str> = f
            .flags
            .iter()
            .filter(|fl| fl.param == i)
            .map(|fl| fl.reason.as_str())
            .collect();
        if !reasons.is_empty() {
            flags.set_item(name, reasons.join(" "))?;
        }
    }
    d.set_item("flags", flags)?;
    let corr = Array2::from_shape_fn((6, 6), |(i, j)| f.correlation[i][j]);
    d.set_item("correlation", PyArray2::from_owned_array(py, corr))?;
    d.set_item("mae_overall_n", f.mae_overall_n)?;
    d.set_item("mae_loading_n", f.mae_loading_n)?;
    d.set_item("mae_holding_n", f.mae_holding_n)?;
    d.set_item("mae_initial_n", f.mae_initial_n)?;
    d.set_item("noise_sigma_n", f.noise_sigma_n)?;
    d.set_item("noise_floor_n", f.noise_floor_n)?;
    d.set_item("evaluations", f.evaluations)?;
    d.set_item("stop", &f.stop)?;
    d.set_item("report_md", md)?;
    let fitted = PyScene {
        inner: fit::with_params(&scene, &f.params),
    };
    Ok((fitted, d))
}

/// The module `rheotouch._rheotouch` (re-exported by the `rheotouch` package).
#[pymodule]
fn _rheotouch(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyScene>()?;
    m.add_class::<PySimulation>()?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(synth, m)?)?;
    m.add_function(wrap_pyfunction!(identify, m)?)?;
    Ok(())
}
