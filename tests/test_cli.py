"""The command line: JSON documents on stdout, one-line errors with exit code 2 and
nothing written, and the files each command promises."""

import csv
import gzip
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import chaindiff
from chaindiff._cli import main

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
PAPER = str(CONFIGS / "paper_two_element.yaml")


def run(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def test_critical_json_reproduces_table1_extension(capsys, tmp_path):
    code, out, err = run(capsys, "critical", PAPER, "--json", "--out", tmp_path)
    assert code == 0
    doc = json.loads(out)  # exactly one JSON document, nothing else on stdout
    assert set(doc) >= {"direction", "initial_state", "critical_rates", "intervals", "analytic"}
    assert doc["direction"] == "extend" and doc["initial_state"] == "00"
    assert doc["critical_rates"][0] == pytest.approx(26.44, abs=0.01)
    assert doc["analytic"]["asymptotic"] == pytest.approx(26.17, abs=0.01)
    basic = [{k: iv[k] for k in ("rates", "element", "next_state")} for iv in doc["intervals"]]
    assert basic == [
        {"rates": [0.0, doc["critical_rates"][0]], "element": 1, "next_state": "10"},
        {"rates": [doc["critical_rates"][0], 1000.0], "element": 2, "next_state": "01"},
    ]
    # each winner snaps alone over part of its interval (tests/test_alone.py checks where)
    first, second = doc["intervals"]
    assert first["alone"][0][0] == 0.0 and first["alone"][0][1] < doc["critical_rates"][0]
    assert second["alone"][-1][1] == 1000.0 and "element 1" in second["alone_note"]
    assert Path(doc["files"]["figure"]).stat().st_size > 10_000
    assert "critical rates of" in err  # progress goes to stderr


def test_critical_contraction_rates_are_signed_and_ordered_by_magnitude(capsys):
    code, out, _ = run(
        capsys, "critical", PAPER, "--direction", "contract", "--json", "--no-figure", "--rates", "0:500"
    )
    assert code == 0
    doc = json.loads(out)
    assert doc["critical_rates"][0] == pytest.approx(-27.79, abs=0.01)
    assert doc["analytic"]["asymptotic"] == pytest.approx(-27.51, abs=0.01)
    edges = [r for iv in doc["intervals"] for r in iv["rates"]]
    assert edges == sorted(edges, key=abs) and edges[-1] == -500.0
    assert "-0.0" not in out


def test_simulate_writes_csv_and_figures(capsys, tmp_path):
    code, out, _ = run(capsys, "simulate", PAPER, "--json", "--out", tmp_path)
    assert code == 0
    doc = json.loads(out)
    assert doc["binary_states"] == ["00", "10", "11", "01", "00"]
    for name in ("timeseries", "response", "laws", "plane"):
        assert Path(doc["files"][name]).exists()
    with open(doc["files"]["timeseries"]) as f:
        assert f.readline().startswith("# chaindiff ")  # the provenance (test_sweep_json)
        rows = list(csv.reader(f))
    assert rows[0] == ["t_s", "rate_mm_per_s", "e1_mm", "e2_mm", "force1_N", "force2_N", "state"]
    assert len(rows) > 2000 and rows[1][-1] == "00"


def test_simulate_constant_rate_override(capsys, tmp_path):
    code, out, _ = run(capsys, "simulate", PAPER, "--rate", "29", "--json", "--out", tmp_path)
    assert code == 0
    assert json.loads(out)["binary_states"][:3] == ["00", "01", "11"]


@pytest.mark.parametrize(
    "scene_text,fragment",
    [
        ("chain: {damping: 0.015, elements: []}\n", "chain.elements: the chain is empty"),
        (
            "chain: {damping: -1, elements: [{law: trilinear, eps_max: 2, f_max: 0.3, eps_min: 6, f_min: -0.3}]}\n",
            "chain.damping: must be positive",
        ),
        (
            "chain:\n  damping: 0.015\n  elements:\n    - {law: trilinear, eps_max: 2, f_max: x, eps_min: 6, f_min: -0.3}\n",
            "chain.elements[0].f_max (element 1): must be a number",
        ),
        ("chain: [\n", "invalid YAML"),
    ],
)
def test_bad_scenes_exit_2_with_one_line_and_write_nothing(capsys, tmp_path, scene_text, fragment):
    scene = tmp_path / "scene.yaml"
    scene.write_text(scene_text)
    out_dir = tmp_path / "out"
    for command in ("simulate", "critical"):
        code, out, err = run(
            capsys,
            command,
            scene,
            "--out",
            out_dir,
            "--rate" if command == "simulate" else "--json",
            *(["10"] if command == "simulate" else []),
        )
        assert code == 2
        assert out == ""
        assert fragment in err and err.count("\n") == 1
        assert not out_dir.exists()


def test_missing_file_and_bad_arguments_exit_2(capsys, tmp_path):
    assert run(capsys, "critical", tmp_path / "none.yaml")[0] == 2
    assert run(capsys, "critical", PAPER, "--initial", "1,2,3")[0] == 2
    assert run(capsys, "critical", PAPER, "--rates", "50:10")[0] == 2
    code, _, err = run(capsys, "simulate", CONFIGS / "minimal.yaml", "--out", tmp_path / "o")
    assert code == 2 and "no input" in err and not (tmp_path / "o").exists()


def test_no_traceback_from_the_installed_command(tmp_path):
    scene = tmp_path / "scene.yaml"
    scene.write_text(
        "chain: {damping: .nan, elements: [{law: trilinear, eps_max: 2, f_max: 0.3, eps_min: 6, f_min: -0.3}]}\n"
    )
    proc = subprocess.run([sys.executable, "-m", "chaindiff", "critical", str(scene)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.strip() == "chaindiff: error: chain.damping: must be a finite number (not NaN or inf)"


def test_the_installed_command_exits_with_everything_written(tmp_path):
    # `python -m chaindiff` ends without the interpreter's teardown (`_cli.run`): its
    # stdout, a pipe here and so block-buffered, must still come out whole, the files
    # closed, the exit status be main's, and its worker pool leave nothing behind for
    # multiprocessing's resource tracker to warn about (it prints to this stderr)
    cmd = [sys.executable, "-m", "chaindiff", "sweep", PAPER, "--rates", "20:30:11", "--json", "--out", str(tmp_path)]
    cmd += ["--workers", "1"]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr
    assert "leaked" not in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["element"] == [1] * 7 + [2] * 4  # as in test_sweep_json, in process
    with open(doc["files"]["csv"]) as f:
        assert len([line for line in f if not line.startswith("#")]) == 1 + 11  # header and every rate
    usage = subprocess.run([sys.executable, "-m", "chaindiff", "sweep", PAPER], capture_output=True, text=True)
    assert usage.returncode == 2 and "--rates" in usage.stderr


THREE = str(CONFIGS / "three_element.yaml")


def test_sweep_json(capsys, tmp_path):
    code, out, _ = run(capsys, "sweep", PAPER, "--rates", "20:30:11", "--json", "--out", tmp_path)
    assert code == 0
    doc = json.loads(out)
    assert doc["rates"] == pytest.approx(list(np.linspace(20, 30, 11)))
    assert doc["element"] == [1] * 7 + [2] * 4  # the critical rate is 26.44
    assert doc["next_state"][0] == "10" and doc["next_state"][-1] == "01"
    assert doc["failed"] == 0 and Path(doc["files"]["csv"]).exists()
    # every output records where it came from: the version and the scene file's digest
    stamp = {
        "chaindiff": chaindiff.__version__,
        "scene": PAPER,
        "scene_sha256": hashlib.sha256(Path(PAPER).read_bytes()).hexdigest(),
    }
    assert doc["provenance"] == stamp
    first, header = Path(doc["files"]["csv"]).read_text().splitlines()[:2]
    assert first == f"# chaindiff {stamp['chaindiff']}, from {PAPER} (sha256 {stamp['scene_sha256']})"
    assert header.startswith("rate_mm_per_s,")


@pytest.mark.slow  # 6 s on 2 cores: a worker process started and compiled (scale-out)
def test_sweep_in_a_worker_process(capsys, tmp_path):
    code, out, _ = run(capsys, "sweep", PAPER, "--rates", "20:30:11", "--json", "--workers", "1", "--out", tmp_path)
    assert code == 0
    assert json.loads(out)["element"] == [1] * 7 + [2] * 4  # as in process (test_sweep_json)
    code, _, err = run(capsys, "sweep", PAPER, "--rates", "20:30:11", "--workers", "-1", "--out", tmp_path)
    assert code == 2 and "--workers" in err


def test_sweep_contraction_log(capsys, tmp_path):
    code, out, _ = run(
        capsys, "sweep", PAPER, "--rates", "1:100:5", "--log", "--direction", "contract", "--json", "--out", tmp_path
    )
    doc = json.loads(out)
    assert code == 0 and doc["initial_state"] == "11"
    # --log: 5 log-spaced rates from 1 to 100 mm/s; contraction signs them negative.
    # rel 1e-12: the rates are parsed and spaced in float64, then printed as JSON.
    rates = -np.geomspace(1.0, 100.0, 5)
    assert doc["rates"] == pytest.approx(list(rates), rel=1e-12)
    # The paper's contraction critical rate, 27.79 mm/s (Table 1, row 2; docs/paper.md):
    # below it element 1 (the weaker in |f_min|) snaps first (11 -> 01), above it the
    # driven-end element 2 (11 -> 10). No swept rate is within 10 % of it.
    assert doc["element"] == [1 if abs(v) < 27.79 else 2 for v in rates] == [1, 1, 1, 2, 2]
    assert doc["next_state"] == ["01" if abs(v) < 27.79 else "10" for v in rates]


def test_equilibria_json(capsys, tmp_path):
    code, out, _ = run(capsys, "equilibria", PAPER, "--length", "8", "--json", "--out", tmp_path)
    assert code == 0
    doc = json.loads(out)
    states = {q["state"]: q for q in doc["equilibria"]}
    assert {"10", "01", "ss"} <= set(states)
    assert states["10"]["stable"] and not states["ss"]["stable"]
    assert sum(states["10"]["elongations"]) == pytest.approx(8.0)
    # K_eq < 0 for one element in "s" iff the other is stiffer than the spinodal slope:
    # s0, s1 stable (k_2 = 0.290 > 0.169 N/mm), 0s, 1s unstable (k_1 = 0.165 < 0.298).
    assert doc["stable_states_any_length"] == ["00", "01", "10", "11", "s0", "s1"]
    assert Path(doc["files"]["figure"]).exists()


def test_plan_json_and_replayable_scene(capsys, tmp_path):
    code, out, _ = run(
        capsys, "plan", THREE, "--extend-order", "3,1,2", "--contract-order", "1,2,3", "--json", "--out", tmp_path
    )
    assert code == 0
    doc = json.loads(out)
    assert doc["verified"] is True
    assert doc["states"] == ["000", "001", "101", "111", "011", "001", "000"]
    assert [s["element"] for s in doc["stages"]] == [3, 1, 2, 1, 2, 3]
    for s in doc["stages"]:
        lo, hi = sorted(abs(r) for r in s["rates"])
        assert lo < abs(s["rate"]) < hi
    # The written scene replays the plan with `simulate`.
    code, out, _ = run(capsys, "simulate", doc["files"]["scene"], "--json", "--out", tmp_path / "replay")
    assert code == 0 and json.loads(out)["binary_states"] == doc["states"]


def test_unreachable_plan_exits_3_naming_the_stage(capsys, tmp_path):
    code, out, err = run(capsys, "plan", PAPER, "--extend-order", "2,1", "--rates", "1:20", "--out", tmp_path)
    assert code == 3 and out == ""
    assert "stage 1 (extend, element 2): element 2 never snaps first from 00" in err
    assert err.count("\n") == 2  # the planning line and the reason
    assert run(capsys, "plan", PAPER, "--extend-order", "1,1")[0] == 2


def test_atlas_json(capsys, tmp_path):
    code, out, err = run(capsys, "atlas", THREE, "--json", "--out", tmp_path)
    assert code == 0
    doc = json.loads(out)
    assert doc["cycles_total"] == 36 and doc["cycles_achievable"] == 36
    assert doc["narrowest_interval"]["width"] > 1.0
    assert len(doc["cycles"]) == 36 and all(c["verified"] for c in doc["cycles"])
    assert Path(doc["files"]["diagram"]).exists()
    assert "atlas:" in err  # progress on stderr
    with gzip.open(doc["files"]["table"], "rt") as f:  # every cycle, its rates to every digit
        rows = list(csv.DictReader(f.readlines()[1:]))
    assert [(r["extend"], r["contract"]) for r in rows] == [
        (" ".join(map(str, c["extend"])), " ".join(map(str, c["contract"]))) for c in doc["cycles"]
    ]
    assert [float(r["s1_hi"]) for r in rows] == [c["stages"][0]["rates"][1] for c in doc["cycles"]]
    code, out, err = run(capsys, "atlas", THREE, "--json", "--out", tmp_path)  # run again: read back
    assert code == 0 and "read back" in err and json.loads(out)["cycles"] == doc["cycles"]
