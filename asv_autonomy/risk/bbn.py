"""The navigation-risk Bayesian belief network, compiled into a lookup table.

A network file (XMLBIF, GeNIe ``.xdsl`` with plain CPT nodes, or BIF) holds the
model; pgmpy reads it and its VariableElimination computes
``P(Collision=yes | e)`` and ``P(Grounding=yes | e)`` for every combination ``e``
of the five evidence-node states.  The result is a small float64 table indexed
by evidence state, so the hot path (risk maps, the numba planner) is pure array
indexing and never touches pgmpy.

The table is cached on disk under a key derived from the network file, its
sidecar and :data:`COMPILER_VERSION`; on a cache hit pgmpy is not imported at
all (it costs ~2.5 s).  Any change to either file yields a new key, so a stale
table is never used.

Discretisation of continuous evidence: states are ordered by ascending quantity
and ``value < t0 -> 0, t0 <= value < t1 -> 1, ...``.  Thresholds come from the
sidecar ``<stem>.evidence.toml`` if it names them, else from an XMLBIF/BIF
``thresholds = a, b`` property on the variable, else the defaults below when the
node has the default number of states.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.resources
import io
import itertools
import json
import logging
import math
import os
import tempfile
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

log = logging.getLogger(__name__)

EVIDENCE_NODES = ("DistanceToShore", "Depth", "DCPA", "TargetOnCollisionCourse", "VesselOnGroundingCourse")
EVENT_NODES = ("Collision", "Grounding")
CONTINUOUS_NODES = ("DistanceToShore", "Depth", "DCPA")
BOOLEAN_NODES = ("TargetOnCollisionCourse", "VesselOnGroundingCourse")

# Used when a network gives no thresholds and the node has len(defaults)+1 states.
# DistanceToShore [m]; Depth = under-keel clearance (charted depth - draught) [m]; DCPA [m].
DEFAULT_THRESHOLDS: dict[str, tuple[float, ...]] = {
    "DistanceToShore": (5.0, 15.0),
    "Depth": (0.5, 2.0),
    "DCPA": (10.0, 30.0),
}
# Names recognised as the "true" state of a boolean or event node (case-insensitive).
POSITIVE_STATE_NAMES = ("yes", "true", "1", "on", "occurred", "present")

# Bump when the compiled format or the compile semantics change: it is part of
# the cache key, so old cache files are simply ignored.
COMPILER_VERSION = "1"

DEFAULT_NETWORK = Path(str(importlib.resources.files("asv_autonomy.risk") / "data" / "navigation_risk.xmlbif"))

_SIDECAR_SUFFIX = ".evidence.toml"
_SIDECAR_KEYS = {"thresholds", "positive_state"}
_SUFFIXES = (".xmlbif", ".xml", ".xdsl", ".bif")


class BBNError(ValueError):
    """A network file (or its sidecar) cannot be used; the message names file and node."""


@dataclass(frozen=True, eq=False)
class CompiledBBN:
    """[P(Collision=yes | e), P(Grounding=yes | e)] for every evidence-state combination.

    ``table`` has shape ``(*n_states, 2)`` with axes in :data:`EVIDENCE_NODES`
    order; it is read-only.  Equality is identity (the table is an ndarray).
    """

    evidence_nodes: tuple[str, ...]
    n_states: tuple[int, ...]
    state_names: dict[str, tuple[str, ...]]
    thresholds: dict[str, tuple[float, ...]]
    positive_state: dict[str, int]
    table: np.ndarray
    source: str
    source_sha256: str

    def discretise(self, node: str, values: Any) -> np.ndarray:
        """State indices (int64) for ``values`` of one evidence node, same shape.

        Continuous nodes: floats in SI units (metres); ``+inf`` is the safest
        state (use it for "no target" / "no shore in range"); NaN is rejected
        because it has no safe interpretation.  Boolean nodes: a bool array,
        True -> the positive state.
        """
        if node in self.thresholds:
            v = np.asarray(values, dtype=np.float64)
            if np.isnan(v).any():
                raise BBNError(f"{node}: NaN in values to discretise (use +inf for 'none in range')")
            return np.searchsorted(np.asarray(self.thresholds[node]), v, side="right").astype(np.int64)
        if node in self.positive_state and node in self.evidence_nodes:
            b = np.asarray(values)
            if b.dtype != np.bool_:
                if b.dtype.kind not in "iu" or not np.isin(b, (0, 1)).all():
                    raise BBNError(f"{node}: boolean node needs bool values, got dtype {b.dtype}")
                b = b.astype(bool)
            pos = self.positive_state[node]
            return np.where(b, pos, 1 - pos).astype(np.int64)
        raise BBNError(f"{node!r} is not an evidence node (expected one of {', '.join(self.evidence_nodes)})")

    def lookup(self, idx_shore: Any, idx_depth: Any, idx_dcpa: Any, idx_cc: Any, idx_gc: Any) -> np.ndarray:
        """Vectorised table lookup: index arrays (broadcast together) -> (..., 2)."""
        return self.table[idx_shore, idx_depth, idx_dcpa, idx_cc, idx_gc]

    def flat_table(self) -> np.ndarray:
        """The table as a C-contiguous (prod(n_states), 2) array; index with :meth:`strides`."""
        return self.table.reshape(-1, 2)

    def strides(self) -> tuple[int, ...]:
        """Element strides so that flat row = sum(idx[k] * strides()[k])."""
        out = []
        step = 1
        for n in reversed(self.n_states):
            out.append(step)
            step *= n
        return tuple(reversed(out))

    def _names(self, idx: Sequence[int]) -> str:
        return ", ".join(self.state_names[n][int(i)] for n, i in zip(self.evidence_nodes, idx))

    def describe(self) -> str:
        """Human-readable summary: states, thresholds, worst and best cases."""
        lines = [f"network {self.source} (sha256 {self.source_sha256[:12]})"]
        for node, n in zip(self.evidence_nodes, self.n_states):
            extra = (f" thresholds {list(self.thresholds[node])}" if node in self.thresholds
                     else f" positive '{self.state_names[node][self.positive_state[node]]}'")
            lines.append(f"  {node}: {n} states {list(self.state_names[node])}{extra}")
        for k, event in enumerate(EVENT_NODES):
            col = self.table[..., k]
            worst = np.unravel_index(int(np.argmax(col)), col.shape)
            best = np.unravel_index(int(np.argmin(col)), col.shape)
            lines.append(f"  P({event}) max {col.max():.4g} at ({self._names(worst)}); "
                         f"min {col.min():.3g} at ({self._names(best)})")
        return "\n".join(lines)


# --------------------------------------------------------------------------- reading


def _pgmpy():
    """Import pgmpy lazily (slow, ~2.5 s) and quietly (it emits FutureWarnings about itself)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        import pgmpy.factors.discrete
        import pgmpy.inference
        import pgmpy.readwrite
    return pgmpy


def sidecar_path(path: str | os.PathLike) -> Path:
    p = Path(path)
    return p.with_name(p.stem + _SIDECAR_SUFFIX)


def _read_sidecar(path: Path) -> tuple[bytes, dict[str, dict[str, Any]]]:
    side = sidecar_path(path)
    try:
        raw = side.read_bytes()
    except FileNotFoundError:
        return b"", {}
    except OSError as exc:
        raise BBNError(f"{side}: cannot read sidecar: {exc}") from exc
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise BBNError(f"{side}: invalid TOML: {exc}") from exc
    for node, entry in data.items():
        if not isinstance(entry, dict):
            raise BBNError(f"{side}: [{node}] must be a table")
        unknown = set(entry) - _SIDECAR_KEYS
        if unknown:
            raise BBNError(f"{side}: [{node}] has unknown key(s) {sorted(unknown)}; allowed {sorted(_SIDECAR_KEYS)}")
    return raw, data


def _normalised_xdsl(path: Path) -> tuple[str, dict[str, str]]:
    """XDSL text that pgmpy's reader accepts, plus {node: kind} of non-CPT nodes.

    pgmpy splits <parents>/<probabilities> on single spaces; GeNIe writes single
    spaces but hand-edited files may wrap lines, so collapse whitespace.
    """
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise BBNError(f"{path}: not valid XML: {exc}") from exc
    nodes = root.find("nodes")
    if root.tag != "smile" or nodes is None:
        raise BBNError(f"{path}: not a GeNIe XDSL file (no <smile><nodes>)")
    other = {el.get("id", "?"): el.tag for el in nodes if el.tag != "cpt"}
    for cpt in nodes.findall("cpt"):
        for tag in ("parents", "probabilities"):
            el = cpt.find(tag)
            if el is not None and el.text is not None:
                el.text = " ".join(el.text.split())
    return ET.tostring(root, encoding="unicode"), other


def _read_model(path: Path):
    """pgmpy model + {node: {property: value}} from the file's own properties."""
    suffix = path.suffix.lower()
    if suffix not in _SUFFIXES:
        raise BBNError(f"{path}: unsupported network format {suffix!r}; use one of {', '.join(_SUFFIXES)}")
    rw = _pgmpy().readwrite
    BIFReader, XDSLReader, XMLBIFReader = rw.BIFReader, rw.XDSLReader, rw.XMLBIFReader

    try:
        if suffix in (".xmlbif", ".xml"):
            model = XMLBIFReader(str(path)).get_model()
        elif suffix == ".bif":
            model = BIFReader(str(path), include_properties=True).get_model()
        else:
            text, other = _normalised_xdsl(path)
            if other:
                listed = ", ".join(f"{n} ({k})" for n, k in other.items())
                raise BBNError(f"{path}: only plain CPT nodes are supported; convert these in GeNIe: {listed}")
            model = XDSLReader(string=text).get_model()
    except BBNError:
        raise
    except Exception as exc:  # pgmpy raises a zoo of types on malformed files
        raise BBNError(f"{path}: cannot read network: {type(exc).__name__}: {exc}") from exc
    try:
        model.check_model()
    except Exception as exc:
        raise BBNError(f"{path}: invalid network: {exc}") from exc
    props = {str(n): {str(k): str(v) for k, v in model.nodes[n].items()} for n in model.nodes}
    return model, props


@dataclass(frozen=True)
class _Spec:
    state_names: dict[str, tuple[str, ...]]
    thresholds: dict[str, tuple[float, ...]]
    positive_state: dict[str, int]


def _parse_thresholds(where: str, node: str, raw: Any) -> tuple[float, ...]:
    if isinstance(raw, str):
        parts = [p for p in raw.replace(";", ",").split(",") if p.strip()]
    elif isinstance(raw, (list, tuple)):
        parts = list(raw)
    else:
        raise BBNError(f"{where}: {node} thresholds must be a list of numbers, got {raw!r}")
    try:
        values = tuple(float(p) for p in parts)
    except (TypeError, ValueError) as exc:
        raise BBNError(f"{where}: {node} thresholds are not numbers: {raw!r}") from exc
    if not all(math.isfinite(v) for v in values):
        raise BBNError(f"{where}: {node} thresholds must be finite: {values}")
    if any(b <= a for a, b in zip(values, values[1:])):
        raise BBNError(f"{where}: {node} thresholds must be strictly ascending: {values}")
    return values


def _resolve_positive(where: str, node: str, states: tuple[str, ...], wanted: str | None) -> int:
    if wanted is not None:
        if wanted in states:
            return states.index(wanted)
        folded = [i for i, s in enumerate(states) if s.lower() == wanted.lower()]
        if len(folded) == 1:
            return folded[0]
        raise BBNError(f"{where}: {node} positive_state {wanted!r} is not one of its states {list(states)}")
    matches = [i for i, s in enumerate(states) if s.lower() in POSITIVE_STATE_NAMES]
    if len(matches) != 1:
        raise BBNError(
            f"{where}: {node} has states {list(states)}; cannot tell which is the positive one "
            f"(name exactly one of {list(POSITIVE_STATE_NAMES)} or set positive_state in the sidecar "
            f"{Path(where).stem}{_SIDECAR_SUFFIX})"
        )
    return matches[0]


def _spec(path: Path, model, props: Mapping[str, Mapping[str, str]], sidecar: Mapping[str, Mapping[str, Any]]) -> _Spec:
    where = str(path)
    nodes = set(map(str, model.nodes))
    missing = [n for n in (*EVIDENCE_NODES, *EVENT_NODES) if n not in nodes]
    if missing:
        raise BBNError(f"{where}: required node(s) missing: {', '.join(missing)}")
    unknown = set(sidecar) - nodes
    if unknown:
        raise BBNError(f"{sidecar_path(path)}: names node(s) not in the network: {', '.join(sorted(unknown))}")
    state_names = {}
    for n in (*EVIDENCE_NODES, *EVENT_NODES):
        state_names[n] = tuple(str(s) for s in model.get_cpds(n).state_names[n])
    thresholds: dict[str, tuple[float, ...]] = {}
    for n in CONTINUOUS_NODES:
        count = len(state_names[n])
        if "thresholds" in sidecar.get(n, {}):
            t = _parse_thresholds(str(sidecar_path(path)), n, sidecar[n]["thresholds"])
            if "thresholds" in props.get(n, {}) and _parse_thresholds(where, n, props[n]["thresholds"]) != t:
                log.warning("%s: %s thresholds %s from the sidecar override the file's %s",
                            where, n, list(t), props[n]["thresholds"])
        elif "thresholds" in props.get(n, {}):
            t = _parse_thresholds(where, n, props[n]["thresholds"])
        elif count == len(DEFAULT_THRESHOLDS[n]) + 1:
            t = DEFAULT_THRESHOLDS[n]
        else:
            raise BBNError(
                f"{where}: {n} has {count} states but no thresholds; give {count - 1} ascending numbers "
                f"as a 'thresholds' property or in {sidecar_path(path).name} ([{n}] thresholds = [...])"
            )
        if len(t) != count - 1:
            raise BBNError(f"{where}: {n} has {count} states {list(state_names[n])} but {len(t)} thresholds {list(t)}")
        thresholds[n] = t
    positive: dict[str, int] = {}
    for n in (*BOOLEAN_NODES, *EVENT_NODES):
        if n in BOOLEAN_NODES and len(state_names[n]) != 2:
            raise BBNError(f"{where}: {n} must have 2 states (yes/no), has {list(state_names[n])}")
        wanted = sidecar.get(n, {}).get("positive_state", props.get(n, {}).get("positive_state"))
        positive[n] = _resolve_positive(where, n, state_names[n], None if wanted is None else str(wanted))
    return _Spec(state_names, thresholds, positive)


# --------------------------------------------------------------------------- compile


def _network_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise BBNError(f"{path}: cannot read network file: {exc}") from exc


def cache_key(path: str | os.PathLike) -> str:
    """sha256 over network bytes, sidecar bytes and COMPILER_VERSION (the cache file stem)."""
    p = Path(path)
    raw, _ = _read_sidecar(p)
    return _cache_key(_network_bytes(p), raw)


def _cache_key(network: bytes, sidecar: bytes) -> str:
    h = hashlib.sha256()
    for part in (b"asv-autonomy-bbn", COMPILER_VERSION.encode(), network, sidecar):
        h.update(len(part).to_bytes(8, "little"))  # length-prefixed: no ambiguity between parts
        h.update(part)
    return h.hexdigest()


def compile_network(path: str | os.PathLike) -> CompiledBBN:
    """Read the network with pgmpy and tabulate both events over every evidence combination."""
    p = Path(path)
    data = _network_bytes(p)
    _, sidecar = _read_sidecar(p)
    model, props = _read_model(p)
    spec = _spec(p, model, props, sidecar)
    table = _tabulate(p, model, spec)
    return _make(p, data, spec, table)


def _tabulate(path: Path, model, spec: _Spec) -> np.ndarray:
    """Joint P(event, evidence) by VE, normalised per evidence combination.

    Priors of parentless evidence nodes cancel from P(event | all evidence), so
    they are replaced by uniform ones first: the result is unchanged and no
    combination can have probability zero because of a zero prior.
    """
    pg = _pgmpy()
    TabularCPD, VariableElimination = pg.factors.discrete.TabularCPD, pg.inference.VariableElimination
    work = model.copy()
    for n in EVIDENCE_NODES:
        if not list(work.get_parents(n)):
            k = len(spec.state_names[n])
            work.remove_cpds(work.get_cpds(n))
            work.add_cpds(TabularCPD(n, k, np.full((k, 1), 1.0 / k), state_names={n: list(spec.state_names[n])}))
    ve = VariableElimination(work)
    shape = tuple(len(spec.state_names[n]) for n in EVIDENCE_NODES)
    table = np.empty(shape + (len(EVENT_NODES),), dtype=np.float64)
    for k, event in enumerate(EVENT_NODES):
        factor = ve.query([event, *EVIDENCE_NODES], joint=True, show_progress=False)
        order = [event, *EVIDENCE_NODES]
        values = np.transpose(factor.values, [list(factor.variables).index(v) for v in order])
        # Re-order each axis by state name: never trust the factor's state order.
        for axis, var in enumerate(order):
            names = [str(s) for s in factor.state_names[var]]
            want = spec.state_names[var]
            values = np.take(values, [names.index(s) for s in want], axis=axis)
        evidence_prob = values.sum(axis=0)
        if not np.all(evidence_prob > 0):
            bad = np.unravel_index(int(np.argmin(evidence_prob)), evidence_prob.shape)
            combo = ", ".join(f"{n}={spec.state_names[n][i]}" for n, i in zip(EVIDENCE_NODES, bad))
            raise BBNError(f"{path}: evidence combination ({combo}) is impossible in the network; "
                           f"P({event} | evidence) is undefined there")
        table[..., k] = values[spec.positive_state[event]] / evidence_prob
    if not np.all(np.isfinite(table)) or table.min() < 0.0 or table.max() > 1.0 + 1e-12:
        raise BBNError(f"{path}: compiled probabilities out of range (network CPTs not normalised?)")
    return np.clip(table, 0.0, 1.0)


def _make(path: Path, data: bytes, spec: _Spec, table: np.ndarray) -> CompiledBBN:
    table = np.ascontiguousarray(table, dtype=np.float64)
    table.setflags(write=False)
    return CompiledBBN(
        evidence_nodes=EVIDENCE_NODES,
        n_states=tuple(int(n) for n in table.shape[:-1]),
        state_names={n: spec.state_names[n] for n in (*EVIDENCE_NODES, *EVENT_NODES)},
        thresholds=dict(spec.thresholds),
        positive_state=dict(spec.positive_state),
        table=table,
        source=str(path),
        source_sha256=hashlib.sha256(data).hexdigest(),
    )


def reference_posteriors(path: str | os.PathLike, evidence: Mapping[str, int]) -> tuple[float, float]:
    """(P(Collision=yes | e), P(Grounding=yes | e)) straight from pgmpy VE on the file's model.

    ``evidence`` maps evidence-node names to state indices (any subset).  Slow;
    for tests and checks only.
    """
    VariableElimination = _pgmpy().inference.VariableElimination
    p = Path(path)
    _, sidecar = _read_sidecar(p)
    model, props = _read_model(p)
    spec = _spec(p, model, props, sidecar)
    named = {n: spec.state_names[n][int(i)] for n, i in evidence.items()}
    ve = VariableElimination(model)
    out = []
    for event in EVENT_NODES:
        f = ve.query([event], evidence=named, show_progress=False)
        out.append(float(f.get_value(**{event: spec.state_names[event][spec.positive_state[event]]})))
    return out[0], out[1]


# --------------------------------------------------------------------------- cache


def default_cache_dir() -> Path:
    env = os.environ.get("ASV_AUTONOMY_CACHE")
    return Path(env) / "bbn" if env else Path.home() / ".cache" / "asv-autonomy" / "bbn"


def _meta(compiled: CompiledBBN, key: str) -> dict[str, Any]:
    return {
        "compiler_version": COMPILER_VERSION,
        "cache_key": key,
        "evidence_nodes": list(compiled.evidence_nodes),
        "n_states": list(compiled.n_states),
        "state_names": {k: list(v) for k, v in compiled.state_names.items()},
        "thresholds": {k: list(v) for k, v in compiled.thresholds.items()},
        "positive_state": compiled.positive_state,
        "source": compiled.source,
        "source_sha256": compiled.source_sha256,
    }


def _load_cached(file: Path, key: str, source: Path, sha: str) -> CompiledBBN | None:
    try:
        with np.load(file, allow_pickle=False) as npz:
            table = np.array(npz["table"], dtype=np.float64)
            meta = json.loads(str(npz["meta"][()]))
        n_states = tuple(int(n) for n in meta["n_states"])
        ok = (
            meta["cache_key"] == key
            and meta["compiler_version"] == COMPILER_VERSION
            and tuple(meta["evidence_nodes"]) == EVIDENCE_NODES
            and table.shape == n_states + (len(EVENT_NODES),)
            and bool(np.all(np.isfinite(table)))
            and table.min() >= 0.0 and table.max() <= 1.0
        )
        if not ok:
            raise ValueError("contents do not match the key")
        spec = _Spec(
            state_names={k: tuple(v) for k, v in meta["state_names"].items()},
            thresholds={k: tuple(float(x) for x in v) for k, v in meta["thresholds"].items()},
            positive_state={k: int(v) for k, v in meta["positive_state"].items()},
        )
        return dataclasses.replace(_make(source, b"", spec, table), source_sha256=sha)
    except FileNotFoundError:
        return None
    except Exception as exc:  # a corrupt cache is never fatal: recompile
        log.warning("BBN cache %s unusable (%s); rebuilding", file, exc)
        return None


def _store(file: Path, compiled: CompiledBBN, key: str) -> None:
    try:
        file.parent.mkdir(parents=True, exist_ok=True)
        buf = io.BytesIO()
        np.savez(buf, table=np.asarray(compiled.table), meta=np.array(json.dumps(_meta(compiled, key))))
        fd, tmp = tempfile.mkstemp(prefix=file.stem[:16] + ".", suffix=".tmp", dir=file.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(buf.getvalue())
            os.replace(tmp, file)  # atomic: readers see the old file or the whole new one
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError as exc:
        log.warning("cannot write BBN cache %s (%s); continuing without it", file, exc)


def load_compiled_bbn(path: str | os.PathLike | None = None, cache_dir: str | os.PathLike | None = None) -> CompiledBBN:
    """The compiled table for ``path`` (default network if None), from the disk cache when valid.

    Cache file: ``<cache_dir>/<cache_key>.npz``.  On a hit pgmpy is not imported.
    """
    p = Path(path) if path is not None else DEFAULT_NETWORK
    data = _network_bytes(p)
    raw_sidecar, _ = _read_sidecar(p)
    key = _cache_key(data, raw_sidecar)
    sha = hashlib.sha256(data).hexdigest()
    directory = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    file = directory / f"{key}.npz"
    cached = _load_cached(file, key, p, sha)
    if cached is not None:
        log.debug("BBN %s: cache hit %s", p, file)
        return cached
    log.info("compiling BBN %s (cache miss %s)", p, file)
    compiled = compile_network(p)
    if compiled.source_sha256 == sha:  # the file did not change while we compiled it
        _store(file, compiled, key)
    return compiled


# --------------------------------------------------------------------------- CLI helpers


def add_bbn_arguments(parser) -> None:
    """Add ``--bbn FILE`` and ``--bbn-cache DIR`` to an argparse parser (for plan/run/bench)."""
    parser.add_argument("--bbn", metavar="FILE", default=None,
                        help="navigation-risk network (.xmlbif, .xdsl with plain CPT nodes, .bif); "
                             "thresholds in FILE's <stem>.evidence.toml if the format cannot hold them "
                             "(default: the built-in network)")
    parser.add_argument("--bbn-cache", metavar="DIR", default=None,
                        help="compiled-table cache directory (default $ASV_AUTONOMY_CACHE/bbn or ~/.cache/asv-autonomy/bbn)")


def compiled_from_args(args) -> CompiledBBN:
    """The CompiledBBN selected by :func:`add_bbn_arguments` options."""
    return load_compiled_bbn(getattr(args, "bbn", None), getattr(args, "bbn_cache", None))


def _grid(compiled: CompiledBBN) -> Sequence[tuple[int, ...]]:
    return list(itertools.product(*(range(n) for n in compiled.n_states)))


def _main(argv: list[str] | None = None) -> int:
    import argparse
    import sys

    parser = argparse.ArgumentParser(prog="python -m asv_autonomy.risk.bbn",
                                     description="Compile a navigation-risk BBN and summarise it.")
    parser.add_argument("file", nargs="?", default=None, help="network file (default: built-in)")
    parser.add_argument("--cache-dir", default=None)
    parser.add_argument("--table", action="store_true", help="print every evidence combination")
    args = parser.parse_args(argv)
    try:
        compiled = load_compiled_bbn(args.file, args.cache_dir)
    except BBNError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return 1
    out = [compiled.describe()]
    if args.table:
        for idx in _grid(compiled):
            pc, pg = compiled.table[idx]
            out.append(f"{compiled._names(idx):<50}  P(col)={pc:.6g}  P(gr)={pg:.6g}")
    sys.stdout.write("\n".join(out) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
