"""What a design costs: each shipped demo run as a user runs it (`chaindiff design`, a
whole process: import, compilation, the loop, the verification, the files), cold (an
empty compilation cache) and warm (a second run, the cache filled), against a baseline
checkout of chaindiff (another commit, checked out beside this one) in the same run.

Each run is split by the time its progress lines reach this script: from the start of
the process to step 0 (import, the verification before the loop, and the first step
with its tracing and compilation), the loop, and what comes after it (the
verification and the files). The step cost is the median step (this checkout's report
times every step; the baseline's is its loop over its steps). Also the peak memory
(resident set) of the process and what the run reached.

    git worktree add ../baseline <commit>      # the commit to compare against
    python benchmarks/design_cost.py --baseline ../baseline [--baseline ../other] [--demos 1,2,3]

A baseline that has the compilation cache (`chaindiff/_cache.py`) is run cold and
warm as this checkout is; an older one once, without.

Writes benchmarks/out/design_cost.csv and design_cost.md.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "out"
DEMOS = {
    1: "configs/paper_two_element_poly_design.yaml",
    2: "configs/four_element_design.yaml",
    3: "configs/robust_two_element_design.yaml",
    5: "configs/paper_pair_beams_design.yaml",
    7: "configs/paper_pair_beams_robust.yaml",
}

# Runs `chaindiff design` in this process and prints its peak resident set (kB) last.
RUNNER = """
import resource, sys
sys.path.insert(0, sys.argv[1])
from chaindiff._cli import main
code = main(sys.argv[2:])
print("PEAK_KB", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, "EXIT", code, file=sys.stderr)
"""


def run_demo(code_root: Path, demo: int, out: Path, cache: Path | None) -> dict:
    """One whole-process design run of `demo` with the chaindiff at `code_root`."""
    env = dict(os.environ)
    env.pop("EQX_ON_ERROR", None)
    if cache is None:
        env["CHAINDIFF_CACHE_DIR"] = "off"
    else:
        env["CHAINDIFF_CACHE_DIR"] = str(cache)
    env["PYTHONPATH"] = str(code_root)
    scene = code_root / DEMOS[demo]
    cmd = [sys.executable, "-c", RUNNER, str(code_root), "design", str(scene), "--out", str(out), "--json"]
    stamps = []  # (seconds since the start, line) of every line of progress
    with tempfile.TemporaryFile("w+") as stdout:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, env=env, stdout=stdout, stderr=subprocess.PIPE, text=True, cwd=code_root)
        for line in proc.stderr:
            stamps.append((time.perf_counter() - t0, line.rstrip("\n")))
        proc.wait()
        wall = time.perf_counter() - t0
        stdout.seek(0)
        text = stdout.read()
    log = "\n".join(line for _, line in stamps)
    peak = re.search(r"PEAK_KB (\d+) EXIT (\d+)", log)
    if peak is None:
        raise RuntimeError(f"demo {demo} failed under {code_root}:\n{log[-3000:]}")
    doc = json.loads(text.strip().splitlines()[-1])
    steps = [t for t, line in stamps if re.match(r"step +\d+ ", line)]
    row = {
        "wall_s": wall,
        "peak_mb": int(peak.group(1)) / 1024,
        "exit": int(peak.group(2)),
        "steps": doc["steps"],
        "verified": doc["verified"],
        "result": _result(doc),
        # from the start of the process to step 0's progress line, and the steps after it
        "before_step_0_s": steps[0] if steps else float("nan"),
        "loop_s": steps[-1] - steps[0] if steps else float("nan"),
        "after_loop_s": wall - steps[-1] if steps else float("nan"),
    }
    t = doc.get("timings")
    row["step_median_s"] = t["step_median_s"] if t else row["loop_s"] / max(len(steps) - 1, 1)
    # this checkout's own breakdown (the baseline has none): the checks before the loop,
    # the first step (its tracing and compilation), the verification after the loop
    for key in ("verification_before_s", "first_step_s", "verification_after_s"):
        row[key] = t[key] if t else float("nan")
    return row


def _result(doc: dict) -> str:
    after = doc["after"]
    if "atlas" in after:
        a = after["atlas"]
        width = (a["narrowest_interval"] or {}).get("width", 0.0)
        return f"{a['cycles_achievable']} of {a['cycles_total']} cycles, narrowest {width:.2f} mm/s"
    if "monte_carlo" in after:
        mc = after["monte_carlo"]
        return f"P(all targets) {mc['probability']:.3f} +- {mc['stderr']:.3f}"
    rates = [s["critical_rates"] for s in after["stages"]]
    return "critical rates " + " / ".join(", ".join(f"{r:.4f}" for r in rs) for rs in rates)


def main(demos: list[int], baselines: list[Path]) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    rows = []
    work = Path(tempfile.mkdtemp(prefix="design_cost_"))
    try:
        for demo in demos:
            cache = work / f"cache{demo}"
            for label in ("cold", "warm"):
                row = run_demo(ROOT, demo, work / f"new{demo}{label}" / "out.yaml", cache)
                rows.append({"demo": demo, "code": "this checkout", "cache": label, **row})
                _say(rows[-1])
            for k, base in enumerate(baselines):
                # a baseline with the compilation cache runs cold and warm too
                labels = ("cold", "warm") if (base / "chaindiff" / "_cache.py").exists() else ("none",)
                for label in labels:
                    where = None if label == "none" else work / f"cache{demo}_{k}"
                    row = run_demo(base, demo, work / f"old{demo}{k}{label}" / "out.yaml", where)
                    rows.append({"demo": demo, "code": f"baseline {_commit(base)}", "cache": label, **row})
                    _say(rows[-1])
    finally:
        shutil.rmtree(work, ignore_errors=True)
    keys = sorted({k for r in rows for k in r}, key=lambda k: list(rows[0]).index(k) if k in rows[0] else 99)
    with open(OUT / "design_cost.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    lines = [
        f"Measured {time.strftime('%Y-%m-%d')} on {os.cpu_count()} cores; this checkout {_commit(ROOT)}.",
        "",
        "| demo | code | cache | wall (s) | to step 0 (s) | of it: checks / first step (s) | loop (s) "
        "| after it (s) | of it: verification (s) | step (ms) | steps | peak (MB) | result |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['demo']} | {r['code']} | {r['cache']} | {r['wall_s']:.1f} | {r['before_step_0_s']:.1f} | "
            f"{r['verification_before_s']:.1f} / {r['first_step_s']:.1f} | {r['loop_s']:.1f} | "
            f"{r['after_loop_s']:.1f} | {r['verification_after_s']:.1f} | {1e3 * r['step_median_s']:.0f} | "
            f"{r['steps']} | {r['peak_mb']:.0f} | {r['result']} |"
        )
    (OUT / "design_cost.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {OUT / 'design_cost.csv'} and {OUT / 'design_cost.md'}")


def _commit(root: Path) -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "?"


def _say(row: dict) -> None:
    print(
        f"demo {row['demo']} ({row['code']}, cache {row['cache']}): {row['wall_s']:.1f} s, "
        f"peak {row['peak_mb']:.0f} MB, {row['steps']} steps, {row['result']}",
        flush=True,
    )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demos", default="1,2,3", help="comma-separated demo numbers (1, 2, 3, 5, 7)")
    parser.add_argument(
        "--baseline", type=Path, action="append", default=[], help="a checkout of another commit (repeatable)"
    )
    args = parser.parse_args()
    main([int(k) for k in args.demos.split(",")], args.baseline)
