"""The docs render: every module docstring of the package is valid reStructuredText (docutils
reports no warning or error, Sphinx's Python-domain roles accepted), and every Markdown table of
the README and docs/ has as many cells in each row as in its header."""

from __future__ import annotations

import ast
import io
import re
from pathlib import Path

import pytest

docutils = pytest.importorskip("docutils")  # the dev extra
from docutils import nodes  # noqa: E402
from docutils.core import publish_doctree  # noqa: E402
from docutils.parsers.rst import roles  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PACKAGE_FOLDERS = ("hri_games", "envs", "agents", "benchmarks")  # pyproject's package-dir
# Sphinx's roles (Python domain and a few standard ones) that the docstrings use; docutils alone
# does not know them. Registered as literal text so that only real markup errors remain.
SPHINX_ROLES = ("mod", "class", "func", "meth", "attr", "data", "obj", "exc", "const", "ref")
for _name in SPHINX_ROLES:
    roles.register_generic_role(_name, nodes.literal)


def rst_problems(text: str, source: str = "<docstring>") -> str:
    """docutils' messages (level WARNING and above) for ``text``, empty when it renders."""
    stream = io.StringIO()
    publish_doctree(
        text,
        source_path=source,
        settings_overrides={"warning_stream": stream, "report_level": 2, "halt_level": 5},
    )
    return stream.getvalue()


def module_docstrings() -> list[tuple[str, str]]:
    found = []
    for folder in PACKAGE_FOLDERS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8")))
            if doc:
                found.append((str(path.relative_to(ROOT)), doc))
    return found


MODULES = module_docstrings()


def test_the_package_has_module_docstrings_with_tables():
    # the check below runs on the real docstrings, tables included (the spec page has three)
    names = dict(MODULES)
    assert "envs/coassembly_v1.py" in names and "envs/backends/kuka.py" in names
    assert names["envs/coassembly_v1.py"].count("\n=====") >= 6


@pytest.mark.parametrize("name, doc", MODULES, ids=[name for name, _ in MODULES])
def test_module_docstring_renders(name, doc):
    problems = rst_problems(doc, name)
    assert not problems, problems


def test_the_check_catches_a_malformed_table_and_an_unknown_role():
    table = "====  ===\na     b\n====  ===\nwide  too wide for its column\nx     y\n====  ===\n"
    overflow = "====  ===\na     b\n====  ===\noverflowing  y\n====  ===\n"
    assert "Malformed table" in rst_problems(overflow)
    assert rst_problems(table) == ""  # the last column may run on
    assert "Unknown interpreted text role" in rst_problems("see :nosuchrole:`x`")
    assert rst_problems("see :mod:`hri_games.interface` and :class:`X`") == ""


def markdown_tables(text: str) -> list[list[str]]:
    """Consecutive lines starting with ``|`` outside fenced code blocks."""
    tables, current, fenced = [], [], False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
        if not fenced and line.lstrip().startswith("|"):
            current.append(line.strip())
            continue
        if current:
            tables.append(current)
            current = []
    if current:
        tables.append(current)
    return tables


def markdown_cells(row: str) -> int:
    # a pipe inside backticks or escaped is not a separator
    stripped = re.sub(r"`[^`]*`", "", row.replace("\\|", ""))
    return stripped.strip().strip("|").count("|") + 1


def markdown_table_problems(text: str) -> list[str]:
    problems = []
    for table in markdown_tables(text):
        header = markdown_cells(table[0])
        if len(table) < 2 or not re.fullmatch(r"\|(\s*:?-+:?\s*\|)+", table[1].replace(" ", "")):
            problems.append(f"no separator row under {table[0]!r}")
            continue
        problems += [
            f"{markdown_cells(row)} cells, header has {header}: {row!r}"
            for row in table[1:]
            if markdown_cells(row) != header
        ]
    return problems


MARKDOWN = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


@pytest.mark.parametrize("path", MARKDOWN, ids=[p.name for p in MARKDOWN])
def test_markdown_tables_are_rectangular(path):
    assert not markdown_table_problems(path.read_text(encoding="utf-8"))


def test_the_markdown_check_catches_a_ragged_table():
    assert markdown_table_problems("| a | b |\n|---|---|\n| 1 | 2 |\n") == []
    assert markdown_table_problems("| a | `x|y` |\n|---|---|\n| 1 | 2 |\n") == []
    assert markdown_table_problems("| a | b |\n|---|---|\n| 1 | 2 | 3 |\n")
    assert markdown_table_problems("| a | b |\n| 1 | 2 |\n")
