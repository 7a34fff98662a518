"""The Python bindings against the CLI and the physics (run by scripts/test.sh)."""

import csv
import math
import os
import pathlib
import subprocess
import threading

import numpy as np
import pytest

import rheotouch

ROOT = pathlib.Path(__file__).resolve().parents[2]


def cli():
    """The rheotouch binary: $RHEOTOUCH_BIN, else the one cargo built last."""
    if os.environ.get("RHEOTOUCH_BIN"):
        return os.environ["RHEOTOUCH_BIN"]
    found = [ROOT / "target" / p / "rheotouch" for p in ("debug", "release")]
    found = [p for p in found if p.exists()]
    if not found:
        pytest.fail("no rheotouch binary: run cargo build first, or set RHEOTOUCH_BIN")
    return str(max(found, key=lambda p: p.stat().st_mtime))


def coarse(k=60.0, c1=1.5, c2=20.0):
    """The paper's experiment on 4 x 2 x 3 cells, 0.5 ms steps, loading and holding."""
    s = rheotouch.Scene.default()
    s["object.divisions"] = [4, 2, 3]
    s["simulation.dt"] = 5e-4
    s["simulation.duration"] = 3.0
    s["material.k"], s["material.c1"], s["material.c2"] = k, c1, c2
    return s


def test_the_run_record_equals_the_cli_csv_bit_for_bit(tmp_path):
    out = tmp_path / "forces.csv"
    subprocess.run(
        [cli(), "run", "--backend", "cpu", "-q", "--out", str(out)],
        check=True,
        capture_output=True,
    )
    with open(out) as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    record = rheotouch.run(rheotouch.Scene.default(), backend="cpu")
    assert list(record) == header
    for j, name in enumerate(header):
        from_cli = np.array([float(r[j]) for r in body])
        assert record[name].dtype == np.float64
        assert np.array_equal(record[name], from_cli, equal_nan=True), name
    # The paper's experiment: the plates push back equally and oppositely.
    assert np.max(np.abs(record["plate_left_fx"])) > 1.0
    assert np.allclose(record["plate_left_fx"], -record["plate_right_fx"], atol=1e-9)


def test_bad_values_raise_value_error_with_the_cli_message(tmp_path):
    good = rheotouch.Scene.default().to_toml()
    bad = good.replace("mass = 0.51", "mass = -0.51")
    assert bad != good
    with pytest.raises(ValueError) as e:
        rheotouch.Scene.from_toml(bad)
    path = tmp_path / "bad.toml"
    path.write_text(bad)
    r = subprocess.run([cli(), "run", str(path)], capture_output=True, text=True)
    assert r.returncode != 0
    assert str(e.value) in r.stderr, (str(e.value), r.stderr)
    assert "object.mass" in str(e.value)
    # A bad change by key path raises and leaves the scene as it was.
    s = rheotouch.Scene.default()
    with pytest.raises(ValueError, match="object.mass"):
        s["object.mass"] = -1.0
    assert s["object.mass"] == pytest.approx(0.51)
    with pytest.raises(ValueError, match="no key"):
        s["material.spring"]
    with pytest.raises(ValueError, match="backend"):
        rheotouch.Simulation(s, backend="tpu")


def test_values_by_key_path_round_trip_and_change_the_physics():
    s = rheotouch.Scene.default()
    assert s["material.k"] == 40.0
    assert s["tool.plate_left.lambda"] == s["tool.0.lambda"] == 2000.0
    s["material.k"] = 80.0
    again = rheotouch.Scene.from_toml(s.to_toml())
    assert again["material.k"] == 80.0
    s["simulation.duration"] = 1.0
    stiff = rheotouch.run(s)["plate_left_fx"]
    s["material.k"] = 40.0
    soft = rheotouch.run(s)["plate_left_fx"]
    # A stiffer spring pushes back harder at the end of loading.
    assert abs(stiff[-1]) > abs(soft[-1])


WATCHED = r"""
import _thread, signal, sys, threading
import rheotouch

# A shell's background job starts with SIGINT ignored, and Python then installs no handler
# (interrupt_main does nothing): put Python's own back.
signal.signal(signal.SIGINT, signal.default_int_handler)

s = rheotouch.Scene.default()
s["simulation.duration"] = 1e6
sim = rheotouch.Simulation(s, backend="cpu")
seen = []


def watch():
    # Python code that runs while the main thread is inside advance (its simulated time
    # has moved, and the call would run for days): possible only with the GIL released.
    while True:
        t = sim.t
        if t > 0.0:
            seen.append(t)
            _thread.interrupt_main()
            return


threading.Thread(target=watch, daemon=True).start()
try:
    sim.advance(1e6)
except KeyboardInterrupt:
    assert seen and seen[0] > 0.0 and sim.t >= seen[0], (seen, sim.t)
    print("watched", seen[0], sim.t, flush=True)
    sys.exit(0)
sys.exit(1)
"""


def test_stepping_releases_the_gil():
    import sys

    # Another thread reads the simulated time while advance(1e6 s) runs, and stops the
    # call from there. With the GIL held for the whole call, that thread could not run,
    # and the call would not return for days: the timeout is the failure, not a bound on
    # speed.
    p = subprocess.run(
        [sys.executable, "-c", WATCHED], capture_output=True, text=True, timeout=300
    )
    assert p.returncode == 0, (p.stdout, p.stderr)
    assert p.stdout.startswith("watched"), (p.stdout, p.stderr)


def test_a_simulation_steps_and_a_tool_is_driven_from_python():
    s = rheotouch.Scene.default()
    s["simulation.duration"] = 0.3
    keyframed = rheotouch.run(s)
    sim = rheotouch.Simulation(s, backend="cpu")
    assert sim.displacements().shape == (528, 3)
    # The left plate driven from Python along its keyframed press (2 cm/s), a pose per
    # millisecond with its velocity: the same force as the keyframes give.
    for i in range(250):
        t = i * 1e-3
        sim.set_tool_pose("plate_left", [0.02 * t, 0.025, 0.035], [0.02, 0.0, 0.0])
        sim.advance(1e-3)
    f = sim.sample()
    assert f["t"] == pytest.approx(0.25)
    want = keyframed["plate_left_fx"][np.argmin(np.abs(keyframed["t"] - 0.25))]
    assert want < -0.5
    assert f["plate_left_fx"] == pytest.approx(want, rel=1e-3)
    assert np.max(np.abs(sim.displacements()[:, 0])) > 1e-3
    assert np.all(np.isfinite(sim.velocities()))
    with pytest.raises(ValueError, match="no tool named"):
        sim.set_tool_pose("probe", [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="non-negative"):
        sim.advance(-1.0)


def test_identify_recovers_a_small_synthetic_case():
    truth = coarse()
    m = rheotouch.synth(truth, noise=0.01, rate=100.0, seed=3, until=3.0)
    assert m["time_s"].shape == (301,)
    guess = coarse(k=84.0, c1=0.9, c2=30.0)
    fitted, report = rheotouch.identify(m["time_s"], m["force_n"], scene=guess, fix=["mass"])
    for key, want in (("material.k", 60.0), ("material.c2", 20.0)):
        assert fitted[key] == pytest.approx(want, rel=0.05), (key, report["params"])
    assert report["params"]["mass"] == pytest.approx(0.51)
    floor = 0.01 * math.sqrt(2.0 / math.pi)
    assert report["mae_overall_n"] < 1.5 * floor
    assert report["correlation"].shape == (6, 6)
    assert "Correlations" in report["report_md"]
    assert isinstance(report["flags"], dict)
    with pytest.raises(ValueError, match="not a parameter"):
        rheotouch.identify(m["time_s"], m["force_n"], scene=guess, fix=["spring"])
    with pytest.raises(ValueError, match="times must increase"):
        rheotouch.identify([0.0, 0.0, 1.0], [0.0, 1.0, 2.0])


def test_a_compliant_machine_is_fitted_when_its_compliance_is_given():
    # Stiff plates on a machine of 2e-4 m/N (5000 N/m against the plates' 12 000 N/m):
    # the crosshead's travel is the same as on a rigid machine, the force is not (where
    # the crosshead stops, the plates' give lets them on: 1.65 N against 1.86 N at
    # 1.01 s); a fit that takes the machine as rigid flags lambda for it, one given the
    # compliance does not.
    truth = coarse()
    rigid = rheotouch.synth(truth, rate=100.0, until=3.0)
    soft = rheotouch.synth(truth, noise=0.01, rate=100.0, seed=3, until=3.0, compliance=2e-4)
    assert (soft["displacement_m"] == rigid["displacement_m"]).all()
    assert abs(soft["force_n"] - rigid["force_n"]).max() > 0.1
    guess = coarse(k=84.0, c1=0.9, c2=30.0)
    _, plain = rheotouch.identify(soft["time_s"], soft["force_n"], scene=guess, fix=["mass"])
    assert "machine" in plain["flags"]["lambda"]
    _, given = rheotouch.identify(
        soft["time_s"], soft["force_n"], scene=guess, fix=["mass"], compliance=2e-4
    )
    assert "machine" not in given["flags"].get("lambda", "")
    # Rigid: lambda is the pair in series (measured 615 N/m per node); given the
    # compliance, the contact's own within 3 of its standard errors (measured 2213, one
    # sigma 9.8 %).
    assert plain["params"]["lambda"] < 0.5 * 2000.0
    sigma = given["sigma_relative"]["lambda"]
    assert sigma < 0.15
    assert abs(math.log(given["params"]["lambda"] / 2000.0)) <= 3.0 * math.log1p(sigma)
    with pytest.raises(ValueError, match="compliance"):
        rheotouch.synth(truth, compliance=-1.0)


INTERRUPTED = r"""
import signal, sys, threading, time
import rheotouch

# A shell's background job starts with SIGINT ignored: put Python's own handler back.
signal.signal(signal.SIGINT, signal.default_int_handler)

s = rheotouch.Scene.default()
s["simulation.duration"] = 1e6
sim = rheotouch.Simulation(s, backend="cpu")
print("ready", flush=True)
try:
    if sys.argv[1] == "advance":
        sim.advance(1e6)
    else:
        rheotouch.run(s, backend="cpu")
except KeyboardInterrupt:
    # The state is whole: time stands at a whole step, and the simulation goes on.
    t = sim.t
    steps = t / 1e-4
    assert abs(steps - round(steps)) < 1e-6, t
    sim.advance(0.01)
    assert abs(sim.t - t - 0.01) < 1e-9, (t, sim.t)
    print("interrupted", t, flush=True)
    sys.exit(3)
print("finished", flush=True)
"""


@pytest.mark.parametrize("call", ["advance", "run"])
def test_ctrl_c_interrupts_a_long_call_and_keeps_the_state_whole(call):
    import signal
    import sys

    p = subprocess.Popen(
        [sys.executable, "-c", INTERRUPTED, call],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert p.stdout.readline().strip() == "ready"
    # Let it get well into the call (1e10 steps: it would run for days) before Ctrl-C.
    threading.Event().wait(1.5)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 3, (out, err)
    assert out.startswith("interrupted"), (out, err)


def test_a_value_toml_cannot_hold_is_refused_naming_the_key():
    s = rheotouch.Scene.default()
    with pytest.raises(ValueError, match=r"object\.divisions: an integer too large"):
        s["object.divisions"] = [10**20, 2, 3]
    # The scene is unchanged.
    assert s["object.divisions"] == [10, 5, 7]
