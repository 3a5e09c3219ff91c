"""Design: the step's gradient against finite differences of its loss, the step
compiles once, interrupt and resume give the same result as an uninterrupted run, bad
design sections are refused, and a short run through the command line writes a scene
every other command accepts."""

import dataclasses
import hashlib
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import yaml
from conftest import three_quintic_cycles

import chaindiff as cd
from chaindiff._cli import main
from chaindiff._design import DesignProblem, DesignState, run, step
from chaindiff._design import _loop as loop
from chaindiff._design._loss import clean_margins
from chaindiff._design._problem import CLEAN_AT
from chaindiff._design._state import ROOT, load

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
POLY = CONFIGS / "paper_two_element_poly.yaml"

DESIGN = {
    "tune": [1, 2],
    "targets": [
        {"direction": "extend", "element": 1, "rates": [5.0, 27.9]},
        {"direction": "extend", "element": 2, "rates": [28.1, 60.0]},
    ],
    "samples": 3,
    "margin": 1.0e-6,
    "constraints": {"extrema_tolerance": 0.05},
    "steps": 6,
    "checkpoint_every": 2,
    # the loop's solves as tight as the scene's, so that finite differences of the
    # loss resolve its gradient (the default loop tolerance, 1e-8, is for speed)
    "rtol": 1.0e-11,
}


def scene_with(design, base=POLY):
    data = yaml.safe_load(base.read_text())
    data["design"] = design
    return cd.parse_scene(data, source="design_test")


def problem_of(design, base=POLY):
    scene = scene_with(design, base)
    return DesignProblem(scene.chain, scene.design, scene.solver)


@pytest.fixture(scope="module")
def problem():
    return problem_of(DESIGN)


@pytest.fixture(scope="module")
def bernstein_problem():
    """Degree-7 laws moved in the Bernstein basis by L-BFGS (demo 1's settings)."""
    return problem_of({**DESIGN, "degree": 7, "basis": "bernstein", "optimizer": "lbfgs", "learning_rate": 0.3})


def warm_state(problem, u):
    """The state at parameters u with every critical rate found (a step from u = 0
    searches; its roots then start the warm Newton iterations at u)."""
    state = DesignState.init(problem)
    _, report = step(problem, state)
    roots = jnp.where(report.found, report.roots, jnp.nan)
    status = jnp.where(report.found, ROOT, state.status)
    return dataclasses.replace(state, u=jnp.asarray(u), roots=roots, status=status)


def assert_directional_derivatives(problem, state, seed, rtol=1e-4):
    """The step's gradient at `state` against central differences of its loss along two
    random directions (the statuses held: every root found again by warm Newton). The
    loss is a sum of squared hinges of margins and critical rates from tight solves
    (rtol 1e-11): 1e-4 relative. Returns the report at `state`."""
    _, report = step(problem, state)
    grad = np.asarray(report.grad)
    assert np.all(np.isfinite(grad)) and np.linalg.norm(grad) > 0
    rng = np.random.default_rng(seed)
    h = 1e-5
    for _ in range(2):
        d = rng.normal(size=grad.shape)

        def loss(x, d=d):
            return float(step(problem, dataclasses.replace(state, u=state.u + x * jnp.asarray(d)))[1].loss)

        np.testing.assert_allclose(float(np.vdot(grad, d)), (loss(h) - loss(-h)) / (2 * h), rtol=rtol)
    return report


def test_loss_gradient_matches_finite_differences(problem):
    state = warm_state(problem, np.random.default_rng(0).normal(0, 0.01, problem.shape))
    report = assert_directional_derivatives(problem, state, seed=1)
    assert bool(report.found.all())  # the critical rate between elements 1 and 2 is placed
    terms = {k: float(v) for k, v in report.terms.items()}
    assert terms["targets"] > 0 and terms["critical_ext_1_2"] > 0  # both terms are live


def test_bernstein_loss_gradient_matches_finite_differences(bernstein_problem):
    state = warm_state(bernstein_problem, np.random.default_rng(1).normal(0, 0.01, bernstein_problem.shape))
    assert_directional_derivatives(bernstein_problem, state, seed=4)


def test_a_step_compiles_once():
    """A second step, from new parameters, and a step of a second problem of the same
    scene, run the same compiled programs: the step's own program is traced at most
    once (not at all where this process loaded it from the program cache), and the
    programs it shares with `critical_rates` and the sweeps (its Newton iterations and
    its searches' grid) compile nothing new for it, nor for `critical_rates` of the
    designed chain afterwards."""
    from chaindiff._batch import stage_batch as _sweep_batch
    from chaindiff._brackets import _roots_batch

    problem = problem_of(DESIGN)  # the module's problem, rebuilt: the same program
    state = DesignState.init(problem)
    new, _ = step(problem, state)  # searches every pair (nothing found yet): both shared programs
    traced = loop.TRACES["step"]
    shared = [f.jitted._cached._cache_size() for f in (_roots_batch, _sweep_batch)]
    step(problem, new)
    step(problem_of(DESIGN), dataclasses.replace(state, u=state.u + 0.01))
    cd.critical_rates(loop.chain_at(problem, new.u), "extend", rates=(5.0, 60.0), solver=problem.solver)
    assert loop.TRACES["step"] == traced
    assert [f.jitted._cached._cache_size() for f in (_roots_batch, _sweep_batch)] == shared


def interrupt_and_resume(problem, tmp_path):
    """An uninterrupted 6-step run, and one interrupted after step 3 (its callback asks
    to stop, as Ctrl-C does) then resumed from its checkpoint."""
    full, _, _ = run(problem, steps=6, checkpoint=tmp_path / "full.json")

    def stop_at_3(state, report):
        return state.steps_taken == 3

    with pytest.raises(KeyboardInterrupt):
        run(problem, steps=6, callback=stop_at_3, checkpoint=tmp_path / "part.json")
    saved = json.loads((tmp_path / "part.json").read_text())
    assert saved["step"] == 3  # saved at the start of the interrupted step
    resumed, _, _ = run(problem, load(tmp_path / "part.json", problem), steps=6, checkpoint=tmp_path / "part.json")
    return full, resumed


def test_interrupt_and_resume_reproduce_the_uninterrupted_run(problem, tmp_path):
    full, resumed = interrupt_and_resume(problem, tmp_path)
    np.testing.assert_array_equal(np.asarray(resumed.u), np.asarray(full.u))
    assert [h["loss"] for h in resumed.history] == [h["loss"] for h in full.history]
    assert resumed.steps_taken == full.steps_taken == 6


def test_lbfgs_in_the_bernstein_basis_resumes_exactly(bernstein_problem, tmp_path):
    """The L-BFGS state (its memory of past steps) is checkpointed too."""
    full, resumed = interrupt_and_resume(bernstein_problem, tmp_path)
    np.testing.assert_array_equal(np.asarray(resumed.u), np.asarray(full.u))
    assert [h["loss"] for h in resumed.history] == [h["loss"] for h in full.history]


def test_resume_refuses_a_checkpoint_of_another_design(problem, tmp_path):
    run(problem, steps=2, checkpoint=tmp_path / "a.json")
    with pytest.raises(cd.ChainDiffError, match="another scene"):
        load(tmp_path / "a.json", problem_of({**DESIGN, "margin": 2.0e-6}))
    # a larger step limit (`--steps`) is the same design, continued
    assert load(tmp_path / "a.json", problem_of({**DESIGN, "steps": 9})).steps_taken == 2


@pytest.mark.parametrize(
    "change,path,fragment",
    [
        ({"tune": [3]}, "design.tune", "does not exist"),
        ({"tune": "all"}, "design.tune", "list of element numbers"),
        ({"targets": [{"direction": "up", "element": 1, "rates": [1, 2]}]}, "design.targets[0].direction", "extend"),
        ({"targets": [{"direction": "extend", "element": 1, "rates": [5, 1]}]}, "design.targets[0].rates", "lo < hi"),
        ({"targets": [{"direction": "extend", "element": 1}]}, "design.targets[0].rates", "missing"),
        ({"targets": [], "cycles": None}, "design", "needs targets"),
        ({"steps": 0}, "design.steps", "positive integer"),
        ({"optimizer": "newton"}, "design.optimizer", "adam"),
        ({"constraints": {"intermediates": "maybe"}}, "design.constraints.intermediates", "stable"),
        ({"constraints": {"reach": -1.0}}, "design.constraints.reach", "positive"),
        ({"learning": 0.1}, "design.learning", "unknown key"),
        ({"basis": "chebyshev"}, "design.basis", "monomial"),
        ({"degree": 2}, "design.degree", "integer from 3"),
        ({"rtol": 0.0}, "design.rtol", "positive"),
        ({"handoffs": {"rounds": 1}}, "design.handoffs", "cycles: all"),
        ({"cycles": "all", "min_interval": 2.0, "handoffs": {"rounds": 0}}, "design.handoffs.rounds", "positive"),
        ({"cycles": "all", "min_interval": 2.0, "handoffs": {"every": 3}}, "design.handoffs.every", "unknown key"),
    ],
)
def test_bad_design_sections_name_the_key_path(change, path, fragment):
    with pytest.raises(cd.SceneError) as info:
        scene_with({**DESIGN, **change})
    assert info.value.path == path and fragment in info.value.message


def test_a_degree_below_the_laws_is_refused():
    with pytest.raises(cd.DesignError, match="below the laws' degree 5"):
        problem_of({**DESIGN, "degree": 4})


def test_bernstein_basis_moves_each_law_by_its_bernstein_polynomials():
    """`degree: 7, basis: bernstein`: u = 0 is the starting quintic exactly, and a unit
    of u_k adds f_max C(7, k) (x/X)^k (1 - x/X)^(7-k) to the law, X = 1.4 eps_min,
    evaluated here from the formula (not from the monomial matrix the design uses)."""
    from math import comb

    scene = scene_with({**DESIGN, "degree": 7, "basis": "bernstein"})
    problem = DesignProblem(scene.chain, scene.design, scene.solver)
    assert problem.shape == (2, 7)
    x = np.linspace(0.0, 8.4, 50)
    for element in range(2):
        law0 = scene.chain.law(element)
        np.testing.assert_allclose(
            np.asarray(problem.chain_of(jnp.zeros((2, 7))).law(element).force(x)), np.asarray(law0.force(x)), atol=1e-15
        )
        ext = law0.extrema()
        span = 1.4 * float(ext.eps_min)
        for k in (1, 4, 7):
            u = jnp.zeros((2, 7)).at[element, k - 1].set(1.0)
            moved = np.asarray(problem.chain_of(u).law(element).force(x)) - np.asarray(law0.force(x))
            t = x / span
            expected = float(ext.f_max) * comb(7, k) * t**k * (1 - t) ** (7 - k)
            # the monomial form of a degree-7 Bernstein polynomial cancels terms up to
            # ~C(7,3)^2 ~ 1e3 times larger: 1e-12 absolute (N) is rounding
            np.testing.assert_allclose(moved, expected, atol=1e-12)


def test_the_bistability_check_covers_compression_and_the_whole_cycle():
    """The laws are checked from -2 eps_max (compression) up to the whole chain's length
    at the end of the default cycle: a law that turns over in compression, as the
    degree-7 design of demo 1 once did (F(-1 mm) > F(0)), costs the `bistable` term; the
    starting laws (stiff everywhere outside the spinodal branch) cost nothing."""
    import equinox as eqx

    from chaindiff._design._loss import constraint_terms

    problem = problem_of({**DESIGN, "degree": 7})
    ext = problem.chain0.extrema()
    rest = np.asarray(problem.chain0.rest_phase1())
    # 1.5 times the open length, and the other element's compression margin
    other = 2.0 * np.asarray(ext.eps_max)[::-1]
    np.testing.assert_allclose(np.asarray(problem.reach), 1.5 * rest.sum() + other, rtol=1e-12)
    u = jnp.zeros(problem.shape)
    assert float(constraint_terms(problem, problem.chain0, u)["bistable"]) == 0.0
    # the earlier design's laws (tests/test_hard_cases.py), element 2 turning over at -0.3 mm
    from test_hard_cases import TURNING_IN_COMPRESSION

    turned = eqx.tree_at(lambda c: c.laws[0].coeffs, problem.chain0, jnp.asarray(TURNING_IN_COMPRESSION))
    assert float(turned.law(1).stiffness(-1.0)) < 0 < float(turned.law(1).stiffness(0.0))
    assert float(constraint_terms(problem, turned, u)["bistable"]) > 1.0


def test_tuning_a_trilinear_element_is_refused():
    data = yaml.safe_load((CONFIGS / "paper_two_element.yaml").read_text())
    data["design"] = DESIGN
    with pytest.raises(cd.SceneError, match="not polynomial"):
        cd.parse_scene(data)


def test_design_command_writes_a_scene_other_commands_accept(capsys, tmp_path):
    scene = tmp_path / "d.yaml"
    data = yaml.safe_load(POLY.read_text())
    data["design"] = {**DESIGN, "steps": 2, "rtol": 1.0e-8}
    scene.write_text(yaml.safe_dump(data))
    out = tmp_path / "out" / "designed.yaml"
    code = main(["design", str(scene), "--out", str(out), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert code == (0 if doc["verified"] else 1)  # 1: not all targets met in 2 steps, said so
    assert doc["steps"] <= 2 and len(doc["targets"]) == 2
    assert {"met", "margin", "fraction_won"} <= set(doc["targets"][0])
    assert doc["verified"] == (all(t["met"] for t in doc["targets"]) and doc["after"]["safety"]["met"])
    assert {"cycles", "critical", "elongation_range"} <= set(doc["after"]["safety"])
    for key in ("scene", "laws", "loss", "report", "checkpoint"):
        assert Path(doc["files"][key]).exists()
    designed = cd.load_scene(out)
    assert designed.design is None and designed.chain.n == 2
    # the designed scene and the report record the version and the input scene's digest
    digest = hashlib.sha256(scene.read_bytes()).hexdigest()
    assert f"# chaindiff {cd.__version__}, from {scene} (sha256 {digest})" in out.read_text().splitlines()[:3]
    assert json.loads(Path(doc["files"]["report"]).read_text())["provenance"]["scene_sha256"] == digest
    assert main(["critical", str(out), "--json", "--no-figure", "--no-alone"]) == 0
    crit = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(crit["critical_rates"], doc["after"]["stages"][0]["critical_rates"], rtol=1e-8)


def test_a_verification_that_fails_still_writes_the_designed_scene_and_says_why(capsys, tmp_path, monkeypatch):
    """A critical-rate search of the verification that raises (demo 6 met "the
    critical-rate iteration ... did not converge" after 300 steps) fails that check,
    with its reason, and the run still writes the designed scene and its report: exit 1,
    nothing lost."""
    from chaindiff._design import _verify

    def fails(*args, **kwargs):
        raise cd.ChainDiffError("solver error: the critical-rate iteration between 1 and 2 mm/s did not converge")

    monkeypatch.setattr(_verify, "critical_rates", fails)
    scene = tmp_path / "d.yaml"
    data = yaml.safe_load(POLY.read_text())
    data["design"] = {**DESIGN, "steps": 1, "rtol": 1.0e-8}
    scene.write_text(yaml.safe_dump(data))
    out = tmp_path / "designed.yaml"
    code = main(["design", str(scene), "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 1 and "FAILED: solver error: the critical-rate iteration" in text
    assert cd.load_scene(out).chain.n == 2
    report = json.loads(out.with_suffix(".report.json").read_text())
    assert not report["verified"] and "did not converge" in report["after"]["stages"][0]["error"]
    assert report["after"]["stages"][0]["initial_state"] == "00"
    assert not report["after"]["safety"]["critical"]["extend"]["ok"]


@pytest.fixture(scope="module")
def cycle_problem():
    """`cycles: all` on three quintics (the extrema of three_element.yaml)."""
    scene = three_quintic_cycles(rtol=1.0e-11)
    return DesignProblem(scene.chain, scene.design, scene.solver)


@pytest.mark.slow  # 39-75 s on 2 cores, the quick tier's longest: compiles the whole-cycle step (no other quick test shares it)
def test_whole_cycle_loss_gradient_matches_finite_differences(cycle_problem):
    """The loss through every rest-start stage's critical rates (implicit-function
    gradients) and the anchors of pairs without a root in range, against central
    differences along two random directions."""
    problem = cycle_problem
    assert len(problem.stages) == 8
    state = warm_state(problem, np.random.default_rng(2).normal(0, 0.01, problem.shape))
    report = assert_directional_derivatives(problem, state, seed=3)
    terms = {k: float(v) for k, v in report.terms.items()}
    assert terms["cycles"] > 0 or terms["cycle_anchors"] > 0


@pytest.mark.slow  # 18 s on 2 cores: compiles the cascade margins and their tangents
def test_cascade_margins_gradient_matches_finite_differences(cycle_problem):
    """The cascade margins (a whole-cycle winner must snap alone: when it has entered
    its new phase, the smallest distance of every other element to the edge of its own
    phase) against central differences, at fixed sample speeds inside each winner's
    interval of the rest-start stages (from their critical rates at u = 0): a random
    combination of the used samples' margins, so that every one is tested (the loss
    term is a hinge of them). Solves at rtol 1e-11, differences at h = 1e-6 (at 1e-5
    their truncation error was 1e-4 relative on the second direction: -1.265464 at
    h = 1e-5, -1.2654268 at 1e-6, forward mode -1.2654282). Forward mode, which the
    step uses (`margins_and_tangents`), to 1e-5 relative. (Reverse mode, which no step
    uses, was 8e-5 off until every step was a checkpoint: docs/development.md, "Reverse
    mode took other steps".)"""
    import diffrax as dfx

    from chaindiff._design._loss import cascade_speeds

    problem = cycle_problem
    _, report = step(problem, DesignState.init(problem))
    speeds, use = (np.asarray(x) for x in cascade_speeds(problem, report.roots, report.found))
    assert use.sum() >= 3 * len(CLEAN_AT)
    rng = np.random.default_rng(5)
    weights = jnp.asarray(np.where(use, rng.normal(size=use.size), 0.0))

    def combined(u, adjoint=None):
        return jnp.vdot(weights, clean_margins(problem, problem.chain_of(u), jnp.asarray(speeds), adjoint))

    f = jax.jit(combined)
    fwd = jax.jit(lambda u, d: jax.jvp(lambda u: combined(u, dfx.ForwardMode()), (u,), (d,))[1])
    u0 = jnp.zeros(problem.shape)
    for _ in range(2):
        d = jnp.asarray(rng.normal(size=u0.shape))
        h = 1e-6
        fd = (float(f(u0 + h * d)) - float(f(u0 - h * d))) / (2 * h)
        assert abs(fd) > 1e-3  # the margins move with the laws
        np.testing.assert_allclose(float(fwd(u0, d)), fd, rtol=1e-5)  # forward mode, as the step uses it


@pytest.mark.slow  # 30 s on 2 cores: compiles the cascade margins in batches of 4 and of all samples
def test_cascade_tangents_are_taken_only_where_the_loss_has_a_gradient(cycle_problem, monkeypatch):
    """The step differentiates only the live cascade samples (`_loop._cascade_margins`),
    in batches. Its derivatives equal those of one forward-mode solve of all samples
    (to rounding, 1e-12 of their scale) on the live rows and are zero elsewhere. Run
    with a chosen live set (every third used sample) and batches of 4, so that several
    batches and a padded one run. (Margins to 1e-12; derivatives to 1e-7 of their
    scale: an event's root find runs in lock step over a batch, so a member takes
    Newton iterations past its own convergence, depending on its batch-mates; measured
    9e-9.) And the loss's gradient in the cascade margins is
    zero exactly off `live_cascades`, so nothing the loss sees is left out."""
    from chaindiff._design._loss import (
        CLEAN_CAP,
        CLEAN_MARGIN,
        Observed,
        cascade_speeds,
        live_cascades,
        loss_terms,
        margins_and_tangents,
    )

    problem = cycle_problem
    _, report = step(problem, DesignState.init(problem))
    speeds, use = cascade_speeds(problem, report.roots, report.found)
    chosen = np.asarray(use) & (np.arange(use.size) % 3 == 0)
    assert chosen.sum() > 8
    monkeypatch.setattr(loop, "live_cascades", lambda clean, use: jnp.asarray(chosen))
    monkeypatch.setattr(loop, "CASCADE_BATCH", 4)
    u = jnp.asarray(np.random.default_rng(3).normal(scale=0.02, size=problem.shape))
    clean, du = jax.jit(lambda u: loop._cascade_margins(problem, u, speeds, use))(u)
    fn = lambda c, v, adj: clean_margins(problem, c, v, adj)  # noqa: E731
    full, full_du, _ = margins_and_tangents(problem, u, fn, speeds)
    np.testing.assert_allclose(clean, full, rtol=0, atol=1e-12)
    scale = float(np.max(np.abs(full_du[chosen])))
    np.testing.assert_allclose(du[chosen], full_du[chosen], rtol=0, atol=1e-7 * scale)
    assert not np.any(du[~chosen])

    # the loss's gradient in the margins, over the whole range of a margin
    n = use.size
    values = jnp.linspace(CLEAN_MARGIN - 2 * CLEAN_CAP, 2 * CLEAN_MARGIN, n)
    obs = Observed(
        jnp.zeros(len(problem.samples)), report.roots, report.found, jnp.zeros(2 * len(problem.pairs)),
        jnp.zeros(2 * len(problem.pairs), bool), jnp.zeros(2 * len(problem.pairs)), values, use,
    )  # fmt: skip
    g = jax.grad(lambda c: loss_terms(problem, jnp.zeros(problem.shape), obs._replace(clean=c))["cycle_cascades"])(
        values
    )
    live = np.asarray(live_cascades(values, use))
    assert live.any() and not live.all()
    assert np.all(np.asarray(g)[~live] == 0) and np.all(np.asarray(g)[live & (values > CLEAN_MARGIN - CLEAN_CAP)] != 0)


@pytest.mark.slow  # 25 s on 2 cores: compiles the margins in batches of one row and of all rows
def test_target_tangents_are_taken_only_for_roots_and_short_samples(problem, monkeypatch):
    """The step differentiates the target samples only where their margin is short of
    the one asked (the loss's hinge) and every pair at its root (`_loop._member_margins`),
    in batches of the pairs and `LIVE_SAMPLES` samples. With batches of one row (no
    samples beside the one pair), so that the live sample and the root run in batches
    of their own (a padded batch is in the cascade test): the margins equal one plain solve of
    all rows, and the derivatives one forward-mode solve of all rows on the live rows
    (to 1e-7 of their scale: an event's root find runs in lock step over a batch, as in
    the cascade test above), and are zero elsewhere; the loss's gradient in a sample's
    margin is zero exactly where that margin is not short."""
    from chaindiff._design._loss import Observed, loss_terms, margins_and_tangents, member_margins
    from chaindiff._design._problem import concat

    monkeypatch.setattr(loop, "LIVE_SAMPLES", 0)
    u = jnp.asarray(np.random.default_rng(0).normal(0, 0.01, problem.shape))
    state = warm_state(problem, u)
    members = concat(problem.samples, problem.pairs.members)
    s = len(problem.samples)
    at = jnp.concatenate([problem.sample_speeds, state.roots])
    chain = problem.chain_of(u)
    found = jnp.isfinite(state.roots)
    assert bool(found.all())
    m, du, dv = jax.jit(lambda u: loop._member_margins(problem, u, chain, members, at, s, found))(u)
    fn = lambda c, v, adj: member_margins(problem, c, members, v, adj)  # noqa: E731
    full, full_du, full_dv = jax.jit(lambda u: margins_and_tangents(problem, u, fn, at, speed_tangent=True))(u)
    np.testing.assert_allclose(m, full, rtol=0, atol=1e-12)
    live = np.concatenate([np.asarray(full[:s]) < problem.spec.margin, np.ones(len(problem.pairs), bool)])
    assert 1 <= live[:s].sum() < s  # a sample batch beside the root, and rows that are not live
    scale = float(np.max(np.abs(full_du[live])))
    np.testing.assert_allclose(du[live], full_du[live], rtol=0, atol=1e-7 * scale)
    np.testing.assert_allclose(dv[live], full_dv[live], rtol=1e-7)
    assert not np.any(du[~live]) and not np.any(dv[~live])

    obs = Observed(m[:s], state.roots, jnp.isfinite(state.roots), *(jnp.zeros(0),) * 3, *(jnp.zeros(0),) * 2)
    g = jax.grad(lambda x: loss_terms(problem, u, obs._replace(margins=x))["targets"])(m[:s])
    assert np.all(np.asarray(g)[~live[:s]] == 0) and np.all(np.asarray(g)[live[:s]] != 0)


def test_an_error_inside_compiled_code_is_reported_by_its_message(monkeypatch):
    """A NaN met inside a solve (equinox's runtime check, where it raises: with the
    compilation cache on it returns NaN instead, see `_cache`) reaches the DesignError
    as its own message, not as equinox's stack-trace preamble."""
    import equinox as eqx
    import equinox._errors

    monkeypatch.setattr(equinox._errors, "EQX_ON_ERROR", "raise")

    @eqx.filter_jit
    def solve(x):
        return eqx.error_if(x, x > 0, "A linear solver received non-finite input")

    with pytest.raises(eqx.EquinoxRuntimeError) as err:
        solve(jnp.asarray(1.0))
    assert loop._runtime_message(err.value) == "A linear solver received non-finite input"


def test_a_run_reports_an_error_inside_its_step_as_a_design_error(problem, monkeypatch):
    """`run`: a step that meets equinox's runtime check (a NaN inside a solve) stops the
    run with a DesignError that names the step, what it means and the check's own
    message (not equinox's stack-trace preamble)."""
    import equinox as eqx
    import equinox._errors

    monkeypatch.setattr(equinox._errors, "EQX_ON_ERROR", "raise")

    @eqx.filter_jit
    def failing(x):
        return eqx.error_if(x, x > 0, "A linear solver received non-finite input")

    monkeypatch.setattr(loop, "step", lambda problem, state: failing(jnp.asarray(1.0)))
    state = DesignState.init(problem)
    with pytest.raises(cd.DesignError) as err:
        loop.run(problem, state, steps=3)
    assert str(err.value) == (
        f"step {state.steps_taken}: the loss or its gradient is not finite (a tuned law left the bistable region, "
        "or a solve failed); the last checkpoint holds the last good design: A linear solver received non-finite input"
    )
