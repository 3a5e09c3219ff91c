"""Design: the loss gradient against finite differences, interrupt and resume give
the same result as an uninterrupted run, bad design sections are refused, and a short
run through the command line writes a scene every other command accepts."""

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import yaml
from conftest import central_difference

import chaindiff as cd
from chaindiff._cli import main
from chaindiff._design import Designer
from chaindiff._objective import CLEAN_AT, Problem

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
}


def scene_with(design):
    data = yaml.safe_load(POLY.read_text())
    data["design"] = design
    return cd.parse_scene(data, source="design_test")


@pytest.fixture(scope="module")
def designer():
    scene = scene_with(DESIGN)
    return Designer(scene.chain, scene.design, scene.solver, log=lambda m: None)


@pytest.fixture(scope="module")
def bernstein_designer():
    """Degree-7 laws moved in the Bernstein basis by L-BFGS (demo 1's settings)."""
    scene = scene_with({**DESIGN, "degree": 7, "basis": "bernstein", "optimizer": "lbfgs", "learning_rate": 0.3})
    return Designer(scene.chain, scene.design, scene.solver, log=lambda m: None)


def test_loss_gradient_matches_finite_differences(designer):
    problem: Problem = designer.problem
    u0 = jnp.asarray(np.random.default_rng(0).normal(0, 0.01, problem.theta0.shape))
    brackets = designer.brackets(u0)
    assert len(brackets) == 1  # the critical rate between elements 1 and 2 is placed
    value, terms, margins, roots, grad = designer._step(u0, brackets)
    assert np.all(np.isfinite(np.asarray(grad)))
    assert float(terms["targets"]) > 0 and float(terms[next(k for k in terms if k.startswith("critical"))]) > 0

    def f(x):
        return float(designer._step(jnp.asarray(x).reshape(u0.shape), brackets)[0])

    fd = central_difference(f, np.asarray(u0).ravel(), rel=1e-6).reshape(u0.shape)
    # Margins and the critical rate come from tight default solves; agreement to 1e-4
    # relative of the largest component (finite differences of a sum of hinges).
    scale = float(np.max(np.abs(fd)))
    np.testing.assert_allclose(np.asarray(grad), fd, rtol=1e-4, atol=1e-4 * scale)


def interrupt_and_resume(designer, tmp_path):
    """An uninterrupted 6-step run, and one interrupted at step 3 then resumed."""
    full = designer.run(tmp_path / "full.json", steps=6)

    def interrupt_at_step_3(message):
        if message.startswith("step    3"):
            raise KeyboardInterrupt

    designer.log = interrupt_at_step_3
    with pytest.raises(KeyboardInterrupt):
        designer.run(tmp_path / "part.json", steps=6)
    designer.log = lambda m: None
    saved = json.loads((tmp_path / "part.json").read_text())
    assert saved["step"] == 3  # saved on interrupt, before the fourth update
    resumed = designer.run(tmp_path / "part.json", resume=True, steps=6)
    return full, resumed


def test_interrupt_and_resume_reproduce_the_uninterrupted_run(designer, tmp_path):
    full, resumed = interrupt_and_resume(designer, tmp_path)
    np.testing.assert_array_equal(resumed.u, full.u)
    assert [h["loss"] for h in resumed.history] == [h["loss"] for h in full.history]
    assert resumed.steps == full.steps


def test_lbfgs_in_the_bernstein_basis_resumes_exactly(bernstein_designer, tmp_path):
    """The L-BFGS state (its memory of past steps) is checkpointed too."""
    full, resumed = interrupt_and_resume(bernstein_designer, tmp_path)
    np.testing.assert_array_equal(resumed.u, full.u)
    assert [h["loss"] for h in resumed.history] == [h["loss"] for h in full.history]


def test_resume_refuses_a_checkpoint_of_another_design(designer, tmp_path):
    designer.run(tmp_path / "a.json", steps=2)
    other = scene_with({**DESIGN, "margin": 2.0e-6})
    d2 = Designer(other.chain, other.design, other.solver, log=lambda m: None)
    with pytest.raises(cd.ChainDiffError, match="another scene"):
        d2.run(tmp_path / "a.json", resume=True)
    # a larger step limit (`--steps`) is the same design, continued
    longer = scene_with({**DESIGN, "steps": 9})
    d3 = Designer(longer.chain, longer.design, longer.solver, log=lambda m: None)
    u0 = jnp.zeros_like(jnp.asarray(d3.problem.theta0))
    assert d3._load(tmp_path / "a.json", u0, d3.opt.init(u0))[3] == 2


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
        ({"learning": 0.1}, "design.learning", "unknown key"),
        ({"basis": "chebyshev"}, "design.basis", "monomial"),
        ({"degree": 2}, "design.degree", "integer from 3"),
    ],
)
def test_bad_design_sections_name_the_key_path(change, path, fragment):
    with pytest.raises(cd.SceneError) as info:
        scene_with({**DESIGN, **change})
    assert info.value.path == path and fragment in info.value.message


def test_a_degree_below_the_laws_is_refused():
    scene = scene_with({**DESIGN, "degree": 4})
    with pytest.raises(cd.DesignError, match="below the laws' degree 5"):
        Designer(scene.chain, scene.design, scene.solver, log=lambda m: None)


def test_bernstein_basis_moves_each_law_by_its_bernstein_polynomials():
    """`degree: 7, basis: bernstein`: u = 0 is the starting quintic exactly, and a unit
    of u_k adds f_max C(7, k) (x/X)^k (1 - x/X)^(7-k) to the law, X = 1.4 eps_min,
    evaluated here from the formula (not from the monomial matrix the design uses)."""
    from math import comb

    scene = scene_with({**DESIGN, "degree": 7, "basis": "bernstein"})
    problem = Problem(scene.chain, scene.design, scene.solver)
    assert problem.theta0.shape == (2, 7)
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


def assert_directional_derivatives(designer, u0, *args, seed):
    """The loss gradient at u0 against central differences along two random directions
    (brackets and anchors `args` held fixed). The loss is a sum of squared hinges of
    critical rates (bisection to 1e-12) and margins from tight solves: 1e-4 relative.
    Returns the loss terms at u0."""
    _, terms, _, _, grad = designer._step(u0, *args)
    assert np.all(np.isfinite(np.asarray(grad)))
    rng = np.random.default_rng(seed)
    for _ in range(2):
        d = jnp.asarray(rng.normal(size=u0.shape))
        h = 1e-5
        plus = float(designer._step(u0 + h * d, *args)[0])
        minus = float(designer._step(u0 - h * d, *args)[0])
        np.testing.assert_allclose(float(jnp.vdot(grad, d)), (plus - minus) / (2 * h), rtol=1e-4)
    return terms


def test_bernstein_loss_gradient_matches_finite_differences(bernstein_designer):
    u0 = jnp.asarray(np.random.default_rng(1).normal(0, 0.01, bernstein_designer.problem.theta0.shape))
    assert_directional_derivatives(bernstein_designer, u0, bernstein_designer.brackets(u0), seed=4)


def test_tuning_a_trilinear_element_is_refused():
    data = yaml.safe_load((CONFIGS / "paper_two_element.yaml").read_text())
    data["design"] = DESIGN
    with pytest.raises(cd.SceneError, match="not polynomial"):
        cd.parse_scene(data)


def test_design_command_writes_a_scene_other_commands_accept(capsys, tmp_path):
    scene = tmp_path / "d.yaml"
    data = yaml.safe_load(POLY.read_text())
    data["design"] = {**DESIGN, "steps": 2}
    scene.write_text(yaml.safe_dump(data))
    out = tmp_path / "out" / "designed.yaml"
    code = main(["design", str(scene), "--out", str(out), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert code in (0, 1)  # 1: not all targets met in 2 steps, said so
    assert doc["steps"] <= 2 and len(doc["targets"]) == 2
    assert {"met", "margin", "fraction_won"} <= set(doc["targets"][0])
    assert doc["verified"] == all(t["met"] for t in doc["targets"])
    for key in ("scene", "laws", "loss", "report", "checkpoint"):
        assert Path(doc["files"][key]).exists()
    designed = cd.load_scene(out)
    assert designed.design is None and designed.chain.n == 2
    assert main(["critical", str(out), "--json", "--no-figure"]) == 0
    crit = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(crit["critical_rates"], doc["after"]["stages"][0]["critical_rates"], rtol=1e-8)


@pytest.fixture(scope="module")
def cycle_designer():
    """`cycles: all` on three quintics (the extrema of three_element.yaml)."""
    laws = [cd.polynomial_with_extrema(2.0, f, 6.0, -f) for f in (0.30, 0.33, 0.42)]
    scene = cd.parse_scene(
        {
            "chain": {
                "damping": 0.015,
                "elements": [{"law": "polynomial", "coeffs": np.asarray(law.coeffs).tolist()} for law in laws],
            },
            "design": {"cycles": "all", "motor": {"rates": [5.0, 60.0]}, "min_interval": 2.0, "steps": 2},
        }
    )
    return Designer(scene.chain, scene.design, scene.solver, log=lambda m: None)


def test_whole_cycle_loss_gradient_matches_finite_differences(cycle_designer):
    """The loss through every rest-start stage's critical rates (implicit-function
    gradients) and the anchors of pairs without a root in range, against central
    differences along two random directions (the brackets held fixed)."""
    designer = cycle_designer
    u0 = jnp.asarray(np.random.default_rng(2).normal(0, 0.01, designer.problem.theta0.shape))
    brackets, anchors = designer.search(u0)
    assert len(brackets) + len(anchors) > 0 and len(designer.problem.cycle_stages) == 8
    terms = assert_directional_derivatives(designer, u0, brackets, anchors, seed=3)
    assert "cycles" in terms or "cycle_anchors" in terms


def test_cascade_margins_gradient_matches_finite_differences(cycle_designer):
    """The cascade margins (a whole-cycle winner must snap alone: when it has entered
    its new phase, the smallest distance of every other element to the edge of its own
    phase) against central differences, at fixed sample speeds inside each winner's
    interval of the rest-start stages (from their critical rates at u = 0): a random
    combination of the used samples' margins, so that every one is tested (the loss
    term is a hinge of them). Solves at rtol 1e-8, differences at h = 1e-5: 1e-4
    relative."""
    problem = cycle_designer.problem
    stages = {}
    for s, (direction, initial, cands, _) in enumerate(problem.cycle_stages):
        rates = cd.critical_rates(problem.chain0, direction, np.asarray(initial), rates=problem.spec.motor)
        ivs = [iv for iv in rates.intervals if iv.element - 1 in cands]
        if [iv.element - 1 for iv in ivs] == list(cands):  # every candidate wins, in order
            pairs = sorted((p for p in problem.pairs if p.stage == s), key=lambda p: p.a)
            stages[s] = [(p, abs(iv.rates[1])) for p, iv in zip(pairs, ivs[:-1])]
    speeds, use = problem.clean_speeds(stages)
    assert use.sum() >= 3 * len(CLEAN_AT)
    rng = np.random.default_rng(5)
    weights = jnp.asarray(np.where(use, rng.normal(size=use.size), 0.0))

    def combined(u):
        return jnp.vdot(weights, problem.clean_margins(problem.chain_of(u), jnp.asarray(speeds)))

    f = jax.jit(jax.value_and_grad(combined))
    u0 = jnp.zeros(problem.theta0.shape)
    _, grad = f(u0)
    assert float(jnp.linalg.norm(grad)) > 0
    for _ in range(2):
        d = jnp.asarray(rng.normal(size=u0.shape))
        h = 1e-5
        fd = (float(f(u0 + h * d)[0]) - float(f(u0 - h * d)[0])) / (2 * h)
        np.testing.assert_allclose(float(jnp.vdot(grad, d)), fd, rtol=1e-4)


def test_an_error_inside_compiled_code_is_reported_by_its_message():
    """A NaN met inside a solve (equinox's runtime check) reaches the DesignError as
    its own message, not as equinox's stack-trace preamble."""
    import equinox as eqx

    from chaindiff._design import _runtime_message

    @eqx.filter_jit
    def solve(x):
        return eqx.error_if(x, x > 0, "A linear solver received non-finite input")

    with pytest.raises(eqx.EquinoxRuntimeError) as err:
        solve(jnp.asarray(1.0))
    assert _runtime_message(err.value) == "A linear solver received non-finite input"


def test_the_cascade_trust_region_only_shortens_long_steps():
    from chaindiff._design import CASCADE_STEP, TRUST_REGION

    def step(updates):
        return np.asarray(TRUST_REGION.update(jnp.asarray(updates), TRUST_REGION.init(None))[0])

    long, short = [30 * CASCADE_STEP, 40 * CASCADE_STEP], [0.3 * CASCADE_STEP, 0.4 * CASCADE_STEP]
    np.testing.assert_allclose(step(long), [0.6 * CASCADE_STEP, 0.8 * CASCADE_STEP], rtol=1e-15)  # norm 50 -> 1
    np.testing.assert_array_equal(step(short), short)  # norm 0.5: untouched
