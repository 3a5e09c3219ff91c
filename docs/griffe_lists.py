"""A griffe extension for the API pages: a blank line before every list in a docstring.

chaindiff's docstrings write lists straight under their lead-in line
("**Arguments:**" then "- `law`: ..."), as equinox's do. Python-Markdown reads a list
only after a blank line, so without this the items would run together as one
paragraph. Code fences are left alone. Used by mkdocs.yml (mkdocstrings' `extensions`).
"""

from __future__ import annotations

import re

import griffe

_ITEM = re.compile(r"^\s*(?:[-*+]|\d+\.)\s+\S")


def blank_line_before_lists(text: str) -> str:
    out: list[str] = []
    fenced = False
    in_list = False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
        if not fenced and _ITEM.match(line):
            if out and out[-1].strip() and not in_list:
                out.append("")
            in_list = True
        elif not line.strip():
            in_list = False
        out.append(line)
    return "\n".join(out)


class BlankLineBeforeLists(griffe.Extension):
    def on_instance(self, *, obj: griffe.Object, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = blank_line_before_lists(obj.docstring.value)
