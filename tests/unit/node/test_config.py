"""Node config: shipped default is loopback-only; every error names its field."""

import pytest

from asv_autonomy.node.config import ConfigError, load_config, parse_config


def test_default_config_is_loopback_with_scouting_and_gossip_off():
    c = load_config()
    z = c.zenoh_json5()
    assert z["scouting/multicast/enabled"] is False and z["scouting/gossip/enabled"] is False
    assert all("127.0.0.1" in ep for ep in z["listen/endpoints"] + z["connect/endpoints"])
    assert not any("0.0.0.0" in ep for ep in z["listen/endpoints"])
    assert c.mavlink is None and c.time_source == "wall"


def test_empty_config_gives_defaults():
    c = parse_config({})
    assert c.vessel_id == "asv1" and c.replan.period_s == 1.0


@pytest.mark.parametrize("data,field", [
    ({"node": {"vesel_id": "x"}}, "node.vesel_id"),
    ({"node": {"vessel_id": "a/b"}}, "node.vessel_id"),
    ({"node": {"time_source": "gps"}}, "node.time_source"),
    ({"node": {"time_rate": 0}}, "node.time_rate"),
    ({"replan": {"period_s": -1.0}}, "replan.period_s"),
    ({"replan": {"period_s": "fast"}}, "replan.period_s"),
    ({"replan": {"seed": 1.5}}, "replan.seed"),
    ({"replan": {"executor": "gpu"}}, "replan.executor"),
    ({"replan": {"late_factor": 0.5}}, "replan.late_factor"),
    ({"ingest": {"max_speed_mps": float("nan")}}, "ingest.max_speed_mps"),
    ({"ingest": {"max_payload_bytes": 10}}, "ingest.max_payload_bytes"),
    ({"zenoh": {"mode": "router2"}}, "zenoh.mode"),
    ({"zenoh": {"mode": "client"}}, "zenoh.connect"),
    ({"zenoh": {"listen": ["nonsense"]}}, "zenoh.listen[0]"),
    ({"zenoh": {"lease_ms": 5}}, "zenoh.lease_ms"),
    ({"goal": {"source": "config"}}, "goal.waypoints_enu_m"),
    ({"goal": {"source": "config", "waypoints_wgs84": [[91.0, 0.0]]}}, "goal.waypoints_wgs84[0]"),
    ({"goal": {"radius_m": "big"}}, "goal.radius_m"),
    ({"publish": {"plan_max_samples": 1}}, "publish.plan_max_samples"),
    ({"mavlink": 3}, "mavlink"),
    ({"bogus": {}}, "bogus"),
])
def test_errors_name_the_field(data, field):
    with pytest.raises(ConfigError) as ei:
        parse_config(data, "t.toml")
    assert str(ei.value).startswith(f"t.toml: {field}:"), str(ei.value)


def test_mavlink_section_passes_through_untouched():
    c = parse_config({"mavlink": {"url": "udpout:127.0.0.1:14550", "anything": [1, 2]}})
    assert c.mavlink == {"url": "udpout:127.0.0.1:14550", "anything": [1, 2]}


def test_load_config_file_errors(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[node\n")
    with pytest.raises(ConfigError, match="bad.toml: not valid TOML"):
        load_config(p)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.toml")
    p.write_text('[node]\nvessel_id = "boat7"\ntime_source = "messages"\ntime_rate = 4\n')
    c = load_config(p)
    assert (c.vessel_id, c.time_source, c.time_rate) == ("boat7", "messages", 4.0)


def test_planner_section_is_validated_by_planner_settings():
    from asv_autonomy.node.config import validate_planner_section
    pytest.importorskip("asv_autonomy.planning.settings")
    with pytest.raises(ConfigError, match="planner.alpha"):
        validate_planner_section(parse_config({"planner": {"alpha": 2.0}}, "t.toml"))
    from asv_autonomy.node.config import planner_settings
    with pytest.raises(ConfigError, match="replan.urgent_planner: planner.bogus"):
        planner_settings(parse_config({"replan": {"urgent_planner": {"bogus": 1}}}, "t.toml"))
    normal, urgent = planner_settings(load_config())
    assert urgent.time_budget_s < normal.time_budget_s


def test_run_check_config_cli(tmp_path):
    import subprocess
    import sys
    good = tmp_path / "good.toml"
    good.write_text('[node]\nvessel_id = "b1"\nscenario = "harbour"\n')
    bad = tmp_path / "bad.toml"
    bad.write_text('[replan]\nperiod_s = -1\n')
    r = subprocess.run([sys.executable, "-m", "asv_autonomy", "run", "--config", str(good), "--check-config"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([sys.executable, "-m", "asv_autonomy", "run", "--config", str(bad), "--check-config"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "replan.period_s" in r.stderr


def test_shipped_boat_example_is_valid_and_loopback_free_of_wildcards():
    from importlib import resources
    from asv_autonomy.node.config import validate_planner_section
    c = load_config(resources.files("asv_autonomy.configs").joinpath("node_boat.toml"))
    assert c.zenoh.mode == "client" and c.mavlink["url"].startswith("tcp:")
    assert not any("0.0.0.0" in ep for ep in c.zenoh.listen + c.zenoh.connect)
    assert c.goal.source == "none"
    validate_planner_section(c)


def test_the_as_sailed_check_is_an_option_off_by_default():
    for removed in ("check_as_sailed", "max_give_way_s"):     # measured as no better: gone, and said so
        with pytest.raises(ConfigError, match=f"replan.{removed}: removed.*decisions/006"):
            parse_config({"replan": {removed: True}})
