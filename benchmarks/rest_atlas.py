"""The rest-handoff atlas (docs/methods.md, "Rest handoffs") of the shipped long chains:
each scene in a fresh process (its compilation included, from the compilation cache
as it stands), the stages from rest of every state and then K drawn cycles planned and
replayed, each timed; and, for comparison, the moving atlas's projection for six
elements from benchmarks/atlas_scale.py (docs/methods.md, "The atlas").

    python benchmarks/rest_atlas.py [--scenes six_element,eight_element,ten_element] [--cycles 20]

Writes benchmarks/out/rest_atlas.{csv,md}.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _tables import write_tables  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

WORKER = """
import json, sys, time
t0 = time.perf_counter()
import jax
jax.config.update("jax_enable_x64", True)
import chaindiff as cd
from chaindiff._rest_atlas import rest_atlas, rest_stages
scene = cd.load_scene(sys.argv[1])
t_import = time.perf_counter() - t0
t = time.perf_counter()
edges = rest_stages(scene.chain, scene.motor, scene.solver)
t_stages = time.perf_counter() - t
t = time.perf_counter()
a = rest_atlas(scene.chain, scene.motor, scene.solver, cycles=int(sys.argv[2]), edges=edges)
t_drawn = time.perf_counter() - t
d = a.to_dict()
plans = [c.plan for c in a.drawn if c.plan is not None]
print(json.dumps({
    "n": a.n, "motor": list(a.motor), "stages": len(edges), "cycles_total": a.cycles_total,
    "cycles_achievable": a.cycles_achievable, "failed": d["stages_failed"], "narrowest": d["narrowest_interval"]["width"],
    "drawn": len(a.drawn), "replayed": len(plans),
    "duration_max": max(p.duration for p in plans), "handoff_max": max(p.handoff_time for p in plans),
    "t_import": t_import, "t_stages": t_stages, "t_drawn": t_drawn, "wall": time.perf_counter() - t0,
}))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", default="six_element,eight_element,ten_element")
    parser.add_argument("--cycles", type=int, default=20)
    args = parser.parse_args()
    rows = []
    for name in args.scenes.split(","):
        scene = ROOT / "configs" / f"{name}.yaml"
        out = subprocess.run(
            [sys.executable, "-c", WORKER, str(scene), str(args.cycles)],
            capture_output=True,
            text=True,
            check=True,
            cwd=ROOT,
        )
        row = {"scene": name, **json.loads(out.stdout.strip().splitlines()[-1])}
        rows.append(row)
        print(row, flush=True)
    write_tables(
        "rest_atlas",
        rows,
        f"The rest-handoff atlas, a fresh process per scene, {args.cycles} drawn cycles "
        "(benchmarks/rest_atlas.py).",
        [
            ("scene", "{scene}"),
            ("N", "{n}"),
            ("stages", "{stages}"),
            ("cycles achievable", "{cycles_achievable:,} of {cycles_total:,}"),
            ("stages failed", "{failed}"),
            ("narrowest (mm/s)", "{narrowest:.3f}"),
            ("drawn, replayed", "{replayed} of {drawn}"),
            ("longest cycle (s)", "{duration_max:.1f}"),
            ("handoffs, longest (s)", "{handoff_max:.1f}"),
            ("stages (s)", "{t_stages:.1f}"),
            ("drawn (s)", "{t_drawn:.1f}"),
            ("process (s)", "{wall:.1f}"),
        ],
    )


if __name__ == "__main__":
    main()
