"""A tiny progress bar on stderr for long conversions (no dependency); a floor module that any
pmx stage may import (human data conversions, motion libraries).

    for item in progress(items, desc="convert"):
        ...

On a terminal it redraws one line (count, percent, rate, ETA); otherwise (logs, CI) it prints a line
after the first item and at every 10 %. ``PMX_PROGRESS=0`` silences it, ``PMX_PROGRESS=1`` forces the terminal form.
"""

from __future__ import annotations

import os
import sys
import time


def progress(iterable, total: int | None = None, desc: str = "", file=None, width: int = 28,
             enabled: bool | None = None):
    file = sys.stderr if file is None else file
    if total is None:
        try:
            total = len(iterable)
        except TypeError:
            total = None
    env = os.environ.get("PMX_PROGRESS")
    if enabled is None:
        enabled = env != "0"
    if not enabled:
        yield from iterable
        return
    tty = env == "1" or (hasattr(file, "isatty") and file.isatty())
    start = time.monotonic()
    last_decile = -1
    n = 0

    def line(n):
        el = time.monotonic() - start
        rate = n / el if el > 0 else 0.0
        if total:
            frac = min(n / total, 1.0)
            bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
            eta = (total - n) / rate if rate > 0 else float("nan")
            return f"{desc} [{bar}] {n}/{total} {100 * frac:5.1f}% {rate:.1f}/s eta {eta:.0f}s"
        return f"{desc} {n} {rate:.1f}/s"

    for item in iterable:
        yield item
        n += 1
        if tty:
            print("\r" + line(n), end="", file=file, flush=True)
        elif total:
            dec = int(10 * n / total)
            if dec != last_decile and (dec > last_decile):
                last_decile = dec
                print(line(n), file=file, flush=True)
    if tty:
        print(file=file, flush=True)
