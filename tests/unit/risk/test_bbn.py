"""The navigation-risk BBN: file formats, compiled table vs pgmpy, disk cache, errors, monotonicity."""

from __future__ import annotations

import itertools
import logging
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from asv_autonomy.risk import bbn
from asv_autonomy.risk.bbn import (
    DEFAULT_NETWORK,
    EVIDENCE_NODES,
    BBNError,
    compile_network,
    load_compiled_bbn,
    reference_posteriors,
)

REPO = Path(__file__).resolve().parents[3]
DATA = DEFAULT_NETWORK.parent
XDSL = DATA / "navigation_risk.xdsl"


def _combos(compiled):
    return list(itertools.product(*(range(n) for n in compiled.n_states)))


def _max_diff_vs_pgmpy(path: Path, compiled) -> float:
    worst = 0.0
    for idx in _combos(compiled):
        p_col, p_gr = reference_posteriors(path, dict(zip(EVIDENCE_NODES, idx)))
        worst = max(worst, abs(compiled.table[idx][0] - p_col), abs(compiled.table[idx][1] - p_gr))
    return worst


# --------------------------------------------------------------------------- GeNIe-style test network

_STATES = {
    "DistanceToShore": ("near", "medium", "far"),
    "Depth": ("shallow", "medium", "deep"),
    "DCPA": ("critical", "close", "safe"),
    "TargetOnCollisionCourse": ("Yes", "No"),    # capitalised: matched case-insensitively
    "VesselOnGroundingCourse": ("False", "True"),  # positive state second
    "Weather": ("calm", "rough"),
    "Collision": ("None", "Occurred"),
    "Grounding": ("Absent", "Present"),
}
_PARENTS = {
    "Weather": (),
    "DistanceToShore": (),
    "Depth": ("Weather",),  # an evidence node with a latent parent (tide/swell lowers UKC)
    "DCPA": (),
    "TargetOnCollisionCourse": (),
    "VesselOnGroundingCourse": (),
    "Collision": ("DCPA", "TargetOnCollisionCourse", "Weather"),
    "Grounding": ("DistanceToShore", "Depth", "VesselOnGroundingCourse", "Weather"),
}


def _genie_xdsl(seed: int = 0, states=None, parents=None, priors=None, extra_nodes: str = "") -> str:
    """A hand-written GeNIe-style file: plain <cpt> nodes, random (valid) CPTs."""
    states = dict(_STATES if states is None else states)
    parents = dict(_PARENTS if parents is None else parents)
    rng = np.random.default_rng(seed)
    body = []
    for node, pars in parents.items():
        n_cfg = int(np.prod([len(states[p]) for p in pars])) if pars else 1
        if priors and node in priors:
            probs = np.asarray(priors[node], dtype=float).reshape(n_cfg, len(states[node]))
        else:
            probs = rng.dirichlet(np.ones(len(states[node])), size=n_cfg)
        values = [f"{v:.17g}" for v in probs.ravel()]
        # Wrap the numbers over lines, as a hand edit might: the loader must cope.
        text = "\n          ".join(" ".join(values[i:i + 6]) for i in range(0, len(values), 6))
        st = "".join(f'\n      <state id="{s}" />' for s in states[node])
        par = f"\n      <parents>{' '.join(pars)}</parents>" if pars else ""
        body.append(f'    <cpt id="{node}">{st}{par}\n      <probabilities>{text}</probabilities>\n    </cpt>')
    return textwrap.dedent(
        """\
        <?xml version="1.0" encoding="UTF-8"?>
        <!-- This network was created in GeNIe Academic (hand-written for the test) -->
        <smile version="1.0" id="Network1" numsamples="10000" discsamples="10000">
          <nodes>
        """
    ) + "\n".join(body) + extra_nodes + textwrap.dedent(
        """
          </nodes>
          <extensions>
            <genie version="1.0" app="GeNIe 4.1.3402.0 ACADEMIC" name="Network1">
              <node id="Weather"><name>Weather</name><position>10 10 80 50</position></node>
            </genie>
          </extensions>
        </smile>
        """
    )


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


# --------------------------------------------------------------------------- default network


@pytest.fixture(scope="module")
def default_compiled():
    return compile_network(DEFAULT_NETWORK)


def test_default_xmlbif_table_equals_pgmpy_on_every_combination(default_compiled):
    assert default_compiled.table.shape == (3, 3, 3, 2, 2, 2)
    assert _max_diff_vs_pgmpy(DEFAULT_NETWORK, default_compiled) <= 1e-9


def test_default_xdsl_table_equals_pgmpy_and_equals_xmlbif(default_compiled):
    from_xdsl = compile_network(XDSL)
    assert _max_diff_vs_pgmpy(XDSL, from_xdsl) <= 1e-9
    np.testing.assert_allclose(from_xdsl.table, default_compiled.table, rtol=0, atol=1e-15)
    assert from_xdsl.thresholds == default_compiled.thresholds
    assert from_xdsl.state_names == default_compiled.state_names


def test_default_contract_fields(default_compiled):
    c = default_compiled
    assert c.evidence_nodes == EVIDENCE_NODES
    assert c.n_states == (3, 3, 3, 2, 2)
    assert c.thresholds == {"DistanceToShore": (5.0, 15.0), "Depth": (0.5, 2.0), "DCPA": (10.0, 30.0)}
    assert c.state_names["DCPA"] == ("critical", "close", "safe")
    assert c.positive_state == {"TargetOnCollisionCourse": 0, "VesselOnGroundingCourse": 0,
                                "Collision": 0, "Grounding": 0}
    assert c.table.dtype == np.float64 and not c.table.flags.writeable
    with pytest.raises(ValueError):
        c.table[0, 0, 0, 0, 0, 0] = 0.0


def test_default_magnitudes(default_compiled):
    t = default_compiled.table
    near, shallow, critical, yes, no = 0, 0, 0, 0, 1
    far, deep, safe = 2, 2, 2
    p_col_worst = t[far, deep, critical, yes, no, 0]
    p_gr_worst = t[near, shallow, safe, no, yes, 1]
    assert 0.45 <= p_col_worst <= 0.5
    assert 0.45 <= p_gr_worst <= 0.55
    assert t[..., 0].max() == pytest.approx(p_col_worst)
    assert t[..., 1].max() == pytest.approx(p_gr_worst)
    benign = t[far, deep, safe, no, no]
    assert np.all(benign <= 1e-4) and np.all(benign > 0)
    # Intermediate: close quarters on a collision course sits clearly between.
    assert 1e-3 < t[far, deep, 1, yes, no, 0] < p_col_worst


@pytest.mark.parametrize("path", [DEFAULT_NETWORK, XDSL], ids=["xmlbif", "xdsl"])
def test_more_hazardous_evidence_never_lowers_either_event(path):
    c = compile_network(path)
    t = c.table
    for axis, node in enumerate(EVIDENCE_NODES):
        if node in c.thresholds:
            # Ascending quantity = safer: P must not increase along the axis.
            assert np.all(np.diff(t, axis=axis) <= 1e-15), node
        else:
            pos = c.positive_state[node]
            hazardous = np.take(t, pos, axis=axis)
            benign = np.take(t, 1 - pos, axis=axis)
            assert np.all(hazardous >= benign - 1e-15), node
    # ...and the evidence matters at all (a constant table would pass the above).
    assert t[..., 0].max() > 100 * t[..., 0].min() and t[..., 1].max() > 100 * t[..., 1].min()


def test_generator_reproduces_committed_files(tmp_path):
    sys.path.insert(0, str(DATA))
    try:
        import build_default_network as gen
    finally:
        sys.path.remove(str(DATA))
    assert gen.main(["--out", str(tmp_path)]) == 0
    for name in ("navigation_risk.xmlbif", "navigation_risk.xdsl", "navigation_risk.evidence.toml"):
        assert (tmp_path / name).read_bytes() == (DATA / name).read_bytes(), f"{name} is stale: re-run the generator"


def test_bif_format_loads(tmp_path, default_compiled):
    from pgmpy.readwrite import BIFWriter, XMLBIFReader

    model = XMLBIFReader(str(DEFAULT_NETWORK)).get_model()
    out = tmp_path / "net.bif"
    BIFWriter(model).write(str(out))
    c = compile_network(out)
    assert c.thresholds == default_compiled.thresholds
    np.testing.assert_allclose(c.table, default_compiled.table, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------- user GeNIe network


def test_handwritten_genie_xdsl_loads_and_matches_pgmpy(tmp_path):
    path = _write(tmp_path, "user_net.xdsl", _genie_xdsl(seed=3))
    c = compile_network(path)
    assert c.thresholds == bbn.DEFAULT_THRESHOLDS  # 3 states, no sidecar -> defaults
    assert c.positive_state == {"TargetOnCollisionCourse": 0, "VesselOnGroundingCourse": 1,
                                "Collision": 1, "Grounding": 1}
    assert _max_diff_vs_pgmpy(path, c) <= 1e-9
    # Different structure from the default: the Weather latent couples the
    # grounding evidence into collision, so this is not the default table.
    assert not np.allclose(c.table, compile_network(DEFAULT_NETWORK).table)


def test_zero_prior_on_root_evidence_still_compiles_exactly(tmp_path):
    # P(DistanceToShore) cancels from P(event | all evidence): a zero in it
    # must not make a combination impossible.
    zero = _write(tmp_path, "zero.xdsl", _genie_xdsl(seed=5, priors={"DistanceToShore": [0.0, 0.0, 1.0]}))
    other = _write(tmp_path, "other.xdsl", _genie_xdsl(seed=5, priors={"DistanceToShore": [0.2, 0.3, 0.5]}))
    np.testing.assert_allclose(compile_network(zero).table, compile_network(other).table, rtol=0, atol=1e-12)


def test_sidecar_sets_thresholds_and_positive_state(tmp_path):
    states = dict(_STATES, DCPA=("critical", "close", "medium", "safe"), Collision=("hit", "miss"))
    path = _write(tmp_path, "four.xdsl", _genie_xdsl(seed=1, states=states))
    with pytest.raises(BBNError, match="DCPA"):
        compile_network(path)  # 4 states, no thresholds anywhere
    _write(tmp_path, "four.evidence.toml",
           '[DCPA]\nthresholds = [5, 10, 40]\n\n[Collision]\npositive_state = "HIT"\n')
    c = compile_network(path)
    assert c.thresholds["DCPA"] == (5.0, 10.0, 40.0)
    assert c.n_states[EVIDENCE_NODES.index("DCPA")] == 4
    assert c.positive_state["Collision"] == 0
    assert _max_diff_vs_pgmpy(path, c) <= 1e-9
    assert list(c.discretise("DCPA", [4.9, 5.0, 39.9, 40.0])) == [0, 1, 2, 3]


# --------------------------------------------------------------------------- errors


_RENAMED = {("GroundingEvent" if k == "Grounding" else k): v for k, v in _PARENTS.items()}
_RENAMED_STATES = {("GroundingEvent" if k == "Grounding" else k): v for k, v in _STATES.items()}


@pytest.mark.parametrize(
    "network, sidecar, node",
    [
        (dict(states=_RENAMED_STATES, parents=_RENAMED), None, "Grounding"),
        (dict(states=dict(_STATES, TargetOnCollisionCourse=("yes", "no", "maybe"))), None, "TargetOnCollisionCourse"),
        (dict(states=dict(_STATES, Collision=("Happened", "Avoided"))), None, "Collision"),
        (dict(states=dict(_STATES, Collision=("yes", "true"))), None, "Collision"),
        ({}, "[Depth]\nthresholds = [2.0, 0.5]\n", "Depth"),
        ({}, "[DistanceToShore]\nthresholds = [5.0]\n", "DistanceToShore"),
        ({}, '[DCPA]\nthresholds = ["ten", 30]\n', "DCPA"),
        ({}, "[DCPA]\nthresholds = [10, inf]\n", "DCPA"),
        ({}, "[DCPA]\nthreshold = [10, 30]\n", "DCPA"),
        ({}, "[NoSuchNode]\nthresholds = [1, 2]\n", "NoSuchNode"),
        ({}, '[Grounding]\npositive_state = "wet"\n', "Grounding"),
        ({}, "[Depth\nthresholds = 1\n", "evidence.toml"),
    ],
    ids=["missing-node", "boolean-3-states", "no-positive-state", "two-positive-states", "descending",
         "too-few", "not-numbers", "infinite", "unknown-key", "unknown-node", "bad-positive", "bad-toml"],
)
def test_bad_networks_raise_bbnerror_naming_the_node(tmp_path, network, sidecar, node):
    path = _write(tmp_path, "net.xdsl", _genie_xdsl(seed=2, **network))
    if sidecar is not None:
        _write(tmp_path, "net.evidence.toml", sidecar)
    with pytest.raises(BBNError, match=node):
        compile_network(path)
    with pytest.raises(BBNError, match=node):
        load_compiled_bbn(path, cache_dir=tmp_path / "cache")


def test_non_cpt_genie_node_is_rejected_by_name(tmp_path):
    extra = '\n    <noisymax id="Fatigue">\n      <state id="yes" />\n      <state id="no" />\n    </noisymax>'
    path = _write(tmp_path, "nm.xdsl", _genie_xdsl(extra_nodes=extra))
    with pytest.raises(BBNError, match="Fatigue"):
        compile_network(path)


def test_bad_thresholds_property_in_xmlbif(tmp_path):
    text = DEFAULT_NETWORK.read_text().replace("thresholds = 10.0, 30.0", "thresholds = 30.0, 10.0")
    path = _write(tmp_path, "bad.xmlbif", text)
    with pytest.raises(BBNError, match="DCPA"):
        compile_network(path)


def test_unreadable_and_unknown_files(tmp_path):
    with pytest.raises(BBNError, match="format"):
        compile_network(_write(tmp_path, "net.json", "{}"))
    with pytest.raises(BBNError, match="broken.xdsl"):
        compile_network(_write(tmp_path, "broken.xdsl", "<smile><nodes>"))
    with pytest.raises(BBNError, match="missing.xmlbif"):
        load_compiled_bbn(tmp_path / "missing.xmlbif", cache_dir=tmp_path)


# --------------------------------------------------------------------------- discretise / lookup


def test_discretise_boundaries(default_compiled):
    c = default_compiled
    got = c.discretise("DCPA", [-1.0, 0.0, 9.999, 10.0, 29.999, 30.0, np.inf])
    assert got.dtype == np.int64 and list(got) == [0, 0, 0, 1, 1, 2, 2]
    assert list(c.discretise("Depth", [0.49, 0.5, 1.99, 2.0])) == [0, 1, 1, 2]
    assert list(c.discretise("DistanceToShore", [4.9, 5.0, 15.0])) == [0, 1, 2]
    grid = np.array([[1.0, 20.0], [100.0, 5.0]])
    assert c.discretise("DistanceToShore", grid).tolist() == [[0, 2], [2, 1]]
    assert c.discretise("DCPA", 12.0).shape == ()
    with pytest.raises(BBNError, match="NaN"):
        c.discretise("DCPA", [1.0, np.nan])


def test_discretise_booleans(tmp_path, default_compiled):
    assert default_compiled.discretise("TargetOnCollisionCourse", [True, False]).tolist() == [0, 1]
    assert default_compiled.discretise("VesselOnGroundingCourse", np.array([0, 1])).tolist() == [1, 0]
    with pytest.raises(BBNError, match="bool"):
        default_compiled.discretise("VesselOnGroundingCourse", [0.5])
    with pytest.raises(BBNError, match="evidence node"):
        default_compiled.discretise("Collision", [True])
    # A network whose positive state is listed second.
    c = compile_network(_write(tmp_path, "n.xdsl", _genie_xdsl()))
    assert c.discretise("VesselOnGroundingCourse", [True, False]).tolist() == [1, 0]


def test_lookup_and_flat_table_agree(default_compiled):
    c = default_compiled
    rng = np.random.default_rng(0)
    idx = [rng.integers(0, n, size=500) for n in c.n_states]
    got = c.lookup(*idx)
    assert got.shape == (500, 2)
    manual = np.array([c.table[tuple(int(a[i]) for a in idx)] for i in range(500)])
    np.testing.assert_array_equal(got, manual)
    flat = c.flat_table()
    assert flat.shape == (108, 2) and flat.flags.c_contiguous
    assert c.strides() == (36, 12, 4, 2, 1)
    row = sum(a * s for a, s in zip(idx, c.strides()))
    np.testing.assert_array_equal(flat[row], got)


# --------------------------------------------------------------------------- cache


def _copy_default(tmp_path: Path) -> Path:
    dst = tmp_path / "net.xmlbif"
    shutil.copyfile(DEFAULT_NETWORK, dst)
    return dst


def test_cache_hit_does_not_recompile(tmp_path, monkeypatch, default_compiled):
    net, cache = _copy_default(tmp_path), tmp_path / "cache"
    first = load_compiled_bbn(net, cache_dir=cache)
    files = list(cache.glob("*.npz"))
    assert [f.stem for f in files] == [bbn.cache_key(net)]

    def boom(path):
        raise AssertionError("recompiled on a cache hit")

    monkeypatch.setattr(bbn, "compile_network", boom)
    second = load_compiled_bbn(net, cache_dir=cache)
    np.testing.assert_array_equal(second.table, first.table)
    np.testing.assert_array_equal(second.table, default_compiled.table)
    assert second.source == str(net) and second.source_sha256 == first.source_sha256
    assert second.thresholds == first.thresholds and second.state_names == first.state_names
    assert second.positive_state == first.positive_state and not second.table.flags.writeable


def test_editing_the_network_rebuilds(tmp_path):
    net, cache = _copy_default(tmp_path), tmp_path / "cache"
    before = load_compiled_bbn(net, cache_dir=cache)
    # Collision | imminent, good detection, control ok: 0.5 -> 0.3.
    text = net.read_text()
    assert text.count("0.9 0.1 0.5 0.5 0.95") == 1
    net.write_text(text.replace("0.9 0.1 0.5 0.5 0.95", "0.9 0.1 0.3 0.7 0.95"))
    after = load_compiled_bbn(net, cache_dir=cache)
    assert after.source_sha256 != before.source_sha256
    assert after.table[2, 2, 0, 0, 1, 0] < before.table[2, 2, 0, 0, 1, 0] - 0.1
    assert len(list(cache.glob("*.npz"))) == 2


def test_editing_the_sidecar_rebuilds(tmp_path):
    net, cache = _copy_default(tmp_path), tmp_path / "cache"
    before = load_compiled_bbn(net, cache_dir=cache)
    _write(tmp_path, "net.evidence.toml", "[DCPA]\nthresholds = [20, 50]\n")
    after = load_compiled_bbn(net, cache_dir=cache)
    assert before.thresholds["DCPA"] == (10.0, 30.0) and after.thresholds["DCPA"] == (20.0, 50.0)
    assert len(list(cache.glob("*.npz"))) == 2


@pytest.mark.parametrize("garbage", [b"", b"not a zip file", b"PK\x03\x04truncated"])
def test_corrupt_cache_is_rebuilt(tmp_path, garbage, caplog):
    net, cache = _copy_default(tmp_path), tmp_path / "cache"
    good = load_compiled_bbn(net, cache_dir=cache)
    (file,) = cache.glob("*.npz")
    file.write_bytes(garbage)
    with caplog.at_level(logging.WARNING, logger="asv_autonomy.risk.bbn"):
        again = load_compiled_bbn(net, cache_dir=cache)
    np.testing.assert_array_equal(again.table, good.table)
    assert "rebuilding" in caplog.text
    with np.load(file) as npz:  # rewritten as a valid cache
        np.testing.assert_array_equal(npz["table"], good.table)


def test_cache_with_wrong_contents_is_rebuilt(tmp_path):
    net, cache = _copy_default(tmp_path), tmp_path / "cache"
    good = load_compiled_bbn(net, cache_dir=cache)
    (file,) = cache.glob("*.npz")
    with np.load(file) as npz:
        meta = npz["meta"]
    np.savez(file, table=np.full(good.table.shape, 0.25), meta=np.array(str(meta).replace(bbn.cache_key(net), "x")))
    np.testing.assert_array_equal(load_compiled_bbn(net, cache_dir=cache).table, good.table)


def test_unwritable_cache_dir_still_works(tmp_path, caplog):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    with caplog.at_level(logging.WARNING, logger="asv_autonomy.risk.bbn"):
        c = load_compiled_bbn(DEFAULT_NETWORK, cache_dir=blocker / "bbn")
    assert c.table.shape == (3, 3, 3, 2, 2, 2)
    assert "cannot write BBN cache" in caplog.text


def test_default_cache_dir_follows_env(monkeypatch, tmp_path):
    monkeypatch.setenv("ASV_AUTONOMY_CACHE", str(tmp_path))
    assert bbn.default_cache_dir() == tmp_path / "bbn"
    load_compiled_bbn()
    assert len(list((tmp_path / "bbn").glob("*.npz"))) == 1
    monkeypatch.delenv("ASV_AUTONOMY_CACHE")
    assert bbn.default_cache_dir() == Path.home() / ".cache" / "asv-autonomy" / "bbn"


_PROBE = """
import sys
from asv_autonomy.risk.bbn import load_compiled_bbn
c = load_compiled_bbn(sys.argv[1], cache_dir=sys.argv[2])
print("pgmpy" in sys.modules, repr(float(c.table.sum())))
"""


@pytest.mark.integration
def test_cache_hit_never_imports_pgmpy(tmp_path):
    net, cache = _copy_default(tmp_path), tmp_path / "cache"
    expected = load_compiled_bbn(net, cache_dir=cache)
    env = dict(os.environ, PYTHONPATH=str(REPO))

    def probe(cache_dir):
        out = subprocess.run([sys.executable, "-c", _PROBE, str(net), str(cache_dir)], capture_output=True,
                             text=True, timeout=60, cwd=REPO, env=env, check=True)
        imported, total = out.stdout.split()
        return imported == "True", float(total)

    hit_imported, hit_total = probe(cache)
    assert not hit_imported
    assert hit_total == float(expected.table.sum())
    # Control: a miss does import pgmpy, so the probe can tell the difference.
    miss_imported, miss_total = probe(tmp_path / "empty")
    assert miss_imported and miss_total == hit_total


def test_cli_helpers(tmp_path):
    import argparse

    parser = argparse.ArgumentParser()
    bbn.add_bbn_arguments(parser)
    net = _write(tmp_path, "mine.xdsl", _genie_xdsl(seed=4))
    args = parser.parse_args(["--bbn", str(net), "--bbn-cache", str(tmp_path / "c")])
    c = bbn.compiled_from_args(args)
    assert c.source == str(net) and list((tmp_path / "c").glob("*.npz"))
    assert bbn._main([str(net), "--cache-dir", str(tmp_path / "c")]) == 0
    assert bbn._main([str(tmp_path / "nope.xdsl"), "--cache-dir", str(tmp_path / "c")]) == 1
