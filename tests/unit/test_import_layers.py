"""The product imports no tool and no extra: every module of asv_autonomy (and of sim_bridge, which
has no extra of its own) imports in a fresh interpreter where the tools and the extras' modules
cannot be found, and none of them is even asked for.  The tools say which extra they miss."""

import json
import subprocess
import sys
import tomllib

import pytest
from repo_paths import REPO

# the tools, the simulator and every optional extra's modules (pyproject.toml)
BLOCKED = ("asv_autonomy_tools", "sim_bridge", "matplotlib", "mpl_toolkits", "tqdm", "ompl",
           "pyogrio", "shapely", "rasterio", "selenium", "pytest", "hypothesis")

PROBE = r"""
import importlib, importlib.abc, json, pkgutil, sys
blocked, packages = set(sys.argv[1].split(",")), sys.argv[2].split(",")
asked = []

class Refuse(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in blocked:
            asked.append(name)
            raise ModuleNotFoundError(f"blocked: {name}", name=name)
        return None

sys.meta_path.insert(0, Refuse())
failed, n = {}, 0
for package in packages:
    mod = importlib.import_module(package)
    for info in pkgutil.walk_packages(mod.__path__, package + "."):
        if info.name.endswith("__main__"):
            continue
        n += 1
        try:
            importlib.import_module(info.name)
        except Exception as exc:
            failed[info.name] = repr(exc)
print(json.dumps({"modules": n, "failed": failed, "asked": sorted(set(asked))}))
"""


def _probe(packages: list[str], blocked: tuple[str, ...]) -> dict:
    out = subprocess.run([sys.executable, "-c", PROBE, ",".join(blocked), ",".join(packages)],
                         cwd=REPO, capture_output=True, text=True, timeout=240, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_every_product_module_imports_without_the_tools_and_the_extras():
    res = _probe(["asv_autonomy"], BLOCKED)
    assert res["modules"] > 50
    assert res["failed"] == {}
    assert res["asked"] == [], f"asv_autonomy asks for {res['asked']} at import time"


def test_the_simulator_needs_nothing_beyond_the_product():
    res = _probe(["sim_bridge"], tuple(b for b in BLOCKED if b != "sim_bridge"))
    assert res["modules"] >= 5 and res["failed"] == {} and res["asked"] == []


def test_the_extras_the_tools_name_are_the_ones_pyproject_declares():
    from asv_autonomy_tools.extras import EXTRA_OF, EXTRAS
    declared = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    for extra, modules in EXTRAS.items():
        names = {req.split(">")[0].split("=")[0].split("[")[0].strip() for req in declared[extra]}
        assert set(modules) <= names, (extra, modules, names)
    assert set(EXTRA_OF.values()) <= set(EXTRAS)
    base = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    assert not any(req.startswith(("matplotlib", "tqdm")) for req in base)


BLOCK_AND_RUN = r"""
import importlib.abc, sys
class Refuse(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("matplotlib", "mpl_toolkits", "tqdm"):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None
sys.meta_path.insert(0, Refuse())
from asv_autonomy_tools.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize("argv, extra", [
    (["plot", "harbour"], "plot"),
    (["plan", "harbour"], "plot"),
    (["bench", "safety", "-n", "1"], "bench"),
    (["bench", "paper", "--trials", "1"], "bench"),
])
def test_a_tool_without_its_extra_says_in_one_line_which_to_install(tmp_path, argv, extra):
    out = subprocess.run([sys.executable, "-c", BLOCK_AND_RUN, *argv, "--out", str(tmp_path / "o")],
                         cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in out.stderr, out.stderr
    assert f"pip install -e '.[{extra}]'" in lines[0] and lines[0].startswith("error: asv-autonomy " + argv[0])
    assert not (tmp_path / "o").exists()          # refused before any work


def test_plan_without_the_figure_needs_no_extra(tmp_path):
    out = subprocess.run([sys.executable, "-c", BLOCK_AND_RUN, "plan", "harbour", "--no-png", "--out",
                          str(tmp_path / "o")], cwd=REPO, capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "o" / "plan.json").exists() and not (tmp_path / "o" / "plan.png").exists()
