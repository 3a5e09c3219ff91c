"""Sweeps and atlases in worker processes (one per core, pinned) equal the same work
done in process."""

import json
from pathlib import Path

import numpy as np
import pytest

import chaindiff as cd

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@pytest.fixture(scope="module")
def workers():
    with cd.Workers(2) as pool:
        yield pool


@pytest.mark.slow  # 9 s on 2 cores: worker processes started and compiled (scale-out)
def test_worker_sweep_equals_the_in_process_sweep(quintic_pair, workers, monkeypatch):
    # Both directions, 41 rates in chunks of 8 (six chunks, the last one padded), two
    # workers: every chunk is a task, so both workers and the padding are exercised.
    # The pool's first run takes its first task alone where the compilation cache is
    # on (the other workers then load what it compiled): as if it were on here.
    import chaindiff._workers as w

    monkeypatch.setattr(w, "_cache_on", lambda: True)
    assert workers._first
    rates = np.geomspace(5.0, 100.0, 41)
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
    assert not workers._first  # the first run took its first task alone, later ones do not


@pytest.mark.slow  # 40 s on 2 cores: each worker compiles the atlas's stages
def test_worker_atlas_equals_the_in_process_atlas(workers):
    # Six extension orders, so six tasks over the two workers.
    three = cd.load_scene(CONFIGS / "three_element.yaml").chain
    here = cd.atlas(three).to_dict()
    there = cd.atlas(three, workers=workers).to_dict()
    assert there["cycles_achievable"] == here["cycles_achievable"] == 36
    assert json.dumps(there) == json.dumps(here)  # every interval, rate and reason


def _scaled_unless_two(scale, item):
    if item == 2:
        raise cd.ChainDiffError(f"item {item} refused")
    return scale * item


def _unpicklable(scale, item):
    return lambda: scale * item


@pytest.mark.slow  # shares the pool of the two tests above (its start and compilations)
def test_a_task_that_fails_is_raised_here_and_the_pool_goes_on(workers):
    # A task's exception comes back through its worker's pipe and is raised in the
    # parent; the tasks still handed out finish, so the next run gets its own results.
    assert dict(workers.run(_scaled_unless_two, (3,), [0, 1, 3, 4])) == {0: 0, 1: 3, 2: 9, 3: 12}
    with pytest.raises(cd.ChainDiffError, match="item 2 refused"):
        dict(workers.run(_scaled_unless_two, (3,), [0, 1, 2, 4, 5]))
    assert dict(workers.run(_scaled_unless_two, (5,), [1, 3])) == {0: 5, 1: 15}
    with pytest.raises(cd.ChainDiffError, match="could not be sent back"):
        dict(workers.run(_unpicklable, (1,), [1]))
    # a caller that stops after the first result leaves no stale result behind
    first = workers.run(_scaled_unless_two, (2,), [1, 3, 4, 5])
    k, value = next(first)
    assert value == 2 * [1, 3, 4, 5][k]
    first.close()
    assert dict(workers.run(_scaled_unless_two, (7,), [1, 3])) == {0: 7, 1: 21}


def test_in_process_batches_side_by_side_equal_one_after_the_other(quintic_pair, monkeypatch):
    # In process, a sweep's batches run on a thread per core (`run_tasks`): the same
    # results as one by one in one thread, to the last bit (the same compiled solve of
    # the same batches), whatever order the threads finish in.
    import chaindiff._workers as w

    assert w.in_process_threads() == len(w.available_cores())
    rates = np.geomspace(5.0, 100.0, 41)
    side_by_side = cd.sweep(quintic_pair, rates, "contract", chunk=8, progress=False)
    monkeypatch.setattr(w, "in_process_threads", lambda: 1)
    in_turn = cd.sweep(quintic_pair, rates, "contract", chunk=8, progress=False)
    assert json.dumps(side_by_side.to_dict()) == json.dumps(in_turn.to_dict())


def test_batches_with_a_first_batch_of_its_own_keep_the_members_order():
    # `in_batches(..., first=k)`: the first k members (the slowest, where the alone
    # check sorts them by speed) run as a batch of shape k, the rest in batches of
    # `size`; each batch is padded, and the outputs come back in the members' order.
    from chaindiff._batch import in_batches

    shapes = []

    def fn(scale, part):
        shapes.append(part[0].shape[0])
        return {"twice": scale * part[0], "sum": part[0] + part[1]}

    x, y = np.arange(21.0), np.arange(21.0) ** 2
    out = in_batches(fn, (2.0,), (x, y), 8, first=4)
    assert sorted(shapes) == [4, 8, 8, 8]  # 4, then 17 in three batches of 8 (one padded)
    np.testing.assert_array_equal(out["twice"], 2.0 * x)
    np.testing.assert_array_equal(out["sum"], x + y)
    shapes.clear()
    in_batches(fn, (2.0,), (x[:3], y[:3]), 8, first=4)  # no more members than `first`
    assert shapes == [8]


def test_tasks_that_hand_out_tasks_do_not_wait_on_themselves():
    # A task running on the pool's threads that calls run_tasks again (a sweep inside
    # an atlas task) runs its own tasks in its thread: with every pool thread waiting
    # on tasks queued behind it, it would never finish.
    import threading

    from chaindiff._workers import run_tasks

    def task(scale, x):
        inner = dict(run_tasks(None, lambda s, y: s * y, (scale,), [x, x + 1]))
        return inner[0] + inner[1]

    out = {}
    thread = threading.Thread(target=lambda: out.update(run_tasks(None, task, (2.0,), list(range(6)))), daemon=True)
    thread.start()
    thread.join(timeout=60)
    assert not thread.is_alive(), "nested run_tasks did not finish"
    assert out == {k: 2.0 * (2 * k + 1) for k in range(6)}


def test_a_closed_pool_or_no_workers_is_refused(quintic_pair):
    with pytest.raises(cd.ChainDiffError, match="at least 1"):
        cd.Workers(0)
    pool = cd.Workers(1)
    pool.close()
    with pytest.raises(cd.ChainDiffError, match="closed"):
        cd.sweep(quintic_pair, [10.0, 20.0], workers=pool)


def test_a_script_without_a_main_guard_is_told_what_is_missing(tmp_path):
    # Workers spawn processes that re-import the main script; without the guard each
    # would start a pool of its own at import. The parent must say so, not blame memory.
    import subprocess
    import sys

    script = tmp_path / "unguarded.py"
    script.write_text(
        "import chaindiff as cd\n"
        f"chain = cd.load_scene({str(CONFIGS / 'three_element.yaml')!r}).chain\n"
        "with cd.Workers(1) as workers:\n"
        "    cd.sweep(chain, [10.0, 20.0], workers=workers, progress=False)\n"
    )
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert run.returncode != 0
    last = run.stderr.strip().splitlines()[-1]
    assert last.startswith("chaindiff._errors.ChainDiffError") or "ChainDiffError" in last
    assert "unguarded.py" in last and 'if __name__ == "__main__":' in last
    assert "out of memory" not in run.stderr


def test_a_closed_pool_leaves_nothing_for_an_exit_without_teardown(tmp_path):
    # The command ends with `exit_without_teardown` (os._exit), which runs no
    # finalizers: a pool still referenced then must have released its semaphores at
    # `close`, or multiprocessing's resource tracker warns of leaked ones.
    import subprocess
    import sys

    script = tmp_path / "held.py"
    script.write_text(
        "from chaindiff._workers import Workers, exit_without_teardown\n"
        "if __name__ == '__main__':\n"
        "    with Workers(1) as pool:\n"
        "        pass\n"
        "    exit_without_teardown(0)  # `pool` still referenced here\n"
    )
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "leaked" not in run.stderr, run.stderr
