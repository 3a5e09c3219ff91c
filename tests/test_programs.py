"""The program cache (`chaindiff._programs`): a second process traces nothing and
computes the same numbers, bit for bit, as the uncached program in this process.

Each check runs in fresh processes with a cache directory of its own, since a cache
is switched on once per process (and this one runs uncached, see conftest)."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import chaindiff as cd
from chaindiff._programs import program

SCRIPT = textwrap.dedent(
    """
    import json, jax, numpy as np
    jax.config.update("jax_enable_x64", True)
    import chaindiff as cd
    cd.enable_compilation_cache()
    import jax.numpy as jnp
    from chaindiff._programs import program

    traced = []

    @program
    def scaled(x, factor):
        traced.append(1)
        return {"y": jnp.sin(x) * factor, "n": x.size}

    out = scaled(jnp.linspace(0.0, 1.0, 5), 3.0)
    chain = cd.Chain([cd.polynomial_with_extrema(2.0, f, 6.0, -f) for f in (0.33, 0.58)], 0.015)
    s = cd.sweep(chain, [5.0, 40.0])
    print(json.dumps({"traced": len(traced), "y": np.asarray(out["y"]).tolist(), "n": int(out["n"]),
                      "t": np.asarray(s.time).tolist(), "element": np.asarray(s.element).tolist()}))
    """
)


def run_cached(cache) -> dict:
    env = {**os.environ, "CHAINDIFF_CACHE_DIR": str(cache), "JAX_PLATFORMS": "cpu"}
    env.pop("EQX_ON_ERROR", None)
    done = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.slow  # 11 s on 2 cores: two processes started on an empty cache
def test_a_second_process_loads_programs_instead_of_tracing(tmp_path):
    first = run_cached(tmp_path)
    assert first["traced"] == 1  # traced once, to export it
    assert sorted(p.name.split("-")[0] for p in (tmp_path / "programs").glob("*.jaxexport"))  # kept on disk
    second = run_cached(tmp_path)
    assert second["traced"] == 0  # loaded, not traced
    assert second == {**first, "traced": 0}  # same numbers and output structure, bit for bit

    # and the same as this process computes without any cache
    chain = cd.Chain([cd.polynomial_with_extrema(2.0, f, 6.0, -f) for f in (0.33, 0.58)], 0.015)
    s = cd.sweep(chain, [5.0, 40.0])
    np.testing.assert_array_equal(np.asarray(s.time), second["t"])
    np.testing.assert_array_equal(np.asarray(s.element), second["element"])


def test_an_uncached_process_runs_programs_as_plain_jit():
    calls = []

    @program
    def double(x):
        calls.append(1)
        return 2 * x

    assert float(double(np.float64(1.5))) == 3.0
    assert float(double(np.float64(2.5))) == 5.0
    assert len(calls) == 1  # one trace per shape, as eqx.filter_jit


def test_programs_compile_with_xla_options_only_where_xla_takes_them(monkeypatch):
    """On the CPU, programs compile with `XLA_OPTIONS` (this jaxlib knows them); an
    option that XLA rejects is dropped, not raised: the program compiles with XLA's
    defaults and computes the same."""
    import jax

    from chaindiff import _programs

    if jax.default_backend() == "cpu":
        assert _programs.compiler_options() == _programs.XLA_OPTIONS
    monkeypatch.setattr(_programs, "XLA_OPTIONS", {"xla_no_such_option": True})
    _programs.compiler_options.cache_clear()
    try:
        assert _programs.compiler_options() == {}

        @program
        def triple(x):
            return 3 * x

        assert float(triple(np.float64(1.5))) == 4.5
    finally:
        _programs.compiler_options.cache_clear()


def test_a_program_runs_inside_another_trace():
    """Called under jit, vmap or a derivative (as the design step calls `complete_stage`
    under jvp), a program is a plain nested `eqx.filter_jit`: JAX rejects compile options
    below the top level."""
    import jax

    @program
    def cube(x):
        return x**3

    assert float(jax.jit(cube)(np.float64(2.0))) == 8.0
    assert float(jax.grad(cube)(np.float64(2.0))) == 12.0
    np.testing.assert_array_equal(jax.vmap(cube)(np.arange(3.0)), [0.0, 1.0, 8.0])
