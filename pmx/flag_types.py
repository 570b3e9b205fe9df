"""Value types of command-line flags that tyro has no parser for: ``WxH`` sizes, and numbers that
must be positive (frame rates, counts: ``PositiveFloat``, ``PositiveInt`` and their ``Optional...``
forms, whose ``None`` is the default) (a floor module: it imports nothing of pmx;
``pmx.data.__main__`` builds its pressure-mat flag on ``parse_size``). Each is an ``Annotated`` type
with a ``tyro.constructors.PrimitiveConstructorSpec``, so a bad value is tyro's error naming the
flag ("Error parsing --res: ...", "Error parsing --fps: expected a positive number, got '0'")."""

from __future__ import annotations

from typing import Annotated, Union

import math

import tyro
from tyro.constructors import PrimitiveConstructorSpec


def flag_value(argv, flag: str, default: str, choices) -> str:
    """The value of ``flag`` among ``argv`` (``--flag V`` or ``--flag=V``, the last one given, as a
    parser reads it), else ``default``; a value not in ``choices`` is left for tyro to refuse, naming
    the flag (``default`` is returned). For defaults that depend on another flag's value."""
    value = default
    for i, a in enumerate(argv):
        if a == flag and i + 1 < len(argv):
            value = argv[i + 1]
        elif a.startswith(flag + "="):
            value = a.split("=", 1)[1]
    return value if value in choices else default


def parse_size(text: str, what: str = "WxH such as 160x120") -> tuple[int, int]:
    """``"160x120"`` -> ``(160, 120)``; ValueError naming the expected form otherwise."""
    try:
        a, b = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"expected {what}, got {text!r}") from None
    return a, b


def _size_spec(metavar: str, what: str) -> PrimitiveConstructorSpec:
    return PrimitiveConstructorSpec(
        nargs=1, metavar=metavar, instance_from_str=lambda args: parse_size(args[0], what),
        is_instance=lambda v: isinstance(v, tuple) and len(v) == 2 and all(isinstance(x, int) for x in v),
        str_from_instance=lambda v: [f"{v[0]}x{v[1]}"])


# an image or video size "WxH" (width x height)
Size = Annotated[tuple[int, int], _size_spec("WxH", "WxH such as 160x120")]


def parse_positive(text: str, kind: type = float):
    """``text`` as a finite ``kind`` (float or int) above 0; ValueError saying so otherwise."""
    what = "a positive integer" if kind is int else "a positive number"
    try:
        value = kind(text)
    except ValueError:
        raise ValueError(f"expected {what}, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"expected {what}, got {text!r}")
    return value


def _positive_spec(kind: type, optional: bool) -> PrimitiveConstructorSpec:
    def instance(args):
        return None if optional and args[0] == "None" else parse_positive(args[0], kind)

    def is_instance(v):
        return (optional and v is None) or (isinstance(v, (int, float)) and not isinstance(v, bool))

    metavar = "INT" if kind is int else "FLOAT"
    return PrimitiveConstructorSpec(nargs=1, metavar=f"{{None}}|{metavar}" if optional else metavar,
                                    instance_from_str=instance, is_instance=is_instance,
                                    str_from_instance=lambda v: [str(v)])


# a number above 0 (a frame rate, a duration, a count); the Optional forms also take None, the default
PositiveFloat = Annotated[float, _positive_spec(float, False)]
PositiveInt = Annotated[int, _positive_spec(int, False)]
OptionalPositiveFloat = Annotated[float | None, _positive_spec(float, True)]


def subcommand(name: str, options: type, **kw):
    """``options`` (a dataclass) as the subcommand ``name`` (``kw``: tyro's, e.g. ``default=`` an
    instance whose values become the flags' defaults, ``description=``)."""
    return Annotated[options, tyro.conf.subcommand(name, **kw)]


def parse_subcommands(commands, argv, prog: str, description: str | None):
    """The options of the subcommand ``argv`` names: ``commands`` lists ``subcommand(...)`` entries
    (or ``name -> options dataclass``); a bad value: tyro's message naming the flag, SystemExit(2)."""
    if isinstance(commands, dict):
        commands = [subcommand(name, options) for name, options in commands.items()]
    return tyro.cli(Union[tuple(commands)], args=argv, prog=prog, description=description)   # noqa: UP007

