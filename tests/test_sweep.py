"""Batched sweeps equal a Python loop of single solves; failures are masked."""

import diffrax as dfx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import chaindiff as cd
from chaindiff import _results
from chaindiff._stage import first_crossing
from chaindiff._sweep import failure_reason


def test_sweep_equals_a_loop_of_single_solves(trilinear_pair):
    rates = np.array([30.0, 5.0, 26.0, 27.0, 80.0, 12.0, 26.5])  # unsorted on purpose
    result = cd.sweep(trilinear_pair, rates, "extend", chunk=3)  # three chunks, one padded
    mask = jnp.array([True, True])
    solver = cd.Solver()
    one = jax.jit(lambda v: first_crossing(trilinear_pair, jnp.zeros(2), v, mask, +1, solver))  # a solve alone
    for k, v in enumerate(rates):
        single = one(jnp.asarray(v))
        assert result.element[k] == int(single.winner) + 1
        # Under vmap the event's Newton iterations stop for the batch, not per member:
        # crossing times agree to the event tolerance scale, classification exactly.
        np.testing.assert_allclose(result.time[k], float(single.time), rtol=0, atol=1e-10)
    v_c = cd.critical_rates(trilinear_pair).critical_rates[0]
    np.testing.assert_array_equal(result.element, np.where(rates < v_c, 1, 2))
    assert result.next_state == ["01" if v > v_c else "10" for v in rates]
    assert result.ok.all() and set(result.result) == {"event_occurred"}


def test_contraction_sweep_from_an_explicit_start(trilinear_pair):
    start = [8.1, 8.1]
    result = cd.sweep(trilinear_pair, [-5.0, -100.0], "contract", initial=start)
    assert result.initial_state == "11"
    np.testing.assert_array_equal(result.rates, [-5.0, -100.0])
    np.testing.assert_array_equal(result.element, [1, 2])


def test_failed_members_are_masked_not_classified(trilinear_pair):
    # A named explicit solver is held to its budget: the slow rate needs more than
    # 400 Tsit5 steps (the default "auto" would re-solve it implicitly).
    solver = cd.Solver(name="tsit5", max_steps=400)
    result = cd.sweep(trilinear_pair, [0.01, 50.0], "extend", solver=solver)
    assert list(result.ok) == [False, True]
    assert result.element[0] == 0 and result.next_state[0] == ""
    assert result.result[0] == "max_steps_reached"
    assert result.element[1] == 2


def test_sweeps_of_any_small_size_either_way_share_one_compiled_batch(quintic_pair):
    """The verification's 41-rate sweeps, a critical-rate search's 48 rates and a
    handful of check rates, extending or contracting, are padded to one batch shape
    (`bucket`, at least 64) with the direction traced: one compilation serves them all."""
    from chaindiff._batch import stage_batch as _sweep_batch

    cd.sweep(quintic_pair, np.linspace(5.0, 60.0, 41), "extend")
    compiled = _sweep_batch.jitted._cached._cache_size
    before = compiled()
    cd.sweep(quintic_pair, np.geomspace(1.0, 1000.0, 48), "extend")
    cd.sweep(quintic_pair, [20.0, 30.0, 40.0], "contract")
    cd.sweep(quintic_pair, np.linspace(5.0, 60.0, 41), "contract")
    assert compiled() == before


def test_default_chunks_grow_with_a_narrow_band_of_rates_and_split_over_workers():
    """`default_chunk`: batches as large as keep each batch's fastest rate within
    `SPREAD` of its slowest, up to `MAX_CHUNK` (a narrow band: the baseline sweep's
    20-32 mm/s in batches of 512, whose widest spans 1.31; 1024 would span 1.6); a wide
    log-spaced band keeps the twentieth of the sweep; no batch bigger than a worker's
    share. The rule itself, checked on the spans it promises."""
    from chaindiff._sweep import MAX_CHUNK, SPREAD

    narrow = np.linspace(20.0, 32.0, 1000)
    size = cd.default_chunk(16, narrow.size, narrow)
    assert size == 512
    for start in range(0, narrow.size, size):
        part = narrow[start : start + size]
        assert part[-1] <= SPREAD * part[0]
    assert narrow[-1] > SPREAD * narrow[0]  # twice the size (one batch of all 1000) would not do
    assert cd.default_chunk(16, 10**5, np.linspace(100.0, 101.0, 10**5)) == MAX_CHUNK
    assert cd.default_chunk(16, 1000, np.linspace(100.0, 101.0, 1000), workers=2) == 500
    wide = np.geomspace(1.0, 1e4, 20000)
    assert cd.default_chunk(4, wide.size, wide) == 512  # a twentieth, capped at 512: 1024 would span 1.6


def test_a_stage_that_reaches_its_horizon_is_a_failure_that_says_so(trilinear_pair):
    # No candidate: nothing can cross, so the solve runs to the stage horizon. diffrax
    # calls that "successful"; for a stage it is the failure `no_crossing`.
    solver = cd.Solver()
    crossing = first_crossing(trilinear_pair, jnp.zeros(2), jnp.asarray(20.0), jnp.array([False, False]), +1, solver)
    assert not bool(crossing.ok) and int(crossing.winner) == -1
    assert bool(crossing.result == cd.RESULTS.no_crossing)
    assert _results.name(crossing.result) == "no_crossing"
    reason = failure_reason(trilinear_pair, int(_results.codes(crossing.result)), np.zeros(2), 20.0, 1.0, 20.0)
    assert "the chain never snaps" in reason and "20 mm/s" in reason


def test_every_result_code_has_its_name_and_message():
    """chaindiff names the results itself (equinox lists them only privately): a result
    diffrax adds in a new release must be named here, not reported as a bare code."""
    names = [_results.name(k) for k in range(len(cd.RESULTS))]
    assert len(set(names)) == len(names) and not any(n.startswith("result_") for n in names)
    for n in names:
        item = getattr(cd.RESULTS, n)  # the name is the enumeration's own
        assert _results.name(item) == n
        if hasattr(dfx.RESULTS, n):  # diffrax's results keep diffrax's codes
            assert bool(item == cd.RESULTS.promote(getattr(dfx.RESULTS, n)))
        else:
            assert n in ("law_range_left", "no_crossing", "stroke_ended")  # chaindiff's own
    # messages: diffrax's own where chaindiff gives no advice, chaindiff's for its own results
    assert _results.message(cd.RESULTS.event_occurred) == dfx.RESULTS[dfx.RESULTS.event_occurred]
    assert _results.message(cd.RESULTS.law_range_left) == cd.RESULTS[cd.RESULTS.law_range_left]
    assert "raise solver.max_steps" in _results.message(cd.RESULTS.max_steps_reached)  # chaindiff's advice


def test_directions_are_read_from_words_or_signs_and_nothing_else():
    assert cd.Direction.of("extend") is cd.Direction.EXTEND and cd.Direction.of(-1) is cd.Direction.CONTRACT
    assert str(cd.Direction.CONTRACT) == "contract" and 2.0 * cd.Direction.CONTRACT == -2.0
    for bad in ("up", 0, 2):
        with pytest.raises(ValueError, match="direction must be 'extend' or 'contract'"):
            cd.Direction.of(bad)
