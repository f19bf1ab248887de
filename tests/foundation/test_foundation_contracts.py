"""Keys, layered config, robot model and scenario validation."""

from __future__ import annotations

import textwrap

import pytest
import zenoh

from common.config import BusConfig, load_settings, read_config_file
from common.errors import ConfigError, KeyError_, RobotModelError
from common.keys import TOPICS, Keys
from common.robot import JOINTS, load_robot
from common.scenario import load_scenario, parse_scenario


# --------------------------------------------------------------------------- keys
def test_every_key_is_a_valid_key_expression_under_the_robot():
    keys = Keys("head")
    built = [keys.topic(t) for t in TOPICS] + [keys.health("motion"), keys.health_all, keys.everything]
    for k in built:
        assert str(zenoh.KeyExpr(k)) == k
        assert k.startswith("rgs/head/")


def test_two_robots_never_intersect():
    a, b = Keys("alpha"), Keys("beta")
    for t in TOPICS:
        assert not zenoh.KeyExpr(a.topic(t)).intersects(zenoh.KeyExpr(b.everything))
        assert zenoh.KeyExpr(a.topic(t)).intersects(zenoh.KeyExpr(a.everything))


@pytest.mark.parametrize("bad", ["", "a/b", "*", "he ad", "x**"])
def test_bad_robot_names_rejected(bad):
    with pytest.raises(KeyError_):
        Keys(bad)


# --------------------------------------------------------------------------- config
def test_layering_file_then_env_then_flags(tmp_path):
    f = tmp_path / "rgs.yaml"
    f.write_text("bus: {robot: filebot, connect: [tcp/127.0.0.1:1000], mode: peer}\n")
    data = read_config_file(f)
    env = {"RGS_ROBOT": "envbot", "RGS_CONNECT": "tcp/127.0.0.1:2000,tcp/127.0.0.1:2001"}
    cfg = load_settings(BusConfig, "bus", data, {"robot": None}, env)
    assert cfg.robot == "envbot" and cfg.mode == "peer"
    assert cfg.connect == ["tcp/127.0.0.1:2000", "tcp/127.0.0.1:2001"]
    cfg = load_settings(BusConfig, "bus", data, {"robot": "flagbot"}, env)
    assert cfg.robot == "flagbot"


def test_defaults_keep_multicast_off():
    assert BusConfig().multicast_scouting is False


def test_bad_config_names_the_field(tmp_path):
    with pytest.raises(ConfigError, match="field 'mode'"):
        load_settings(BusConfig, "bus", {"bus": {"mode": "teleport"}}, {}, {})
    f = tmp_path / "bad.yaml"
    f.write_text("bus: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        read_config_file(f)
    with pytest.raises(ConfigError, match="does not exist"):
        read_config_file(tmp_path / "missing.yaml")


# --------------------------------------------------------------------------- robot model
def test_default_robot_is_valid():
    robot = load_robot("head")
    assert set(robot.joints) == set(JOINTS)
    eye, head = robot.rest_pose()
    for name, value in zip(JOINTS, (*eye, *head)):
        lo, hi = robot.limits_rad(name)
        assert lo <= value <= hi
    servo = robot.joints["head_yaw"].servo
    assert servo.to_rad(servo.to_ticks(0.5)) == pytest.approx(0.5, abs=2e-3)
    _, _, clamped = robot.clamp((3.0, 0.0), (0.0, 0.0, 0.0))
    assert clamped == ["eye_yaw"]


def test_bad_robot_file_names_the_field(tmp_path):
    text = (load_robot.__globals__["ROBOTS_DIR"] / "head.yaml").read_text()
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("min_deg: -70", "min_deg: 90"))
    with pytest.raises(RobotModelError, match="joints.head_yaw"):
        load_robot(str(bad))
    with pytest.raises(RobotModelError, match="unknown robot"):
        load_robot("nosuchrobot")


# --------------------------------------------------------------------------- scenarios
SCENARIO = textwrap.dedent(
    """
    name: h1-point-cup-01
    regularity: H1
    cycles: 8
    people:
      - {id: alice, head: [1.2, 0.3, 0.15], present_from: 0, present_until: null}
      - {id: bob, head: [1.0, -0.4, 0.1], present_from: 2}
    objects:
      - {id: cup, label: red cup, position: [0.6, -0.2, -0.25]}
    events:
      - {cycle: 3, actor: alice, action: point, target: cup}
      - {cycle: 3, actor: alice, action: speak, text: "look at the red cup", duration: 2}
      - {cycle: 6, actor: bob, action: leave}
    expect: {t0: 3, target: cup}
    """
)


def test_scenario_loads_and_answers_queries(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text(SCENARIO)
    s = load_scenario(p)
    assert s.presence("bob") == (2, 6)
    assert not s.present("bob", 1) and s.present("bob", 2) and not s.present("bob", 6)
    assert [e.action for e in s.active_events(4)] == ["speak"]
    assert s.position_of("cup") == (0.6, -0.2, -0.25)


@pytest.mark.parametrize(
    "change, field",
    [
        (("target: cup}", "target: mug}"), "events.0.target"),
        (("actor: bob, action: leave", "actor: carol, action: leave"), "events.2.actor"),
        (('text: "look at the red cup"', 'text: ""'), "events.1.text"),
        (("expect: {t0: 3", "expect: {t0: 9"), "expect.t0"),
        (("action: point", "action: dance"), "events.0.action"),
    ],
)
def test_bad_scenario_names_the_field(change, field):
    import yaml

    data = yaml.safe_load(SCENARIO.replace(*change))
    with pytest.raises(ConfigError) as info:
        parse_scenario(data, "case.yaml")
    message = str(info.value)
    assert "case.yaml" in message
    assert field.split(".")[-1] in message
