"""The documentation: the site builds without a warning, and the README's links resolve.

`mkdocs build --strict` fails on a broken link or anchor between pages, a page missing
from the navigation, and a docstring that mkdocstrings cannot render; the API page must
name every public object.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import chaindiff

ROOT = Path(__file__).resolve().parents[1]


def test_the_site_builds_strictly(tmp_path):
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{proc.stderr}\n{proc.stdout}"
    assert (tmp_path / "site" / "api" / "index.html").is_file()


def test_the_api_page_names_every_public_object():
    api = (ROOT / "docs" / "api.md").read_text()
    documented = set(re.findall(r"^::: chaindiff\.(\w+)\s*$", api, flags=re.M))
    missing = sorted(set(chaindiff.__all__) - documented)
    assert not missing, f"docs/api.md has no `::: chaindiff.NAME` entry for {missing}"
    unknown = sorted(documented - set(chaindiff.__all__))
    assert not unknown, f"docs/api.md documents names chaindiff does not export: {unknown}"


def _relative_links(markdown: str) -> list[str]:
    """Targets of Markdown links and images that are not URLs or in-page anchors."""
    text = re.sub(r"```.*?```", "", markdown, flags=re.S)  # code blocks hold no links
    targets = re.findall(r"\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)", text)
    return [t for t in targets if not re.match(r"[a-z][a-z0-9+.-]*:", t) and not t.startswith("#")]


def _anchors(page: Path) -> set[str]:
    """The anchors mkdocs gives the headings of a Markdown page (its toc slugs)."""
    from markdown.extensions.toc import slugify

    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    return {slugify(h, "-") for h in re.findall(r"^#+\s+(.+?)\s*$", text, flags=re.M)}


def test_every_relative_link_in_the_readme_exists():
    links = _relative_links((ROOT / "README.md").read_text())
    assert links, "the README links to no file of the repository"
    missing = [t for t in links if not (ROOT / t.split("#")[0]).exists()]
    assert not missing, f"README.md links to files that do not exist: {missing}"
    anchored = [t.split("#") for t in links if "#" in t and t.split("#")[0].endswith(".md")]
    broken = [f"{page}#{anchor}" for page, anchor in anchored if anchor not in _anchors(ROOT / page)]
    assert not broken, f"README.md links to headings that do not exist: {broken}"


def _python_block(markdown: str, heading: str) -> str:
    """The first ```python block after `heading` in `markdown`."""
    after = markdown[markdown.index(heading) :]
    return re.search(r"```python\n(.*?)```", after, flags=re.S).group(1)


def test_the_readme_python_snippet_runs_and_prints_what_it_computes(monkeypatch, capsys):
    """The README's Python snippet as a newcomer runs it, from the repository's root:
    a bracket from 0, elements by number, directions by name; it prints the critical
    rate (the paper's 26.44 mm/s, Table 1 row 2), its gradient and a cycle."""
    monkeypatch.chdir(ROOT)
    exec(_python_block((ROOT / "README.md").read_text(), "## The Python API in ten lines"), {})
    out = capsys.readouterr().out
    assert "critical rates (mm/s): [26.44" in out
    assert "v_c = 26.44" in out and "d v_c / d f_max =" in out
    assert "states: 00 -> 10 -> 11 -> 01 -> 00" in out


@pytest.mark.slow  # 2.5 min on 2 cores: every main entry point compiles its programs
def test_the_api_pages_examples_run_as_shown(monkeypatch):
    """docs/api.md's examples, in order, as doctests: what they print is what the page shows."""
    import doctest

    monkeypatch.chdir(ROOT)
    flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
    result = doctest.testfile(str(ROOT / "docs" / "api.md"), module_relative=False, optionflags=flags)
    assert result.attempted > 30 and result.failed == 0
