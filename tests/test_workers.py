"""Sweeps in worker processes (one per core, pinned) equal the in-process sweep."""

import numpy as np
import pytest

import chaindiff as cd


def test_worker_sweep_equals_the_in_process_sweep(quintic_pair):
    # Both directions, 41 rates in chunks of 8 (six chunks, the last one padded), two
    # workers: every chunk is a task, so both workers and the padding are exercised.
    rates = np.geomspace(5.0, 100.0, 41)
    with cd.Workers(2) as workers:
        for direction in ("extend", "contract"):
            here = cd.sweep(quintic_pair, rates, direction, chunk=8, progress=False)
            there = cd.sweep(quintic_pair, rates, direction, chunk=8, progress=False, workers=workers)
            np.testing.assert_array_equal(there.element, here.element)
            assert there.next_state == here.next_state
            assert there.ok.all() and there.result == here.result
            # The same compiled solve on one CPU device: equal up to the vectorisation
            # of a different batch split (last bits).
            np.testing.assert_allclose(there.time, here.time, rtol=1e-12)
            np.testing.assert_array_equal(there.ambiguous, here.ambiguous)
            assert len(set(here.element)) == 2  # the range crosses the critical rate
    with pytest.raises(cd.ChainDiffError, match="closed"):
        cd.sweep(quintic_pair, rates, workers=workers)


def test_workers_need_a_positive_count():
    with pytest.raises(cd.ChainDiffError, match="at least 1"):
        cd.Workers(0)
