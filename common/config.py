"""Layered configuration: file → environment → flags, into one pydantic model per service.

The file is YAML with one section per service plus ``bus`` (the Zenoh session)::

    bus: {robot: head, mode: client, connect: [tcp/192.168.1.20:7447]}
    actuator: {backend: feetech, port: /dev/ttyUSB0}

Environment variables override the file: ``RGS_<FIELD>`` for the bus section
(``RGS_CONNECT=tcp/127.0.0.1:7447``, ``RGS_ROBOT=head``) and ``RGS_<SECTION>_<FIELD>`` for a
service (``RGS_ACTUATOR_BACKEND=sim``). Lists are comma-separated. Flags override both.
The file is ``--config FILE`` or ``$RGS_CONFIG``. The environment is read when a config is
loaded, never at import time.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from common.errors import ConfigError, describe_validation
from common.keys import DEFAULT_ROBOT

S = TypeVar("S", bound=BaseModel)
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


class TlsConfig(BaseModel):
    """TLS files for the Zenoh link (mTLS when ``certificate`` and ``private_key`` are set)."""

    model_config = ConfigDict(extra="forbid")
    root_ca_certificate: str
    certificate: str | None = None
    private_key: str | None = None
    enable_mtls: bool = False


class BusConfig(BaseModel):
    """How a process joins the Zenoh network."""

    model_config = ConfigDict(extra="forbid")
    robot: str = DEFAULT_ROBOT
    mode: Literal["client", "peer", "router"] = "client"
    connect: list[str] = Field(default_factory=lambda: [DEFAULT_ENDPOINT])
    listen: list[str] = Field(default_factory=list)
    multicast_scouting: bool = False
    shared_memory: bool = False
    tls: TlsConfig | None = None
    user: str | None = None
    password_file: str | None = None  # file holding the password (never the password itself)
    credentials_file: str | None = None  # router side: "user:password" per line
    zenoh_config: str | None = None  # extra Zenoh JSON5 file, applied first
    retry_ms: tuple[int, int] = (100, 500)  # reconnect period: initial, max
    # the link lease of every session, the router's included (the board router's file says 3 s
    # too): a link silent this long is closed, and the client reconnects when it is back
    lease_ms: int = Field(3000, ge=500, le=600_000)
    # batches (64 kB each) a link may queue per data priority before it drops a sample: a raw
    # 640x480 depth frame is 10 of them, and Zenoh's default of 2 dropped depth frames whenever
    # a process was starved for a moment (docs/results.md, Recording)
    tx_queue_batches: int = Field(16, ge=1, le=16)
    # message time is never trusted blindly (common/bus.py: safe_callback); 0 turns a check off
    stamp_ahead_s: float = Field(2.0, ge=0, allow_inf_nan=False)  # drop messages stamped further ahead of our clock
    stamp_age_s: float = Field(30.0, ge=0, allow_inf_nan=False)  # drop commands older (STAMP_AGE_TOPICS)
    # health beyond liveliness (common/bus.py: Health)
    heartbeat_s: float = Field(1.0, ge=0, allow_inf_nan=False)  # heartbeat period; 0: no heartbeat
    handler_stall_s: float = Field(5.0, gt=0, allow_inf_nan=False)  # a callback running longer is a stall


def read_config_file(path: str | os.PathLike[str] | None) -> dict[str, Any]:
    """The YAML config file as a dict ({} when no file is given)."""
    path = path or os.environ.get("RGS_CONFIG")
    if not path:
        return {}
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text()) or {}
    except FileNotFoundError:
        raise ConfigError(f"config file {p} does not exist") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {p} is not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"config file {p}: expected a mapping of sections")
    return data


def _parse_env(raw: str, annotation: Any) -> Any:
    """Turn an environment string into what the field expects (lists comma-separated)."""
    origin = get_origin(annotation)
    if origin in (list, tuple) or annotation in (list, tuple):
        return [part.strip() for part in raw.split(",") if part.strip()]
    if annotation is bool:
        return raw.strip().lower() in ("1", "true", "yes", "on")
    if origin is None and isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return json.loads(raw)
    if any(isinstance(a, type) and issubclass(a, BaseModel) for a in get_args(annotation)):
        return json.loads(raw)
    return raw


def env_prefix(section: str) -> str:
    return "RGS_" if section == "bus" else f"RGS_{section.upper()}_"


def _from_env(model: type[BaseModel], section: str, env: Mapping[str, str]) -> dict[str, Any]:
    prefix = env_prefix(section)
    out: dict[str, Any] = {}
    for name, field in model.model_fields.items():
        raw = env.get(prefix + name.upper())
        if raw is not None:
            try:
                out[name] = _parse_env(raw, field.annotation)
            except json.JSONDecodeError as exc:
                raise ConfigError(f"${prefix}{name.upper()}: not valid JSON ({exc})") from None
    return out


def load_settings(
    model: type[S],
    section: str,
    file_data: Mapping[str, Any] | None = None,
    flags: Mapping[str, Any] | None = None,
    env: Mapping[str, str] | None = None,
) -> S:
    """Build ``model`` from the file section, then the environment, then non-None flags."""
    values: dict[str, Any] = dict((file_data or {}).get(section) or {})
    values.update(_from_env(model, section, os.environ if env is None else env))
    values.update({k: v for k, v in (flags or {}).items() if v is not None and k in model.model_fields})
    try:
        return model.model_validate(values)
    except ValidationError as exc:
        raise ConfigError(f"config section '{section}', {describe_validation(exc)}") from None
