#!/usr/bin/env bash
# One-shot device report: on a machine with a GPU, in one go (under 8 minutes
# on a real GPU), runs
#   1. bench --copy           the adapter's memory bandwidth (buffer copy, read + written)
#   2. bench --backend gpu    32^3, 64^3, 128^3 points, each row's bandwidth as a fraction
#                             of (1)
#   3. check                  the default and prism scenes, GPU against CPU
#   4. sweep --backend gpu    the default scene, refine 1, 2, 3, both integrators
#   5. haptic --backend gpu   a 20 s scripted session (overruns, jitter)
#   6. bench --contact        the contact report, the volume penalty's cost ratio
#   7. bench --dispatch       the default scene on the CPU and on the GPU's per-phase
#                             and fused kernels, both integrators: wall time and
#                             dispatches per simulated second (refine 1 and 2); then the
#                             implicit solve gated against every iteration dispatched
#                             (20x10x14, 40x20x28, 64x64x64 at tolerances 1e-3 and
#                             1e-6): iterations, dispatches, bytes and ms per step
# and writes <out>/report.md and <out>/report.json (plus each step's raw output). A step
# that fails is reported as failed with its exit status and the last lines of its output;
# the others still run.
#
# Usage: scripts/gpu-report.sh [--small] [--out DIR] [--bin PATH] [--skip STEP,...]
#   --small  tiny sizes (8^3 and 16^3 points, refine 1 with the symplectic integrator,
#            0.2 s scenes, a 1 s session on a 4 x 2 x 3 lattice allowed to lag behind
#            real time): what the tests run on lavapipe
#   --skip   steps to leave out (copy, bench, check_default, check_prism, sweep, haptic,
#            contact, dispatch), reported as skipped
#   --out    output folder (default gpu-report)
#   --bin    the rheotouch binary (default: build target/release/rheotouch)
set -uo pipefail

small=0
out=gpu-report
bin=""
skip=","
while [ $# -gt 0 ]; do
    case "$1" in
        --small) small=1 ;;
        --skip) skip=",$2,"; shift ;;
        --out) out="$2"; shift ;;
        --bin) bin="$2"; shift ;;
        -h|--help) sed -n '2,24p' "$0"; exit 0 ;;
        *) echo "gpu-report: unknown option $1 (see --help)" >&2; exit 2 ;;
    esac
    shift
done
root="$(cd "$(dirname "$0")/.." && pwd)"
if [ -z "$bin" ]; then
    (cd "$root" && cargo build --release --quiet) || { echo "gpu-report: build failed" >&2; exit 1; }
    bin="$root/target/release/rheotouch"
fi
if ! command -v python3 > /dev/null; then
    echo "gpu-report: python3 is needed to write the report" >&2
    exit 1
fi
mkdir -p "$out/scenes" || exit 1

if [ "$small" = 1 ]; then
    divisions=(7,7,7 15,15,15)
    sweep_grid=(--refine=1 --dt=0.0001 --integrator=symplectic)
    session_s=1
    scene_s=0.2
    min_time=0.2
    dispatch_refine=(--refine 1 --lattice 4x2x3 --tolerance 1e-3)
else
    divisions=(31,31,31 63,63,63 127,127,127)
    sweep_grid=(--refine=1,2,3 --dt=0.0001,0.001 --integrator=symplectic,implicit)
    session_s=20
    scene_s=""
    min_time=1
    dispatch_refine=(--refine 1 --refine 2)
fi

# The scenes, shortened in --small mode.
for s in default prism; do
    if [ -n "$scene_s" ]; then
        sed -E "s/^duration = [0-9.e+-]+/duration = $scene_s/" "$root/scenes/$s.toml" > "$out/scenes/$s.toml"
    else
        cp "$root/scenes/$s.toml" "$out/scenes/$s.toml"
    fi
done
# The haptic session's scene: the default experiment, on a 4 x 2 x 3 lattice at 0.5 ms in
# --small mode (a software rasteriser cannot keep the full one in real time), with a 30 s
# haptic.max_lag there: --small checks that the session runs and reports through the
# script, and a software rasteriser on a loaded CI machine falls more than the default
# 0.1 s behind real time (what the session's steps/s then shows, instead of a fault).
if [ "$small" = 1 ]; then
    { sed -E -e 's/^divisions = .*/divisions = [4, 2, 3]/' -e 's/^dt = [0-9.e+-]+/dt = 5e-4/' \
        -e 's/^every = [0-9.e+-]+/every = 1e-3/' \
        -e 's/^k = /young = 10800.0 # /' -e 's/^c1 = /eta1 = 54.0 # /' -e 's/^c2 = /eta2 = 8100.0 # /' \
        "$root/scenes/default.toml"
      printf '\n[haptic]\nmax_lag = 30.0\n'; } > "$out/scenes/haptic.toml"
else
    cp "$root/scenes/default.toml" "$out/scenes/haptic.toml"
fi

# step NAME SECONDS COMMAND...: runs it under a time limit, stdout to NAME.out, stderr to
# NAME.err, and its status and wall time to NAME.status.
step() {
    local name="$1" limit="$2"
    shift 2
    if [[ "$skip" == *",$name,"* ]]; then
        echo "skip 0" > "$out/$name.status"
        return
    fi
    echo "gpu-report: $name ..." >&2
    local t0 ms
    t0=$(date +%s%N)
    timeout "$limit" "$@" > "$out/$name.out" 2> "$out/$name.err"
    local rc=$?
    ms=$(( ($(date +%s%N) - t0) / 1000000 ))
    printf '%d %d.%03d\n' "$rc" $((ms / 1000)) $((ms % 1000)) > "$out/$name.status"
    [ "$rc" = 0 ] || echo "gpu-report: $name failed (exit $rc)" >&2
}

bench_div=()
for d in "${divisions[@]}"; do bench_div+=(--divisions "$d"); done
step copy 120 "$bin" bench --copy --json --min-time "$min_time"
step bench 240 "$bin" bench --backend gpu --json --min-time "$min_time" "${bench_div[@]}"
step check_default 240 "$bin" check --json "$out/scenes/default.toml"
step check_prism 240 "$bin" check --json "$out/scenes/prism.toml"
sweep_args=("${sweep_grid[@]}" --backend=gpu --out "$out/sweep")
[ -n "$scene_s" ] && sweep_args+=(--duration "$scene_s")
step sweep 300 "$bin" sweep "$out/scenes/default.toml" "${sweep_args[@]}"
step haptic 120 "$bin" haptic "$out/scenes/haptic.toml" --device scripted --backend gpu \
    --duration "$session_s" --stats "$out/haptic.json"
step contact 240 "$bin" bench --contact --json --backend both --min-time "$min_time"
step dispatch 300 "$bin" bench --dispatch --json --min-time "$min_time" "${dispatch_refine[@]}"

python3 - "$out" "$small" <<'EOF'
import json, os, sys
out, small = sys.argv[1], sys.argv[2] == "1"

def status(name):
    try:
        rc, wall = open(os.path.join(out, name + ".status")).read().split()
        if rc == "skip":
            return "skipped", None
        return int(rc), float(wall)
    except (OSError, ValueError):
        return None, None

def lines(name):
    rows = []
    try:
        for l in open(os.path.join(out, name + ".out")):
            l = l.strip()
            if l.startswith("{"):
                try:
                    rows.append(json.loads(l))
                except json.JSONDecodeError:
                    pass
    except OSError:
        pass
    return rows

def why(name):
    if report["steps"][name]["exit"] == "skipped":
        return "skipped"
    return "failed: " + " / ".join(tail(name))

def tail(name, n=6):
    try:
        return open(os.path.join(out, name + ".err")).read().strip().splitlines()[-n:]
    except OSError:
        return []

report = {"small": small, "steps": {}}
md = ["# rheotouch device report", ""]
for name in ["copy", "bench", "check_default", "check_prism", "sweep", "haptic", "contact", "dispatch"]:
    rc, wall = status(name)
    report["steps"][name] = {"exit": rc, "wall_s": wall}
copy = lines("copy")
peak = copy[0]["bandwidth_gb_s"] if copy else None
adapter = copy[0]["backend"] if copy else "(no adapter: the copy step failed)"
md += [f"Adapter: {adapter}", "", "| step | exit | wall s |", "|---|---|---|"]
for name, s in report["steps"].items():
    md.append(f"| {name} | {s['exit']} | {s['wall_s'] if s['wall_s'] is None else round(s['wall_s'], 1)} |")
md.append("")
report["copy"] = copy[0] if copy else None
md += ["## Memory bandwidth and step throughput", ""]
md.append(f"Copy: {peak:.2f} GB/s (read plus written)." if peak else "Copy: not measured.")
md += ["", "| divisions | nodes | backend | steps/s | ns/link | GB/s | of copy |", "|---|---|---|---|---|---|---|"]
bench = lines("bench")
for r in bench:
    r["fraction_of_copy"] = r["bandwidth_gb_s"] / peak if peak else None
    d = "x".join(str(x) for x in r["divisions"])
    frac = f"{100 * r['fraction_of_copy']:.0f} %" if peak else "-"
    md.append(f"| {d} | {r['nodes']} | {r['backend'][:40]} | {r['steps_per_s']:.1f} | {r['ns_per_link']:.2f} | {r['bandwidth_gb_s']:.2f} | {frac} |")
report["bench"] = bench
md += ["", "## GPU against CPU (`check`)", "",
       "| scene | steps | max position dev (m) | tolerance (m) | max force dev (N) | tolerance (N) | peak force (N) |",
       "|---|---|---|---|---|---|---|"]
for name in ["check_default", "check_prism"]:
    rows = lines(name)
    report[name] = rows[0] if rows else None
    if rows:
        c = rows[0]
        md.append(f"| {name[6:]} | {c['steps']} | {c['max_position_dev_m']:.3e} | {c['position_tol_m']:.3e} | "
                  f"{c['max_force_dev_n']:.3e} | {c['force_tol_n']:.3e} | {c['peak_force_n']:.3f} |")
    else:
        md.append(f"| {name[6:]} | {why(name)} | | | | | |")
md += ["", "## Sweep of the default scene on the GPU", ""]
try:
    md += open(os.path.join(out, "sweep", "sweep.md")).read().strip().splitlines()
    report["sweep"] = os.path.join(out, "sweep", "sweep.csv")
except OSError:
    md.append(why("sweep"))
    report["sweep"] = None
md += ["", "## Haptic session on the GPU", ""]
try:
    h = json.load(open(os.path.join(out, "haptic.json")))
    report["haptic"] = h
    md.append("```")
    md.append(json.dumps(h, indent=1)[:2000])
    md.append("```")
except (OSError, json.JSONDecodeError):
    report["haptic"] = None
    md.append(why("haptic"))
md += ["", "## Contact report", ""]
contact = lines("contact")
report["contact"] = contact
if contact:
    for r in contact:
        md.append("- " + json.dumps(r)[:400])
else:
    md.append(why("contact"))
md += ["", "## Dispatches: per-phase against fused kernels", "",
       "| divisions | integrator | dt s | path | s per sim s | dispatches per sim s | vs cpu |",
       "|---|---|---|---|---|---|---|"]
dispatch = [r for r in lines("dispatch") if "tolerance" not in r]
solve = [r for r in lines("dispatch") if "tolerance" in r]
report["dispatch"] = dispatch
report["solve"] = solve
for r in dispatch:
    d = "x".join(str(x) for x in r["divisions"])
    per = "-" if r["dispatches_per_sim_s"] is None else f"{r['dispatches_per_sim_s']:.0f}"
    vs = "-" if r["vs_cpu"] is None else f"{r['vs_cpu']:.2f}x"
    md.append(f"| {d} | {r['integrator']} | {r['dt_s']:g} | {r['path']} | {r['wall_s_per_sim_s']:.3f} | {per} | {vs} |")
if not dispatch:
    md.append(why("dispatch"))
md += ["", "## Implicit solve on the per-phase path: gated against every iteration dispatched", "",
       "| divisions | tolerance | path | steps | iterations/step | dispatches recorded | launched | vector passes/iteration | solve MB/step | ms/step |",
       "|---|---|---|---|---|---|---|---|---|---|"]
for r in solve:
    d = "x".join(str(x) for x in r["divisions"])
    ms = "-" if r["wall_s_per_step"] is None else f"{1e3 * r['wall_s_per_step']:.2f}"
    md.append(f"| {d} | {r['tolerance']:g} | {r['path']} | {r['steps']} | {r['iterations_per_step']:.2f} | "
              f"{r['dispatches_recorded_per_step']:.0f} | {r['dispatches_launched_per_step']:.1f} | "
              f"{r['vector_passes_per_iteration']} | {r['solve_bytes_per_step'] / 1e6:.2f} | {ms} |")
if not solve:
    md.append(why("dispatch"))
open(os.path.join(out, "report.md"), "w").write("\n".join(md) + "\n")
json.dump(report, open(os.path.join(out, "report.json"), "w"), indent=1)
failed = [n for n, s in report["steps"].items() if s["exit"] not in (0, "skipped")]
print(f"wrote {out}/report.md and {out}/report.json" + (f"; failed: {', '.join(failed)}" if failed else ""))
sys.exit(1 if failed else 0)
EOF
