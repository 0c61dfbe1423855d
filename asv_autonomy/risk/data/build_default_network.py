"""Build the default navigation-risk BBN and write it as XMLBIF, GeNIe XDSL and a sidecar.

Run from the repository root::

    .venv/bin/python asv_autonomy/risk/data/build_default_network.py [--out DIR]

Writes ``navigation_risk.xmlbif`` (thresholds and positive states as XMLBIF
``<PROPERTY>`` entries), ``navigation_risk.xdsl`` (GeNIe, plain ``<cpt>`` nodes)
and ``navigation_risk.evidence.toml`` (the thresholds GeNIe cannot carry), then
reads both files back with pgmpy and checks every CPT survived the round trip.

Every number below is ENGINEERING JUDGEMENT, not calibrated data.  The structure
follows the spirit of the online navigation-risk BBN of Maidana et al. (2023,
"Risk-based path planning for preventing collisions and groundings of MASS",
Ocean Engineering 290), whose CPTs are not public.  The magnitudes were chosen
so that (a) the worst collision and grounding cases sit near the maximum hazard
probability the RA-RRT* paper reports along its paths (~0.5), (b) benign open
water is <= 1e-4, matching the ~0.000 mean risk of its minimum-risk mode, and
(c) every CPT is monotone: more hazardous evidence never lowers an event
probability.  README.md beside this file tabulates each CPT with its reasoning.

CPT layout (pgmpy ``TabularCPD``): one row per state of the child, one column
per parent configuration, the LAST listed parent varying fastest.
"""

from __future__ import annotations

import argparse
import math
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

NETWORK_NAME = "navigation_risk"

# Evidence discretisation (values in metres).  Rule: value < t0 -> state 0,
# t0 <= value < t1 -> state 1, ...; states are ordered by ascending quantity.
THRESHOLDS = {
    # 5 m ~ a couple of beam widths of a small ASV: inside it a heading or
    # drift error of a few degrees reaches the shore within seconds; 15 m is
    # the distance a ~2 m/s vessel covers in under 10 s (one paper replan cycle).
    "DistanceToShore": (5.0, 15.0),
    # Under-keel clearance = charted depth - draught.  < 0.5 m is inside the
    # typical allowance for squat, waves and chart error of a small craft;
    # >= 2 m is comfortably deep for it.
    "Depth": (0.5, 2.0),
    # DCPA < 10 m: contact is likely given track noise and hull sizes of a few
    # metres; 10-30 m: a close-quarters situation in the COLREG sense (too close
    # for the stand-on vessel to rely on the other's action); >= 30 m: safe pass.
    "DCPA": (10.0, 30.0),
}

STATES = {
    "DistanceToShore": ("near", "medium", "far"),
    "Depth": ("shallow", "medium", "deep"),
    "DCPA": ("critical", "close", "safe"),
    "TargetOnCollisionCourse": ("yes", "no"),
    "VesselOnGroundingCourse": ("yes", "no"),
    "TargetDetection": ("good", "degraded"),
    "ControlSystemFailure": ("yes", "no"),
    "Encounter": ("remote", "close_quarters", "imminent"),
    "GroundingExposure": ("low", "elevated", "high"),
    "Collision": ("yes", "no"),
    "Grounding": ("yes", "no"),
}

# Nodes in topological order (GeNIe wants parents defined before children).
PARENTS = {
    "DistanceToShore": (),
    "Depth": (),
    "DCPA": (),
    "TargetOnCollisionCourse": (),
    "VesselOnGroundingCourse": (),
    "TargetDetection": (),
    "ControlSystemFailure": (),
    "Encounter": ("DCPA", "TargetOnCollisionCourse"),
    "GroundingExposure": ("DistanceToShore", "Depth", "VesselOnGroundingCourse"),
    "Collision": ("Encounter", "TargetDetection", "ControlSystemFailure"),
    "Grounding": ("GroundingExposure", "ControlSystemFailure"),
}

# Columns are parent configurations; each inner list is one column (a
# distribution over the child's states), written that way because it is far
# easier to read and check than pgmpy's row layout.  `_rows()` transposes.
COLUMNS: dict[str, list[list[float]]] = {
    # Evidence priors.  They are always observed together, have no parents,
    # so their priors cancel out of P(event | evidence): the numbers only
    # matter for a user who queries the network with partial evidence.
    # Rough exposure shares for a harbour transit (most of the time is spent
    # away from shore, in deep water, with no close target).
    "DistanceToShore": [[0.1, 0.2, 0.7]],
    "Depth": [[0.05, 0.15, 0.8]],
    "DCPA": [[0.02, 0.08, 0.9]],
    "TargetOnCollisionCourse": [[0.05, 0.95]],
    "VesselOnGroundingCourse": [[0.05, 0.95]],
    # Latent: quality of target detection/tracking (radar+AIS fusion).  In
    # harbour clutter, rain or with an AIS-silent small craft the track is
    # poor perhaps one tenth of the time.
    "TargetDetection": [[0.9, 0.1]],
    # Latent: loss of steering or propulsion over the exposure considered.
    # 1e-2 is deliberately pessimistic for a small ASV (single thruster,
    # software stack) so that the failure branch stays visible in the numbers.
    "ControlSystemFailure": [[0.01, 0.99]],
    # Encounter | DCPA, TargetOnCollisionCourse        (remote, close_quarters, imminent)
    # The collision-course flag (CPA/TCPA within horizon) and the DCPA class
    # are two views of the same geometry; when they agree the encounter class
    # is nearly certain, when they disagree (noise, a target about to pass or
    # already past CPA) the mass is split.
    "Encounter": [
        [0.00, 0.10, 0.90],  # DCPA critical, on collision course: contact unless someone acts
        [0.30, 0.50, 0.20],  # critical, not on course: CPA < 10 m but beyond the horizon / opening
        [0.10, 0.70, 0.20],  # close, on course: textbook COLREG close-quarters
        [0.60, 0.35, 0.05],  # close, not on course: passing close, mostly harmless
        [0.70, 0.28, 0.02],  # safe, on course: flags disagree; trust the distance more
        [0.999, 0.001, 0.0],  # safe, not on course: open water; tiny leak for track error
    ],
    # GroundingExposure | DistanceToShore, Depth, VesselOnGroundingCourse   (low, elevated, high)
    # Groundings concentrate where shore is close AND under-keel clearance is
    # small AND the vessel is heading for the shallows; each factor alone
    # raises the exposure only moderately.  Depth (UKC at the point) weighs
    # most: shallow water offshore (a shoal) is still a real hazard.
    "GroundingExposure": [
        [0.00, 0.05, 0.95],  # near, shallow, on grounding course: the worst case
        [0.05, 0.35, 0.60],  # near, shallow, not on course: already in thin water by the shore
        [0.05, 0.45, 0.50],  # near, medium UKC, on course: shallows ahead within seconds
        [0.30, 0.55, 0.15],  # near, medium UKC, not on course: drift/heading error margin only
        [0.20, 0.50, 0.30],  # near, deep, on course: steep shore/quay ahead
        [0.60, 0.35, 0.05],  # near, deep, not on course: alongside a steep shore
        [0.05, 0.35, 0.60],  # medium, shallow, on course
        [0.20, 0.50, 0.30],  # medium, shallow, not on course
        [0.20, 0.55, 0.25],  # medium, medium, on course
        [0.60, 0.35, 0.05],  # medium, medium, not on course
        [0.50, 0.40, 0.10],  # medium, deep, on course
        [0.90, 0.09, 0.01],  # medium, deep, not on course
        [0.15, 0.45, 0.40],  # far, shallow, on course: isolated shoal ahead
        [0.40, 0.45, 0.15],  # far, shallow, not on course: over a shoal
        [0.50, 0.40, 0.10],  # far, medium, on course
        [0.85, 0.14, 0.01],  # far, medium, not on course
        [0.90, 0.09, 0.01],  # far, deep, on course: shallows beyond the horizon
        [0.9999, 0.0001, 0.0],  # far, deep, not on course: open deep water
    ],
    # Collision | Encounter, TargetDetection, ControlSystemFailure    (yes, no)
    # Imminent + good tracks + working actuators ~0.5: a target inside 10 m
    # on a collision course leaves roughly even odds even when we do manoeuvre
    # (the paper's path maxima are ~0.5).  Degraded detection raises each case
    # (late or wrong manoeuvre); a control failure removes our own avoidance,
    # leaving only the target's.  Remote encounters keep a 1e-5 leak
    # (unmodelled targets), a few 1e-3 if we cannot steer.
    "Collision": [
        [2e-3, 1.0 - 2e-3],    # remote, good detection, control failed
        [1e-5, 1.0 - 1e-5],    # remote, good detection, control ok
        [3e-3, 1.0 - 3e-3],    # remote, degraded detection, control failed
        [5e-5, 1.0 - 5e-5],    # remote, degraded detection, control ok
        [0.30, 0.70],          # close quarters, good, failed: only the target can avoid us
        [0.02, 0.98],          # close quarters, good, ok: routine avoidance succeeds
        [0.35, 0.65],          # close quarters, degraded, failed
        [0.08, 0.92],          # close quarters, degraded, ok: wrong-sized/late manoeuvre
        [0.90, 0.10],          # imminent, good, failed
        [0.50, 0.50],          # imminent, good, ok: even odds
        [0.95, 0.05],          # imminent, degraded, failed
        [0.70, 0.30],          # imminent, degraded, ok
    ],
    # Grounding | GroundingExposure, ControlSystemFailure     (yes, no)
    # High exposure with working control 0.52 (worst-case marginal ~0.5, as
    # in the paper); losing steering/propulsion near shallows makes grounding
    # very likely (drift).  Low exposure keeps a 1e-5 leak (chart error).
    "Grounding": [
        [3e-3, 1.0 - 3e-3],    # low exposure, control failed: drifts, but usually into deep water
        [1e-5, 1.0 - 1e-5],    # low exposure, control ok
        [0.30, 0.70],          # elevated, failed
        [0.03, 0.97],          # elevated, ok: small margin, a few percent of errors go aground
        [0.90, 0.10],          # high, failed: drift onto the shallows
        [0.52, 0.48],          # high, ok: even odds despite correct steering
    ],
}

POSITIVE_STATE = {
    "TargetOnCollisionCourse": "yes",
    "VesselOnGroundingCourse": "yes",
    "Collision": "yes",
    "Grounding": "yes",
}

COMMENTS = {
    "DistanceToShore": "Distance from the point to the nearest shore [m]. Thresholds 5, 15 m.",
    "Depth": "Under-keel clearance = charted depth - draught [m]. Thresholds 0.5, 2.0 m.",
    "DCPA": "Distance at closest point of approach to the most critical target [m]. Thresholds 10, 30 m.",
    "TargetOnCollisionCourse": "A target's CPA/TCPA puts it on a collision course with the own ship.",
    "VesselOnGroundingCourse": "The own ship's course reaches shallow water within the look-ahead horizon.",
    "TargetDetection": "Latent: quality of target detection and tracking.",
    "ControlSystemFailure": "Latent: loss of steering or propulsion.",
    "Encounter": "Intermediate: severity of the traffic encounter.",
    "GroundingExposure": "Intermediate: exposure to grounding.",
    "Collision": "Hazardous event: collision with a target.",
    "Grounding": "Hazardous event: grounding.",
}


def _rows(name: str) -> np.ndarray:
    """pgmpy layout: (n_states, n_parent_configs)."""
    return np.array(COLUMNS[name], dtype=np.float64).T


def build_model():
    """The default network as a pgmpy DiscreteBayesianNetwork (checked)."""
    from pgmpy.factors.discrete import TabularCPD
    from pgmpy.models import DiscreteBayesianNetwork

    edges = [(p, child) for child, parents in PARENTS.items() for p in parents]
    model = DiscreteBayesianNetwork(edges)
    model.add_nodes_from(PARENTS)
    cpds = []
    for name, parents in PARENTS.items():
        cpds.append(
            TabularCPD(
                name,
                len(STATES[name]),
                _rows(name),
                evidence=list(parents) or None,
                evidence_card=[len(STATES[p]) for p in parents] or None,
                state_names={n: list(STATES[n]) for n in (name, *parents)},
            )
        )
    model.add_cpds(*cpds)
    model.check_model()
    return model


def _fmt(x: float) -> str:
    # repr round-trips float64 exactly, so the files hold the same numbers as the model.
    return repr(float(x))


def _column_major(name: str) -> list[float]:
    # Both XMLBIF and XDSL list, per parent configuration, all child states.
    return [v for column in COLUMNS[name] for v in column]


def xmlbif_text() -> str:
    bif = ET.Element("BIF", VERSION="0.3")
    net = ET.SubElement(bif, "NETWORK")
    ET.SubElement(net, "NAME").text = NETWORK_NAME
    ET.SubElement(net, "PROPERTY").text = "generator = asv_autonomy/risk/data/build_default_network.py"
    for name in PARENTS:
        var = ET.SubElement(net, "VARIABLE", TYPE="nature")
        ET.SubElement(var, "NAME").text = name
        for state in STATES[name]:
            ET.SubElement(var, "OUTCOME").text = state
        if name in THRESHOLDS:
            ET.SubElement(var, "PROPERTY").text = "thresholds = " + ", ".join(_fmt(t) for t in THRESHOLDS[name])
        if name in POSITIVE_STATE:
            ET.SubElement(var, "PROPERTY").text = "positive_state = " + POSITIVE_STATE[name]
    for name, parents in PARENTS.items():
        definition = ET.SubElement(net, "DEFINITION")
        ET.SubElement(definition, "FOR").text = name
        for p in parents:
            ET.SubElement(definition, "GIVEN").text = p
        ET.SubElement(definition, "TABLE").text = " ".join(_fmt(v) for v in _column_major(name))
    ET.indent(bif)
    header = (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        "<!-- Default asv-autonomy navigation-risk BBN. Generated by build_default_network.py;\n"
        "     edit that script (it documents every number) and re-run it, not this file. -->\n"
    )
    return header + ET.tostring(bif, encoding="unicode") + "\n"


# GeNIe canvas layout: evidence on top, latent nodes and intermediates in the
# middle, events at the bottom (purely cosmetic).
_POSITIONS = {
    "DistanceToShore": (40, 40), "Depth": (180, 40), "VesselOnGroundingCourse": (320, 40),
    "DCPA": (480, 40), "TargetOnCollisionCourse": (620, 40),
    "GroundingExposure": (180, 160), "ControlSystemFailure": (400, 160), "Encounter": (560, 160),
    "TargetDetection": (720, 160), "Grounding": (260, 280), "Collision": (560, 280),
}


def xdsl_text() -> str:
    smile = ET.Element("smile", version="1.0", id=NETWORK_NAME, numsamples="10000", discsamples="10000")
    nodes = ET.SubElement(smile, "nodes")
    for name, parents in PARENTS.items():
        cpt = ET.SubElement(nodes, "cpt", id=name)
        for state in STATES[name]:
            ET.SubElement(cpt, "state", id=state)
        if parents:
            ET.SubElement(cpt, "parents").text = " ".join(parents)
        ET.SubElement(cpt, "probabilities").text = " ".join(_fmt(v) for v in _column_major(name))
    ext = ET.SubElement(smile, "extensions")
    genie = ET.SubElement(ext, "genie", version="1.0", app="asv-autonomy build_default_network.py",
                          name=NETWORK_NAME)
    for name in PARENTS:
        node = ET.SubElement(genie, "node", id=name)
        ET.SubElement(node, "name").text = name
        ET.SubElement(node, "interior", color="e5f6f7")
        ET.SubElement(node, "outline", color="000080")
        ET.SubElement(node, "font", color="000000", name="Arial", size="8")
        x, y = _POSITIONS[name]
        ET.SubElement(node, "position").text = f"{x} {y} {x + 120} {y + 48}"
        ET.SubElement(node, "comment").text = COMMENTS[name]
    ET.indent(smile)
    header = (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        "<!-- Default asv-autonomy navigation-risk BBN (GeNIe format, plain CPT nodes).\n"
        "     Thresholds are in navigation_risk.evidence.toml. Generated by build_default_network.py. -->\n"
    )
    return header + ET.tostring(smile, encoding="unicode") + "\n"


def sidecar_text() -> str:
    lines = [
        "# Evidence discretisation for navigation_risk.xdsl (GeNIe files cannot carry it).",
        "# Generated by build_default_network.py.  Thresholds in metres, ascending;",
        "# value < t0 -> first state, t0 <= value < t1 -> second state, ...",
        "",
    ]
    for name in ("DistanceToShore", "Depth", "DCPA"):
        lines += [f"[{name}]", "thresholds = [" + ", ".join(_fmt(t) for t in THRESHOLDS[name]) + "]", ""]
    for name, state in POSITIVE_STATE.items():
        lines += [f"[{name}]", f'positive_state = "{state}"', ""]
    return "\n".join(lines)


def _check_round_trip(model, path: Path) -> None:
    from pgmpy.readwrite import XDSLReader, XMLBIFReader

    reader = XMLBIFReader(str(path)) if path.suffix == ".xmlbif" else XDSLReader(str(path))
    other = reader.get_model()
    other.check_model()
    for cpd in model.get_cpds():
        got = other.get_cpds(cpd.variable)
        if list(got.variables) != list(cpd.variables) or got.state_names != cpd.state_names:
            raise AssertionError(f"{path.name}: {cpd.variable} structure differs after round trip")
        if not np.array_equal(got.get_values(), cpd.get_values()):
            raise AssertionError(f"{path.name}: {cpd.variable} CPT differs after round trip")


def _check_columns() -> None:
    for name, columns in COLUMNS.items():
        n_configs = math.prod(len(STATES[p]) for p in PARENTS[name])
        if len(columns) != n_configs:
            raise AssertionError(f"{name}: {len(columns)} columns, expected {n_configs}")
        for column in columns:
            if len(column) != len(STATES[name]) or abs(sum(column) - 1.0) > 1e-12 or min(column) < 0:
                raise AssertionError(f"{name}: bad column {column}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent, help="output directory")
    args = parser.parse_args(argv)
    _check_columns()
    model = build_model()
    args.out.mkdir(parents=True, exist_ok=True)
    outputs = {
        f"{NETWORK_NAME}.xmlbif": xmlbif_text(),
        f"{NETWORK_NAME}.xdsl": xdsl_text(),
        f"{NETWORK_NAME}.evidence.toml": sidecar_text(),
    }
    for file_name, text in outputs.items():
        (args.out / file_name).write_text(text, encoding="utf-8")
    _check_round_trip(model, args.out / f"{NETWORK_NAME}.xmlbif")
    _check_round_trip(model, args.out / f"{NETWORK_NAME}.xdsl")
    sys.stdout.write(f"wrote {', '.join(outputs)} to {args.out}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
