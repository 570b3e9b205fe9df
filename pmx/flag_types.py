"""Value types of command-line flags that tyro has no parser for: ``WxH`` sizes and pressure-mat
specs. Each is an ``Annotated`` type with a ``tyro.constructors.PrimitiveConstructorSpec``, so a bad
value is tyro's error naming the flag ("Error parsing --res: ...")."""

from __future__ import annotations

from typing import Annotated

from tyro.constructors import PrimitiveConstructorSpec

from pmx.data.human import MAT_PRESETS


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


def parse_mat(text: str) -> str | tuple[int, int]:
    """A mat preset name of ``pmx.data.human.MAT_PRESETS`` or ``ROWSxCOLS`` -> ``(rows, cols)``."""
    if text in MAT_PRESETS:
        return text
    try:
        return parse_size(text)
    except ValueError:
        raise ValueError(f"expected ROWSxCOLS such as 160x120 or a preset ({', '.join(sorted(MAT_PRESETS))}), "
                         f"got {text!r}") from None


# a pressure mat: a preset name (``MAT_PRESETS``) or ROWSxCOLS cells
MatSpec = Annotated[str | tuple[int, int], PrimitiveConstructorSpec(
    nargs=1, metavar="ROWSxCOLS|PRESET", instance_from_str=lambda args: parse_mat(args[0]),
    is_instance=lambda v: isinstance(v, str) or (isinstance(v, tuple) and len(v) == 2),
    str_from_instance=lambda v: [v if isinstance(v, str) else f"{v[0]}x{v[1]}"])]
