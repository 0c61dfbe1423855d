"""Every relative link in the project's Markdown resolves, and so does every repository path a
Markdown file names in code (`docs/charts.md`, `asv_autonomy/planning/passing.py`) and every test
it names (`test_file.py::test_function`, found under tests/ by name): files move (docs ->
results, tests into folders) and a reader must not meet a dead reference."""

import functools
import os
import re
from pathlib import Path

import pytest
from repo_paths import REPO

SKIP_DIRS = {".git", ".venv", "out", "node_modules", "__pycache__", ".hypothesis", "build", "dist"}
# the repository's own top-level folders: a code span starting with one of these is a path in it
TOP = ("docs/", "results/", "tests/", "interfaces/", "deploy/", "asv_autonomy/", "asv_autonomy_tools/",
       "sim_bridge/", ".ci/")
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
SPAN = re.compile(r"`([^`\s]+)`")
PLACEHOLDER = re.compile(r"[*<>{}$]|\bN+\b|NN|\.\.\.|/\d+-\d+$")     # a pattern, not one path


def markdown_files():
    found = []
    for top, dirs, files in os.walk(REPO):
        dirs[:] = [d for d in dirs if d not in SKIP_DIRS]        # never walk into a virtualenv
        found += [Path(top) / f for f in files if f.endswith(".md")]
    return sorted(found)


def _dead_links(md):
    text = md.read_text(encoding="utf-8")
    dead = []
    for target in LINK.findall(text):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue                                   # a URL or an anchor in the same page
        path = target.split("#")[0]
        if path and not (md.parent / path).exists():
            dead.append(target)
    for span in SPAN.findall(text):
        path = span.split("#")[0].split("::")[0].rstrip(".,;:)")
        if not path.startswith(TOP) or PLACEHOLDER.search(path):
            continue
        if not (REPO / path).exists():
            dead.append(f"`{span}`")
    return dead


TEST_REF = re.compile(r"`(test_\w+\.py)(?:::(test_\w+))?`")


@functools.cache
def _test_files() -> dict:
    files = {}
    for p in sorted((REPO / "tests").rglob("test_*.py")):
        files.setdefault(p.name, p)
    return files


def _missing_tests(md):
    """`test_x.py::test_y` named in a page: the file somewhere under tests/, the function in it."""
    files = _test_files()
    missing = []
    for name, func in TEST_REF.findall(md.read_text(encoding="utf-8")):
        path = files.get(name)
        if path is None or (func and not re.search(rf"^\s*(async )?def {func}\(", path.read_text(), re.M)):
            missing.append(f"{name}::{func}" if func else name)
    return missing


@pytest.mark.parametrize("md", markdown_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_every_link_and_repository_path_resolves(md):
    assert _dead_links(md) == []


@pytest.mark.parametrize("md", markdown_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_every_test_a_page_names_exists(md):
    assert _missing_tests(md) == []


def test_the_check_finds_a_dead_link(tmp_path):
    md = tmp_path / "a.md"
    md.write_text("[gone](nowhere.md) [here](a.md) [web](https://example.org/x) `docs/no_such_file.md`\n")
    assert _dead_links(md) == ["nowhere.md", "`docs/no_such_file.md`"]
    md.write_text("`test_geo.py::test_no_such_test` `test_no_such_file.py` `test_geo.py`\n")
    assert _missing_tests(md) == ["test_geo.py::test_no_such_test", "test_no_such_file.py"]
