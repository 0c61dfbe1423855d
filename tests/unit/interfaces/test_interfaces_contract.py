"""interfaces/ is the contract: schema files == generated from wire specs, types == specs, keys == table."""

import json
import re
from dataclasses import MISSING, fields

import jsonschema
import pytest

from asv_autonomy.interfaces import keys, wire
from repo_paths import REPO

ROOT = REPO
SCHEMAS = ROOT / "interfaces" / "schemas"


@pytest.mark.parametrize("name", list(wire.SPECS))
def test_schema_file_equals_generated(name):
    on_disk = json.loads((SCHEMAS / wire.schema_filename(name)).read_text())
    assert on_disk == wire.json_schema(name), "regenerate: python -m asv_autonomy.interfaces.wire --write-schemas interfaces/schemas"
    jsonschema.Draft202012Validator.check_schema(on_disk)


def test_no_stray_schema_files():
    assert sorted(p.name for p in SCHEMAS.glob("*.json")) == sorted(wire.schema_filename(n) for n in wire.SPECS)


@pytest.mark.parametrize("name", list(wire.SPECS))
def test_dataclass_fields_match_spec(name):
    cls = wire.TYPES[name]
    spec = {f.name: f for f in wire.SPECS[name]}
    dc = {f.name: f for f in fields(cls)}
    assert set(dc) == set(spec)
    # schema/frame have defaults in Python for convenience but are required on the wire
    for n, f in spec.items():
        if n in ("schema", "frame", "action", "vehicle"):
            continue
        has_default = dc[n].default is not MISSING or dc[n].default_factory is not MISSING
        if f.required and not f.nullable:
            assert not has_default, f"{name}.{n} is required on the wire but optional in Python"
        if not f.required:
            assert has_default, f"{name}.{n} is optional on the wire but required in Python"
    assert dc["schema"].default == name


def test_nested_types_match_spec():
    assert [f.name for f in fields(wire.TrajectoryMsg)] == [f.name for f in wire.TRAJECTORY]
    assert [f.name for f in fields(wire.Waypoint)] == [f.name for f in wire.WAYPOINT]


def test_key_table_in_interfaces_matches_code():
    text = (ROOT / "interfaces" / "keys.md").read_text()
    rows = re.findall(r"^\| `([^`]+)` \| ([^|]+) \| ([^|]+) \| ([^|]+) \|$", text, re.M)
    table = {r[0]: tuple(c.strip() for c in r[1:]) for r in rows}
    assert table == {v[0]: v[1:] for v in keys.TABLE.values()}


def test_key_builders_follow_the_table():
    v = "boat-1"
    assert keys.ownship_state(v) == "asv/@v1/boat-1/ownship/state"
    assert keys.ais_track(v, 257000001) == "asv/@v1/boat-1/tracks/ais/257000001"
    assert keys.radar_track(v, "r7") == "asv/@v1/boat-1/tracks/radar/r7"
    assert keys.plan(v) == "asv/@v1/boat-1/plan"
    assert keys.plan_current(v) == "asv/@v1/boat-1/plan/current"
    assert keys.risk_map(v) == "asv/@v1/boat-1/risk/map"
    assert keys.status(v) == "asv/@v1/boat-1/status"
    assert keys.alive(v, "node") == "asv/@v1/boat-1/alive/node"
    assert keys.goal_set(v) == "asv/@v1/boat-1/goal/set"
    assert keys.ais_nmea(v) == "asv/@v1/boat-1/ais/nmea"


@pytest.mark.parametrize("bad", ["", "a/b", "*", "**", "x$y", "@v2", "a b", "x" * 65, "q?"])
def test_key_chunks_are_checked(bad):
    with pytest.raises(ValueError):
        keys.radar_track("boat", bad)


EXAMPLES = ROOT / "interfaces" / "examples"


@pytest.mark.parametrize("short", list(wire.NAMES))
def test_examples_validate_and_decode(short):
    obj = json.loads((EXAMPLES / f"{short}.json").read_text())
    schema = wire.NAMES[short]
    jsonschema.Draft202012Validator(json.loads((SCHEMAS / wire.schema_filename(schema)).read_text())).validate(obj)
    msg = wire.DECODERS[schema](json.dumps(obj))
    assert wire.to_dict(msg) == obj


def test_nmea_example_decodes():
    from asv_autonomy.feeds.ais import AisDecoder
    dec = AisDecoder()
    out = dec.feed_and_use((EXAMPLES / "ais_nmea.txt").read_text(), 0.0)
    assert not dec.ledger.rejected and dec.ledger.accepted == dec.ledger.lines
    kinds = sorted(type(d.update).__name__ for d in out)
    assert kinds == ["AisPosition", "AisPosition", "AisPosition", "AisStatic"]
    tagged = [d for d in out if d.tag is not None]
    assert tagged and tagged[0].tag.time_utc_s == 1765500000.0 and tagged[0].tag.source == "r003669945"
