"""Service flags generated from settings models: types, choices, booleans, lists, nested
prefixes, layering over the config file, help text, and every service's ``rgs run --help``."""

from __future__ import annotations

import argparse
import importlib
import inspect
import subprocess
import sys
from typing import Literal

import pytest
from pydantic import BaseModel, ConfigDict, Field

from common.cli import (
    _extra,
    _nested_model,
    _on_cli,
    add_settings_arguments,
    bus_flags,
    settings_flags,
    settings_from_args,
)
from services.cli import SERVICES


class Inner(BaseModel):
    model_config = ConfigDict(extra="forbid")
    vad: str = Field("webrtc", description="voice activity backend")
    gate_db: float = Field(6.0, description="opening threshold above the noise floor, in dB")
    enabled: bool = Field(True, description="listen at all", json_schema_extra={"flag": "--listening"})


class Demo(BaseModel):
    model_config = ConfigDict(extra="forbid")
    count: int = Field(3, description="how many, a count")
    rate_hz: float = Field(10.0, description="how often, in Hz")
    name: str | None = Field(None, description="a name; unset: none")
    speed: Literal["fast", "slow"] = Field("fast", description="how to run")
    loop: bool = Field(False, description="start again at the end")
    words: list[str] = Field(default_factory=list, description="words to favour")
    ids: list[int] = Field(default_factory=lambda: [1, 2], description="servo ids")
    share: float = Field(0.5, description="share of frames, 0-1 (50% by default)")
    wait_s: float = Field(0.0, description="wait for subscribers, in s", json_schema_extra={"flag": "--wait"})
    secret: str | None = Field(None, description="never on a command line", json_schema_extra={"cli": False})
    inner: Inner = Field(default_factory=Inner, description="the nested part")


def parser(**kw) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="demo", parents=[bus_flags()])
    add_settings_arguments(p, Demo, title="demo", **kw)
    return p


def parse(*argv: str, **kw) -> argparse.Namespace:
    return parser(**kw).parse_args(list(argv))


def test_types_choices_booleans_and_lists():
    args = parse(
        "--count", "5", "--rate-hz", "2.5", "--name", "x", "--speed", "slow", "--loop",
        "--words", "red cup,blue box", "--words", "lamp", "--ids", "3", "--wait", "1.5",
    )  # fmt: skip
    assert settings_flags(args, Demo) == {
        "count": 5,
        "rate_hz": 2.5,
        "name": "x",
        "speed": "slow",
        "loop": True,
        "words": ["red cup", "blue box", "lamp"],
        "ids": [3],
        "wait_s": 1.5,
    }
    assert settings_flags(parse("--no-loop"), Demo) == {"loop": False}
    for bad in (["--speed", "medium"], ["--count", "many"], ["--ids", "1,x"], ["--secret", "s"]):
        with pytest.raises(SystemExit):
            parse(*bad)


def test_nested_models_get_prefixed_flags_and_a_nested_dict():
    args = parse("--inner-vad", "silero", "--inner-gate-db", "3", "--no-listening")
    assert getattr(args, "inner.vad") == "silero"
    assert settings_flags(args, Demo) == {"inner": {"vad": "silero", "gate_db": 3.0, "enabled": False}}
    assert settings_flags(parse("--listening"), Demo) == {"inner": {"enabled": True}}


def test_defaults_are_absent_unless_given():
    args = parse()
    assert settings_flags(args, Demo) == {}
    dests = {k: v for k, v in vars(args).items() if k not in ("robot", "connect", "listen", "mode", "config")}
    assert all(v is None for v in dests.values()), dests
    assert not hasattr(args, "secret")


def test_run_time_choices_and_include():
    with pytest.raises(SystemExit):
        parse("--name", "z", choices={"name": ["x", "y"]})
    assert settings_flags(parse("--name", "y", choices={"name": ["x", "y"]}), Demo) == {"name": "y"}
    p = argparse.ArgumentParser()
    add_settings_arguments(p, Demo, include=("count",))
    assert settings_flags(p.parse_args(["--count", "1"]), Demo) == {"count": 1}
    with pytest.raises(SystemExit):
        p.parse_args(["--rate-hz", "1"])


def test_layering_file_survives_absent_flags_and_flags_win(tmp_path):
    config = tmp_path / "rgs.yaml"
    config.write_text("demo: {count: 7, rate_hz: 4.0, inner: {vad: silero, gate_db: 9.0}}\n")
    s = settings_from_args(Demo, "demo", parse("--config", str(config)), env={})
    assert (s.count, s.rate_hz, s.inner.vad, s.inner.gate_db) == (7, 4.0, "silero", 9.0)
    s = settings_from_args(Demo, "demo", parse("--config", str(config), "--count", "1", "--inner-gate-db", "2"), env={})
    assert (s.count, s.rate_hz, s.inner.vad, s.inner.gate_db) == (1, 4.0, "silero", 2.0)
    env = {"RGS_DEMO_COUNT": "8", "RGS_DEMO_INNER": '{"vad": "energy"}'}
    s = settings_from_args(Demo, "demo", parse("--config", str(config), "--inner-gate-db", "2"), env=env)
    assert (s.count, s.inner.vad, s.inner.gate_db) == (8, "energy", 2.0)  # env over file, flags over env
    s = settings_from_args(Demo, "demo", parse("--config", str(config), "--count", "2"), env=env)
    assert s.count == 2


def test_help_shows_the_description_and_the_default_once():
    text = parser().format_help()
    flat = " ".join(text.split())
    assert "how often, in Hz (default: 10.0)" in flat
    assert "start again at the end (default: off)" in flat
    assert "servo ids (default: 1,2)" in flat
    assert "(50% by default) (default: 0.5)" in flat  # a % in a description is not a format
    assert "{fast,slow}" in flat and "--no-loop" in flat and "--inner-vad" in flat and "--no-listening" in flat
    assert "a name; unset: none" in flat and "a name; unset: none (default" not in flat
    assert "--secret" not in flat and "demo.inner" in flat


def test_a_field_without_a_flag_form_is_a_clear_error():
    class Odd(BaseModel):
        table: dict[str, float] = Field(default_factory=dict, description="per-cue weights")

    with pytest.raises(TypeError, match="Odd.table"):
        add_settings_arguments(argparse.ArgumentParser(), Odd)


def _flags_of(model: type[BaseModel], prefix: str = "") -> list[tuple[str, str]]:
    """(field path, expected flag) of every field on the command line."""
    out = []
    for name, field in model.model_fields.items():
        if not _on_cli(field):
            continue
        nested = _nested_model(field.annotation)
        if nested is not None:
            out += _flags_of(nested, f"{prefix}{name}-")
        else:
            out.append((f"{prefix}{name}", _extra(field).get("flag") or f"--{prefix}{name}".replace("_", "-")))
    return out


def _fields_of(model: type[BaseModel], prefix: str = ""):
    """(path, field) of every field, nested ones included unless the nest is off the command line."""
    for name, field in model.model_fields.items():
        yield f"{prefix}{name}", field
        nested = _nested_model(field.annotation)
        if nested is not None and _on_cli(field):
            yield from _fields_of(nested, f"{prefix}{name}.")


@pytest.mark.parametrize("service", sorted(SERVICES))
def test_every_settings_field_is_described(service):
    settings = importlib.import_module(f"services.{service}.settings").Settings
    missing = [path for path, field in _fields_of(settings) if not field.description]
    assert not missing, f"{service}: fields without a description: {missing}"


@pytest.mark.parametrize("service", sorted(SERVICES))
def test_rgs_run_help_lists_a_flag_per_settings_field(service):
    result = subprocess.run(
        [sys.executable, "-m", "services", "run", service, "--help"], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
    settings = importlib.import_module(f"services.{service}.settings").Settings
    words = set(result.stdout.replace(",", " ").split())
    missing = [(path, flag) for path, flag in _flags_of(settings) if flag not in words]
    assert not missing, f"rgs run {service} --help lacks {missing}"
    assert "(default: (default" not in result.stdout


@pytest.mark.parametrize("service", sorted(SERVICES))
def test_service_module_shape(service):
    module = importlib.import_module(SERVICES[service])
    assert callable(module.add_arguments) and callable(module.serve) and callable(module.main)
    assert list(inspect.signature(module.serve).parameters)[:2] == ["node", "settings"]
    p = argparse.ArgumentParser(parents=[bus_flags()])
    module.add_arguments(p)
    args = p.parse_args([])
    settings = importlib.import_module(f"services.{service}.settings").Settings
    assert settings_flags(args, settings) == {}
