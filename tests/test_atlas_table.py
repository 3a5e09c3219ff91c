"""The atlas's table on disk (`_atlas_table`): written as the cycles are found, read
back to resume an interrupted atlas, and the same file whether or not it was."""

import gzip
import json
from pathlib import Path

import pytest
from conftest import run_processes

import chaindiff as cd

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@pytest.fixture(scope="module")
def three():
    return cd.load_scene(CONFIGS / "three_element.yaml").chain


@pytest.fixture(scope="module")
def finished(three, tmp_path_factory):
    """An atlas run through to its end with a table, and the table's bytes."""
    path = tmp_path_factory.mktemp("atlas") / "cycles.csv.gz"
    result = cd.atlas(three, table=path)
    return result, path.read_bytes()


def counting(monkeypatch, fail_at=None):
    """Count the atlas's tasks (one an extension order); raise KeyboardInterrupt, as
    Ctrl-C would, at task `fail_at`. The tasks run one after the other here, so that
    the ones before it are finished and written."""
    import chaindiff._atlas as atlas_module
    import chaindiff._workers as workers_module

    monkeypatch.setattr(workers_module, "in_process_threads", lambda: 1)
    original, calls = atlas_module._contract_cycles, []

    def task(*args):
        calls.append(args[-1][0])
        if len(calls) == fail_at:
            raise KeyboardInterrupt
        return original(*args)

    monkeypatch.setattr(atlas_module, "_contract_cycles", task)
    return calls


def test_an_interrupted_atlas_resumes_to_the_same_table(three, finished, tmp_path, monkeypatch):
    result, table = finished
    path = tmp_path / "cycles.csv.gz"
    calls = counting(monkeypatch, fail_at=3)
    with pytest.raises(KeyboardInterrupt):
        cd.atlas(three, table=path)
    lines = gzip.decompress(path.read_bytes()).decode().splitlines()
    assert len(lines) == 2 + 2 * 6  # its first line, the header, two extension orders
    # and a member cut short, as by an interruption while it was written
    path.write_bytes(path.read_bytes() + gzip.compress(b"2 1 3,1 2 3,1,,1,1.0,5.24\n" * 40)[:37])
    monkeypatch.undo()
    calls = counting(monkeypatch)
    resumed = cd.atlas(three, table=path)
    assert len(calls) == 6 - 2  # only the orders missing
    assert path.read_bytes() == table  # byte for byte
    assert json.dumps(resumed.to_dict()) == json.dumps(result.to_dict())


def test_a_resumed_atlas_computes_only_the_orders_missing(three, finished, tmp_path, monkeypatch):
    # A finished table read back whole: no task runs, and the cycles, their stages and
    # every rate and time are the same floats (written to every digit).
    result, table = finished
    path = tmp_path / "cycles.csv.gz"
    path.write_bytes(table)
    calls = counting(monkeypatch)
    again = cd.atlas(three, table=path)
    assert calls == []
    assert json.dumps(again.to_dict()) == json.dumps(result.to_dict())
    assert [c.plan.stages for c in again.achievable] == [c.plan.stages for c in result.achievable]
    # a table made for another atlas (another motor range) is started anew
    narrow = cd.atlas(three, motor=(1.0, 8.0), table=path)
    assert calls  # computed, not read back
    assert json.dumps(narrow.to_dict()) == json.dumps(cd.atlas(three, motor=(1.0, 8.0)).to_dict())
    first = gzip.decompress(path.read_bytes()).decode().splitlines()[0]
    assert json.loads(first.removeprefix("# chaindiff atlas table "))["motor"] == [1.0, 8.0]


DISTRIBUTED = """
import json, sys
import jax
jax.config.update("jax_enable_x64", True)
import chaindiff as cd
from chaindiff._atlas import distributed_atlas
cd.initialize_distributed(sys.argv[1], 2, int(sys.argv[2]))
chain = cd.load_scene(sys.argv[3]).chain
result = distributed_atlas(chain, table=sys.argv[4])
print(json.dumps(None if result is None else result.to_dict()))
"""


@pytest.mark.slow  # 47 s on 2 cores: two processes compile the atlas
def test_two_processes_share_the_extension_orders_and_merge_the_same_table(three, finished, tmp_path):
    # `jax.distributed` with two processes on this machine: each takes every other
    # extension order into its own part of the table; process 0 merges the parts into
    # the table one process writes, byte for byte, and returns the same atlas.
    result, table = finished
    path = tmp_path / "cycles.csv.gz"
    outs = run_processes(DISTRIBUTED, [CONFIGS / "three_element.yaml", path])
    docs = [json.loads(out.strip().splitlines()[-1]) for out in outs]
    assert docs[1] is None and json.dumps(docs[0]) == json.dumps(result.to_dict())
    assert path.read_bytes() == table
    parts = sorted(p.name for p in tmp_path.glob("cycles.part*"))
    assert parts == ["cycles.part0of2.csv.gz", "cycles.part1of2.csv.gz"]
    sizes = [len(gzip.decompress((tmp_path / p).read_bytes()).decode().splitlines()) - 2 for p in parts]
    assert sizes == [18, 18]  # three extension orders of six cycles each
