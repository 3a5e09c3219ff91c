"""The law layer sits below the chain (docs/development.md, "Layout"): `chaindiff._laws`
imports nothing of the chain, the solvers or the commands, so that `Chain` calls it
downward only (one `LawStack`), and the beam model it builds on imports no law but
the shared base."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "chaindiff"
# what the law layer may use from the rest of chaindiff
BELOW_LAWS = {"_errors", "_programs", "_beam", "_cache", "_files"}


def _imports(path: Path) -> set[str]:
    """The chaindiff modules `path` imports (relative imports, resolved to the first
    name below `chaindiff`), at any depth of the file."""
    own = path.relative_to(PACKAGE).parts[:-1]  # the subpackage the file is in
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = list(own[: len(own) - (node.level - 1)]) + (node.module.split(".") if node.module else [])
            names = base if base else [a.name for a in node.names]
            out.add(names[0])
    return out


def test_the_law_layer_imports_nothing_above_it():
    for path in sorted((PACKAGE / "_laws").glob("*.py")):
        above = _imports(path) - BELOW_LAWS - {"_laws"}
        assert not above, f"{path.name} imports {sorted(above)}"


def test_the_beam_model_uses_only_the_laws_base():
    for path in sorted((PACKAGE / "_beam").glob("*.py")):
        text = path.read_text()
        assert _imports(path) <= {"_beam", "_errors", "_laws"}, path.name
        assert "from .._laws import" not in text and all(
            line.startswith("from .._laws._base import") for line in text.splitlines() if "from .._laws" in line
        ), path.name


def test_the_chain_holds_one_law_stack():
    import chaindiff as cd
    from chaindiff._laws import LawStack

    chain = cd.Chain([cd.Trilinear(1.0, 0.4, 3.0, -0.2), cd.Polynomial([0.0, 0.6, -0.3, 0.035])], 0.015)
    assert isinstance(chain.laws, LawStack) and chain.law_index == ((0,), (1,))
    assert isinstance(chain.laws[0], cd.Trilinear) and len(chain.laws) == 2
    assert "_law_stacks" not in (PACKAGE / "_chain.py").read_text()
