"""What every command line shares: the bus flags, config layered from them, the error policy,
JSON output of messages, and the entry point of ``python -m services.<name>``.

A service module (``services/<name>/node.py``) exposes ``add_arguments(parser)``,
``serve(node, settings)`` and ``main(args) -> int``; ``run_service`` runs one from its own
``__main__`` without the ``rgs`` launcher.

A service's flags are generated from its settings model (``add_settings_arguments``): one
flag per field, named after it, typed by its annotation, helped by its description and its
default. Every flag defaults to None, so only the flags given override the config file and
the environment (``settings_from_args``). A field opts out with
``json_schema_extra={"cli": False}``, keeps an established name with ``{"flag": "--name"}``
(extra names: ``{"aliases": [...]}``) and names its value with ``{"metavar": "FILE"}``;
a nested model's fields get its name as a prefix (``speech.vad`` is ``--speech-vad``).
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import sys
import types
from collections.abc import Callable, Collection, Mapping, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any, Literal, TypeVar, Union, get_args, get_origin

from pydantic import BaseModel
from pydantic.fields import FieldInfo

from common.config import BusConfig, env_prefix, load_settings, read_config_file
from common.errors import RgsError
from common.logging_setup import setup_logging
from common.process import configure_process

S = TypeVar("S", bound=BaseModel)
Parser = argparse.ArgumentParser | argparse._ArgumentGroup


def bus_flags() -> argparse.ArgumentParser:
    """Parent parser with the flags every command takes (bus, config file, log level)."""
    parent = argparse.ArgumentParser(add_help=False)
    g = parent.add_argument_group("bus")
    g.add_argument("--robot", help="robot name: keys live under rgs/<robot>/ (default head)")
    g.add_argument("--connect", action="append", metavar="EP", help="Zenoh endpoint to connect to (repeatable)")
    g.add_argument("--listen", action="append", metavar="EP", help="Zenoh endpoint to listen on (repeatable)")
    g.add_argument("--mode", choices=["client", "peer", "router"], help="Zenoh session mode (default client)")
    g.add_argument("--config", metavar="FILE", help="YAML config file (default $RGS_CONFIG)")
    g.add_argument("--log-level", default=None, help="DEBUG, INFO, WARNING (default $RGS_LOG_LEVEL or INFO)")
    return parent


def file_config(args: argparse.Namespace) -> dict[str, Any]:
    """The config file named by --config or $RGS_CONFIG ({} if none)."""
    return read_config_file(getattr(args, "config", None))


def bus_config(args: argparse.Namespace, **overrides: Any) -> BusConfig:
    """BusConfig layered file → environment → flags (→ overrides)."""
    flags = {k: getattr(args, k, None) for k in ("robot", "connect", "listen", "mode")}
    flags.update(overrides)
    return load_settings(BusConfig, "bus", file_config(args), flags)


# --------------------------------------------------------------------------- settings flags


class _ListAction(argparse.Action):
    """A list field's flag: repeatable, and each value may be a comma-separated list."""

    def __init__(self, *args: Any, item_type: Callable[[str], Any] = str, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.item_type = item_type

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: str | Sequence[Any] | None,
        option_string: str | None = None,
    ) -> None:
        items = list(getattr(namespace, self.dest, None) or [])
        for part in str(values).split(","):
            part = part.strip()
            if not part:
                continue
            try:
                items.append(self.item_type(part))
            except ValueError:
                name = getattr(self.item_type, "__name__", "")
                raise argparse.ArgumentError(self, f"invalid {name} value: {part!r}") from None
        setattr(namespace, self.dest, items)


def _extra(field: FieldInfo) -> dict[str, Any]:
    extra = field.json_schema_extra
    return dict(extra) if isinstance(extra, dict) else {}


def _on_cli(field: FieldInfo) -> bool:
    return _extra(field).get("cli", True) is not False


def _without_none(annotation: Any) -> Any:
    """``X`` for ``X | None`` (and ``Optional[X]``); anything else unchanged."""
    if get_origin(annotation) in (Union, types.UnionType):
        args = [a for a in get_args(annotation) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return annotation


def _nested_model(annotation: Any) -> type[BaseModel] | None:
    inner = _without_none(annotation)
    if isinstance(inner, type) and issubclass(inner, BaseModel):
        return inner
    return None


def _show_default(value: Any) -> str:
    """The default as the help shows it ('' when there is nothing to show)."""
    if value is None or value == [] or value == ():
        return ""
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, (list, tuple)):
        return ",".join(str(v) for v in value)
    if isinstance(value, str) and not value:
        return '""'
    return str(value)


def _help(field: FieldInfo) -> str:
    text = (field.description or "").strip()
    default = _show_default(field.get_default(call_default_factory=True))
    if default:
        text = f"{text} (default: {default})" if text else f"default: {default}"
    return text.replace("%", "%%")  # argparse formats help with %


def _scalar_type(annotation: Any) -> Callable[[str], Any] | None:
    if annotation in (int, float, str, Path):
        return annotation  # type: ignore[no-any-return]
    return None


_UNITS = ("s", "ms", "hz", "m", "mb", "db", "deg", "px")


def _metavar(name: str, kind: Any) -> str:
    """What the help calls a flag's value: N for counts, the unit for quantities, else the name."""
    if kind is int:
        return "N"
    if kind is float:
        unit = name.rpartition("_")[2]
        return unit.upper() if "_" in name and unit in _UNITS else "X"
    return name.upper()


def _flag_kwargs(owner: str, name: str, annotation: Any) -> dict[str, Any]:
    """argparse keyword arguments for a field of type ``annotation`` (TypeError if it has no flag form)."""
    inner = _without_none(annotation)
    origin = get_origin(inner)
    if inner is bool:
        return {"action": argparse.BooleanOptionalAction}
    if origin is Literal:
        values = list(get_args(inner))
        kinds = {type(v) for v in values}
        return {"choices": values, "type": kinds.pop() if len(kinds) == 1 else None}
    if origin is list:
        (item,) = get_args(inner) or (str,)
        item_type = _scalar_type(item)
        if item_type is not None:
            return {"action": _ListAction, "item_type": item_type}
    scalar = _scalar_type(inner)
    if scalar is not None:
        return {"type": scalar}
    raise TypeError(
        f"{owner}.{name}: no command-line form for {annotation!r}; "
        'mark the field json_schema_extra={"cli": False} or give it a simpler type'
    )


def add_settings_arguments(
    parser: argparse.ArgumentParser,
    model: type[BaseModel],
    *,
    title: str | None = None,
    choices: Mapping[str, Sequence[Any]] | None = None,
    include: Collection[str] | None = None,
    _flag_prefix: str = "",
    _dest_prefix: str = "",
) -> Parser:
    """One flag per field of ``model`` (in the argument group ``title``; nested models in their own).

    The flag is ``--<field-name>`` (``--<parent>-<field-name>`` inside a nested model) unless
    the field's ``json_schema_extra`` names one (``flag``, plus ``aliases``); its dest is the
    dotted field path (``speech.vad``), its default None. ``choices`` restricts fields (by
    dotted path) to values known only at run time; ``include`` limits the flags to those
    top-level fields. bool fields get ``--x/--no-x``, Literal fields their values as choices,
    list fields a repeatable, comma-separated flag. Returns the group of the top-level flags.
    """
    where: Parser = parser.add_argument_group(title) if title else parser
    for name, field in model.model_fields.items():
        if not _on_cli(field) or (include is not None and name not in include):
            continue
        dest = _dest_prefix + name
        extra = _extra(field)
        nested = _nested_model(field.annotation)
        if nested is not None:
            add_settings_arguments(
                parser,
                nested,
                title=f"{title}.{name}" if title else name,
                choices=choices,
                _flag_prefix=f"{_flag_prefix}{name.replace('_', '-')}-",
                _dest_prefix=f"{dest}.",
            )
            continue
        kwargs = _flag_kwargs(model.__name__, name, field.annotation)
        if choices is not None and dest in choices:
            kwargs["choices"] = list(choices[dest])
        elif "choices" in extra:
            kwargs["choices"] = list(extra["choices"])
        if "choices" not in kwargs and kwargs.get("action") is not argparse.BooleanOptionalAction:
            kwargs["metavar"] = extra.get("metavar") or _metavar(name, kwargs.get("item_type", kwargs.get("type")))
        flag = extra.get("flag") or f"--{_flag_prefix}{name.replace('_', '-')}"
        names = [flag, *extra.get("aliases", [])]
        where.add_argument(*names, dest=dest, default=None, help=_help(field), **kwargs)
    return where


def settings_flags(args: argparse.Namespace, model: type[BaseModel], _dest_prefix: str = "") -> dict[str, Any]:
    """The settings fields given as flags in ``args``, nested models as nested dicts (None: not given)."""
    out: dict[str, Any] = {}
    for name, field in model.model_fields.items():
        if not _on_cli(field):
            continue
        dest = _dest_prefix + name
        nested = _nested_model(field.annotation)
        if nested is not None:
            given = settings_flags(args, nested, f"{dest}.")
            if given:
                out[name] = given
            continue
        value = getattr(args, dest, None)
        if value is not None:
            out[name] = value
    return out


def _merge(base: Any, over: Mapping[str, Any]) -> Any:
    """``over`` laid on the dict ``base`` key by key, nested dicts likewise (``base`` not a dict: as is)."""
    if base is None:
        base = {}
    if not isinstance(base, Mapping):
        return base  # not a section: load_settings reports it as it stands
    merged = dict(base)
    for key, value in over.items():
        merged[key] = _merge(merged.get(key), value) if isinstance(value, Mapping) else value
    return merged


def settings_from_args(
    model: type[S], section: str, args: argparse.Namespace, env: Mapping[str, str] | None = None
) -> S:
    """``model`` layered file → environment → the flags given in ``args``.

    A nested model takes the flags given for it field by field on top of what the file and
    the environment say about it (``--speech-vad`` keeps ``speech.asr`` from the file).
    """
    env = os.environ if env is None else env
    file_data = file_config(args)
    flags = settings_flags(args, model)
    layered = dict(file_data.get(section) or {})
    for name, value in list(flags.items()):
        if not isinstance(value, Mapping):
            continue
        base = layered.get(name)
        raw = env.get(env_prefix(section) + name.upper())
        if raw is not None:
            try:
                base = json.loads(raw)
            except json.JSONDecodeError:
                continue  # load_settings names the variable
        flags[name] = _merge(base, value)
    return load_settings(model, section, file_data, flags, env=env)


def forward_bus_flags(args: argparse.Namespace, endpoints: bool = True) -> list[str]:
    """The bus flags of ``args`` as a command line, to pass on to child processes."""
    out: list[str] = []
    for name in ("robot", "mode", "config", "log_level"):
        value = getattr(args, name, None)
        if value:
            out += [f"--{name.replace('_', '-')}", str(value)]
    for name in ("connect", "listen") if endpoints else ():
        for value in getattr(args, name, None) or []:
            out += [f"--{name}", value]
    return out


def json_default(value: Any, binary: bool = False) -> Any:
    """``json.dumps(default=...)`` for messages: bytes as base64 (``binary``) or their size."""
    if isinstance(value, (bytes, bytearray)):
        return base64.b64encode(value).decode() if binary else {"bytes": len(value)}
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def guarded(handler: Callable[[argparse.Namespace], int | None], args: argparse.Namespace, prog: str = "rgs") -> int:
    """Run a command: a typed error is one line on stderr and exit code 2, never a traceback."""
    try:
        return int(handler(args) or 0)
    except RgsError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # output piped into e.g. `head`, which closed early
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


def run_service(module: ModuleType, name: str, argv: Sequence[str] | None = None) -> int:
    """``python -m services.<name>``: parse the service's flags and run its ``main``."""
    parser = argparse.ArgumentParser(prog=f"python -m services.{name}", parents=[bus_flags()])
    module.add_arguments(parser)
    args = parser.parse_args(argv)
    setup_logging(args.log_level)
    configure_process()
    return guarded(module.main, args, prog=name)
