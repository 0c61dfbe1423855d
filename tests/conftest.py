"""Suite-wide test settings.

The layout: ``unit/<layer>`` (one folder per package layer, no sockets unless marked
integration), ``integration`` (real Zenoh sessions, MAVLink links, processes on loopback),
``e2e`` (closed loops: the demo, SITL, campaigns), ``security``.

Under CI (CI=true) hypothesis runs derandomized: the same examples every run, so a red build
is reproducible and a green one is not luck.  Locally it explores freely (and keeps its
example database) so new edge cases keep being found.
"""

import os
import sys
from pathlib import Path

from hypothesis import settings

# The shared helpers (node_fakes, zenoh_wait, sitl_probe, pki, repo_paths) live here, beside this
# file; tests in every subfolder (unit/<layer>, integration, e2e, security) import them by name.
sys.path.insert(0, str(Path(__file__).resolve().parent))

settings.register_profile("ci", derandomize=True, database=None, deadline=None, print_blob=True)
settings.register_profile("dev", deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else os.environ.get("HYPOTHESIS_PROFILE", "dev"))


def pytest_collection_modifyitems(config, items):
    """Tests marked ``long`` (full-size measurements, minutes) run only when asked for by marker,
    ``pytest -m long``; a plain run (CI) skips them."""
    import re

    import pytest
    if re.search(r"(?<!not )\blong\b", config.getoption("markexpr") or ""):
        return
    skip = pytest.mark.skip(reason="full-size measurement: run with pytest -m long")
    for item in items:
        if item.get_closest_marker("long") is not None:
            item.add_marker(skip)
