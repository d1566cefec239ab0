"""Command-line options written once: each option's type, default and help come from the config dataclass field (or function parameter) it sets; the one-line error every command reports.

``add_options(parser, DatasetConfig, ["shards", ("--stride", "stride_s")])`` adds ``--shards``
and ``--stride`` with the fields' types and defaults and their lines of the dataclass's
``Attributes:`` docstring as help; ``config_from(DatasetConfig, args)`` builds the dataclass
from the parsed options. A function's parameters serve the same way (``add_options(parser,
bench_sim, ["seconds"], help={...})``), their defaults taken from its signature.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import re
import sys
import types
import typing
from collections.abc import Callable, Sequence

from sim.logs.schema import LogFileError
from vehicles.params import ParameterError

EXIT_BAD_INPUT = 2


class CliError(Exception):
    """A user mistake the command line reports in one line."""


def user_errors() -> tuple[type[Exception], ...]:
    """The errors that are the user's input, reported in one line. An error class of a module
    that was never imported is not looked up: the command cannot have raised it, and importing
    it costs ``view`` its open time."""
    errors = [ParameterError, LogFileError, CliError]
    for module, name in (("tracks.errors", "TrackFileError"),
                         ("tracks.racing_line", "RacelineError"),
                         ("study.tools.validate", "ScenarioLogError"),
                         ("study.experiment.session", "SessionError"),
                         ("coach.coaching", "CoachError"),
                         ("coach.checkpoint", "CheckpointError")):
        if module in sys.modules:
            errors.append(getattr(sys.modules[module], name))
    return tuple(errors)


def attribute_docs(cls: type) -> dict[str, str]:
    """Each field's text in a dataclass's ``Attributes:`` docstring (``a, b: text`` documents
    both), continuation lines joined."""
    doc = inspect.getdoc(cls) or ""
    if "Attributes:" not in doc:
        return {}
    out: dict[str, str] = {}
    names: list[str] = []
    for line in doc.split("Attributes:", 1)[1].splitlines():
        if not line.strip():
            continue
        entry = re.match(r"^  ([a-z_][a-z0-9_]*(?:, [a-z_][a-z0-9_]*)*): (.*)$", line)
        if entry:
            names = entry.group(1).split(", ")
            for name in names:
                out[name] = entry.group(2).strip()
        elif line.startswith("    ") and names:
            for name in names:
                out[name] += " " + line.strip()
        else:
            break
    return out


def _scalar(hint) -> type:
    """The option's type of a field's type (``int | None`` takes an int)."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return next(a for a in typing.get_args(hint) if a is not type(None))
    return hint


def _hint(source, annotation):
    """A field's type from its annotation (a string under ``from __future__ import
    annotations``), evaluated in its module; a name only imported for type checkers is a str."""
    if not isinstance(annotation, str):
        return annotation
    try:
        return eval(annotation, vars(sys.modules[source.__module__]))  # noqa: S307 - our own code
    except NameError:
        return str


def _fields(source) -> dict[str, tuple[object, type, str]]:
    """name -> (default, type, documentation) of a dataclass's fields with defaults or a
    function's parameters with defaults."""
    if dataclasses.is_dataclass(source):
        docs = attribute_docs(source)
        out = {}
        for f in dataclasses.fields(source):
            if f.default is not dataclasses.MISSING:
                default = f.default
            elif f.default_factory is not dataclasses.MISSING:
                default = f.default_factory()
            else:
                continue
            out[f.name] = (default, _hint(source, f.type), docs.get(f.name, ""))
        return out
    return {name: (p.default, _hint(source, p.annotation), "")
            for name, p in inspect.signature(source).parameters.items()
            if p.default is not inspect.Parameter.empty}


def add_options(parser: argparse.ArgumentParser, source: type | Callable,
                options: Sequence[str | tuple[str, str]], help: dict[str, str] | None = None,
                defaults: dict[str, object] | None = None) -> list[str]:
    """Add an option per named field of ``source`` (a dataclass, or a function's parameters):
    ``"name"`` gives ``--name`` (underscores as hyphens), ``("--flag", "name")`` another flag.
    Type and default are the field's (``defaults[name]`` where a command's default differs
    from the dataclass's); the help its documentation (or ``help[name]``) with the default.
    Returns the fields' names (the options' ``dest``), which ``config_from`` reads."""
    known = _fields(source)
    dests = []
    for item in options:
        flag, name = item if isinstance(item, tuple) else (f"--{item.replace('_', '-')}", item)
        if name not in known:
            raise KeyError(f"{getattr(source, '__name__', source)} has no field {name!r}")
        default, hint, doc = known[name]
        default = (defaults or {}).get(name, default)
        # a docstring's markup and closing stop do not belong in a help line
        text = (help or {}).get(name, doc).replace("``", "").rstrip(".")
        kind = _scalar(hint)
        if kind is bool:
            parser.add_argument(flag, dest=name, default=default, help=text,
                                action=argparse.BooleanOptionalAction)
        else:
            shown = "" if default is None or "default" in text else f" (default {default})"
            parser.add_argument(flag, dest=name, type=kind, default=default, help=text + shown,
                                metavar=flag.lstrip("-").replace("-", "_").upper())
        dests.append(name)
    if dataclasses.is_dataclass(source):
        held = parser.get_default(_key(source)) or ()
        parser.set_defaults(**{_key(source): (*held, *dests)})
    return dests


def _key(cls: type) -> str:
    return f"_options_{cls.__module__}.{cls.__qualname__}"


def config_from(cls: type, args: argparse.Namespace, **fixed):
    """The dataclass ``cls`` from the options ``add_options`` added for it (its other fields
    at their defaults, or as ``fixed`` gives them)."""
    names = getattr(args, _key(cls), ())
    return cls(**{name: getattr(args, name) for name in names}, **fixed)
