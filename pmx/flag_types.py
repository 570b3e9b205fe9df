"""Value types of command-line flags that tyro has no parser for: ``WxH`` sizes (a floor module: it
imports nothing of pmx; ``pmx.data.__main__`` builds its pressure-mat flag on ``parse_size``). Each is an
``Annotated`` type with a ``tyro.constructors.PrimitiveConstructorSpec``, so a bad
value is tyro's error naming the flag ("Error parsing --res: ...")."""

from __future__ import annotations

from typing import Annotated

from tyro.constructors import PrimitiveConstructorSpec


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
