"""Batches over several devices: a sweep (hence critical rates and atlases) and a
Monte-Carlo ensemble, run in a subprocess with 4 host devices, equal the same runs on
this process's single device, member for member."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import run_processes

import chaindiff as cd
from chaindiff._design._robust import monte_carlo

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "configs" / "four_element.yaml"
RATES = np.geomspace(1.0, 100.0, 37).tolist()  # 37: not a multiple of 4, so padded
TARGETS = (cd.Target(+1, 3, (1.0, 4.0)),)
ROBUST = cd.Robust(f_max=0.05, f_min=0.05, motor=0.5)

SCRIPT = f"""
import json, sys
import jax
jax.config.update("jax_enable_x64", True)
import chaindiff as cd
from chaindiff import Direction, Robust, Target
from chaindiff._design._robust import monte_carlo
assert len(jax.devices()) == 4, jax.devices()
chain = cd.load_scene({str(SCENE)!r}).chain
s = cd.sweep(chain, {RATES!r}, "extend", progress=False, chunk=16)
mc = monte_carlo(chain, {TARGETS!r}, {ROBUST!r}, count=30, rates_per_target=3)
print(json.dumps({{"element": s.element.tolist(), "time": s.time.tolist(), "mc": mc.as_dict()}}))
"""


@pytest.mark.slow  # 18 s on 2 cores in a subprocess (scale-out)
def test_four_devices_give_the_single_device_results():
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=4", "PYTHONPATH": str(ROOT)}
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=600, check=False
    )
    assert out.returncode == 0, out.stderr[-3000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    chain = cd.load_scene(SCENE).chain
    one = cd.sweep(chain, RATES, "extend", progress=False, chunk=16)
    assert got["element"] == one.element.tolist()
    # Each device compiles the batch at its own shape, so the vectorised arithmetic
    # may round differently; the adaptive steps carry that to ~1e-12 relative in the
    # event time, far inside the event's root-finding tolerance (1e-10).
    np.testing.assert_allclose(got["time"], one.time, rtol=1e-10)
    mc = monte_carlo(chain, TARGETS, ROBUST, count=30, rates_per_target=3)
    assert got["mc"] == mc.as_dict()


MULTIHOST = f"""
import json, sys
import jax
jax.config.update("jax_enable_x64", True)
import chaindiff as cd
cd.initialize_distributed(sys.argv[1], 2, int(sys.argv[2]))
assert jax.process_count() == 2 and len(jax.devices()) == 2
chain = cd.load_scene({str(SCENE)!r}).chain
s = cd.sweep(chain, {RATES!r}, "extend", progress=False, chunk=16)
print(json.dumps({{"element": s.element.tolist(), "time": s.time.tolist()}}))
"""


@pytest.mark.slow  # 14 s on 2 cores: two processes started and compiled (scale-out)
def test_two_processes_give_the_single_process_results():
    outs = run_processes(MULTIHOST, [])
    one = cd.sweep(cd.load_scene(SCENE).chain, RATES, "extend", progress=False, chunk=16)
    for stdout in outs:
        got = json.loads(stdout.strip().splitlines()[-1])  # every process holds the whole result
        assert got["element"] == one.element.tolist()
        np.testing.assert_allclose(got["time"], one.time, rtol=1e-10)  # as above
