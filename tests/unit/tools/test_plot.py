"""`asv-autonomy plot`: scenario, plan files (wire and plan-command formats), recordings."""

from __future__ import annotations

import json
from argparse import Namespace

import numpy as np
import pytest
from matplotlib import image as mpimg

from asv_autonomy_tools.experiments import plot
from asv_autonomy.monitor.record import Recorder
from asv_autonomy.monitor.synthetic import SyntheticVessel
from asv_autonomy.interfaces import keys, wire
from asv_autonomy.scenario import load_scenario


def args(source, out, **kw):
    base = dict(source=str(source), out=str(out), scenario=None, risk=None, layer="hazard", vessel=None, at=None,
                alpha=None, seed=0, tree=False, dpi=60)
    base.update(kw)
    return Namespace(**base)


def check_outputs(prefix):
    png, svg = prefix.with_name(prefix.name + ".png"), prefix.with_name(prefix.name + ".svg")
    img = mpimg.imread(png)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
    assert np.ptp(img[..., :3]) > 0.5                      # not a blank canvas
    text = svg.read_text()
    assert text.lstrip().startswith("<?xml") and "<svg" in text
    return text


@pytest.fixture(scope="module")
def harbour():
    return load_scenario("harbour")


@pytest.fixture(scope="module")
def planned(harbour):
    return plot.state_from_scenario(harbour, alpha=0.5, seed=1, keep_tree=True)


def test_plan_conversion_is_wire_valid(harbour, planned):
    state, p = planned
    msg = plot.plan_to_msg(p, harbour.datum, "asv1")
    back = wire.decode_plan(wire.encode(msg))
    assert len(back.hazard_along) == len(back.trajectory.lat_deg) == len(p.trajectory)
    assert back.length_m == pytest.approx(p.length_m)
    snap = state.snapshot()
    sm = np.asarray(snap["plan/asv1"]["plan"]["smoothed"])
    assert sm[0] == pytest.approx([harbour.start.east_m, harbour.start.north_m], abs=0.05)
    assert np.hypot(*(sm[-1] - [harbour.goal.east_m, harbour.goal.north_m])) <= harbour.goal.radius_m + 0.05
    assert snap["risk/asv1"]["risk"]["max"]["hazard"] > 0.1
    assert snap["live"]["vessels"]["asv1"]["targets"][0]["id"] == "257000001"


def test_scenario_figure_with_tree(tmp_path):
    out = tmp_path / "fig" / "harbour"
    assert plot.main(args("harbour", out, tree=True, alpha=0.5, seed=1)) == 0
    svg = check_outputs(out)
    assert "RA-RRT* tree" in svg and "harbour: α=0.50 seed=1" in svg and "hazard h = P(collision)" in svg


def test_plan_files_both_formats(tmp_path, harbour, planned):
    from asv_autonomy_tools.export import plan_to_dict
    state, p = planned
    wire_plan = tmp_path / "plan_v1.json"
    wire_plan.write_bytes(wire.encode(plot.plan_to_msg(p, harbour.datum, "asv1")))
    risk = tmp_path / "risk_v1.json"
    risk.write_bytes(wire.encode(SyntheticVessel(harbour).risk_map(0.0)))
    out = tmp_path / "a"
    assert plot.main(args(wire_plan, out, scenario="harbour", risk=str(risk), layer="p_grounding")) == 0
    svg = check_outputs(out)
    assert f"plan {p.plan_id}" in svg and "P(grounding)" in svg and "Holmen" in svg
    doc = tmp_path / "plan.json"                 # what `asv-autonomy plan` writes
    doc.write_text(json.dumps(plan_to_dict(p, harbour.datum, scenario="harbour", seed=1)))
    out = tmp_path / "b"
    assert plot.main(args(doc, out)) == 0
    svg = check_outputs(out)
    assert f"plan {p.plan_id}" in svg and "Holmen" in svg     # chart found from the file's scenario name
    st = plot.state_from_files(doc)
    sm = np.asarray(st.snapshot()["plan/asv1"]["plan"]["smoothed"])
    assert sm[0] == pytest.approx([harbour.start.east_m, harbour.start.north_m], abs=0.05)


def test_recording_figure_at_a_time(tmp_path, harbour):
    sv = SyntheticVessel(harbour)
    clock = [0.0]
    path = tmp_path / "run.jsonl.gz"
    rec = Recorder(path, clock=lambda: clock[0], wall=lambda: sv.t0_utc_s + clock[0])
    rec.tap("alive", keys.alive("asv1", "node"), "put", None, None)
    for t in range(0, 31, 2):
        clock[0] = float(t)
        for k, pl, e in sv.samples(float(t), risk=t % 10 == 0):
            rec.tap("data", k, "put", pl, e)
    rec.close()
    state, at = plot.state_from_recording(path, harbour, at_s=15.0)
    snap = state.snapshot()
    assert at == 15.0 and snap["plan/asv1"]["plan"]["plan_id"] == "plan-0001"
    assert len(snap["live"]["vessels"]["asv1"]["trail"]) == 8            # samples at 0, 2, ..., 14 s
    out = tmp_path / "rec"
    assert plot.main(args(path, out, scenario="harbour", at=15.0)) == 0
    svg = check_outputs(out)
    assert "plan plan-0001" in svg and "previous plan" in svg and "t = 15.0 s" in svg
    out_end = tmp_path / "rec_end"
    assert plot.main(args(path, out_end, scenario="harbour")) == 0
    assert "plan plan-0003" in check_outputs(out_end)


def test_a_demo_recording_is_drawn_at_a_simulated_time(tmp_path, harbour, capsys):
    """--sim-at T: the moment T simulated seconds into the demo run (the node log's t=), from the
    header's clock epoch and speed-up; a recording that cannot say is a clean error."""
    sv = SyntheticVessel(harbour)
    clock = [0.0]
    path = tmp_path / "demo.jsonl.gz"
    epoch = sv.t0_utc_s - 1.0           # the demo's clock started 1 s before the recording
    rec = Recorder(path, clock=lambda: clock[0], wall=lambda: sv.t0_utc_s + clock[0],
                   meta={"scenario": "harbour", "vessel_id": "asv1", "speedup": 4.0, "clock_epoch_utc_s": epoch})
    for t in range(0, 31, 2):
        clock[0] = float(t)
        for k, pl, e in sv.samples(float(t), risk=t % 10 == 0):
            rec.tap("data", k, "put", pl, e)
    rec.close()
    out = tmp_path / "sim"
    assert plot.main(args(path, out, sim_at=58.0)) == 0
    svg = check_outputs(out)
    # simulated 58 s = wall epoch + 14.5 s = 13.5 s into the recording
    assert "t = 13.5 s (simulated 58.0 s)" in svg
    state, _ = plot.state_from_recording(path, harbour, at_s=13.5)
    assert len(state.snapshot()["live"]["vessels"]["asv1"]["trail"]) == 7     # samples at 0 .. 12 s
    bare = tmp_path / "bare.jsonl"
    r2 = Recorder(bare, meta={"scenario": "harbour"})
    r2.close()
    assert plot.main(args(bare, tmp_path / "b", sim_at=10.0)) == 2
    assert "speed-up" in capsys.readouterr().err


def test_a_recording_that_names_its_scenario_is_drawn_with_the_chart(tmp_path, harbour):
    sv = SyntheticVessel(harbour)
    clock = [0.0]
    path = tmp_path / "named.jsonl"
    rec = Recorder(path, clock=lambda: clock[0], wall=lambda: sv.t0_utc_s + clock[0], meta={"scenario": "harbour"})
    for t in range(0, 11, 2):
        clock[0] = float(t)
        for k, pl, e in sv.samples(float(t), risk=t == 0):
            rec.tap("data", k, "put", pl, e)
    rec.close()
    out = tmp_path / "named"
    assert plot.main(args(path, out)) == 0            # no --scenario: the header names it
    assert "Holmen" in check_outputs(out)             # land from the harbour chart is drawn
    # a header naming a scenario that cannot be loaded: drawn without a chart, not an error
    lines = path.read_text().splitlines()
    lines[0] = lines[0].replace('"harbour"', '"/nonexistent/scene.toml"')
    path.write_text("\n".join(lines) + "\n")
    assert plot.main(args(path, tmp_path / "unnamed")) == 0
    assert "Holmen" not in check_outputs(tmp_path / "unnamed")


def test_errors_are_reported_not_raised(tmp_path, capsys):
    assert plot.main(args(tmp_path / "missing.jsonl", tmp_path / "x")) == 2
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"format": "something else"}\n')
    assert plot.main(args(bad, tmp_path / "x")) == 2
    notplan = tmp_path / "p.json"
    notplan.write_text(json.dumps({"schema": "asv.status/v1"}))
    assert plot.main(args(notplan, tmp_path / "x")) == 2
    assert plot.main(args(tmp_path / "thing.txt", tmp_path / "x")) == 2
    err = capsys.readouterr().err
    assert "not an asv-autonomy-recording file" in err and "wrong_schema" in err
    assert not (tmp_path / "x.png").exists()
