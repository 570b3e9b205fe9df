"""A newcomer's first hour, timed (a benchmark, not a test): the make targets whose times the README
quotes, run one after the other as a user runs them on a set-up clone, each timed by the wall clock.

    python -m bench.first_hour [--targets train-policy eval see-policy train-estimator] [--json OUT]
    make bench-first-hour

Each target runs as ``make TARGET`` in the repository root with this interpreter's environment
(``VENV`` = ``sys.prefix``), which is taken as set up: ``make -o STAMP`` keeps make from remaking it,
so no figure includes ``make setup``. ``train-estimator`` synthesises its dataset afresh in a
temporary folder (``SYNTH_DATA``), as on a fresh clone. First the machine is printed (CPU model,
cores, memory), then per target its wall time, its CPU time (user + system, of the make process and
everything it ran) and the 1-minute load average before and after it (on a shared box a wall time
taken at a load above the core count is inflated; the CPU time much less), and the target's last
report line (``[pmx...]`` / ``[make]``). ``--json`` also writes them.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TARGETS = ("train-policy", "eval", "see-policy", "train-estimator")


def machine() -> dict:
    """CPU model, logical cores and memory of this machine (from /proc where there is one)."""
    cpu, mem_gib = platform.processor() or platform.machine(), None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
        kib = next(int(x.split()[1]) for x in Path("/proc/meminfo").read_text().splitlines() if x.startswith("MemTotal"))
        mem_gib = round(kib / 2 ** 20, 1)
    except (OSError, StopIteration, ValueError):
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "memory_gib": mem_gib, "python": platform.python_version()}


def time_target(target: str, extra: list[str]) -> dict:
    venv = Path(sys.prefix)
    cmd = ["make", "-o", str(venv / ".pmx-installed"), f"VENV={venv}", target, *extra]
    load0 = os.getloadavg()[0]
    cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
    out = [x for x in proc.stdout.splitlines() if x.startswith("[")]   # the commands' own report lines
    return {"target": target, "command": " ".join(cmd), "returncode": proc.returncode, "wall_s": round(wall, 1),
            "cpu_s": round(cpu, 1),
            "load_before": round(load0, 2), "load_after": round(os.getloadavg()[0], 2),
            "last_line": out[-1] if out else "", "output_tail": (proc.stdout + proc.stderr).splitlines()[-12:]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--targets", nargs="+", choices=TARGETS, default=list(TARGETS))
    p.add_argument("--json", help="also write the machine and the rows here")
    args = p.parse_args(argv)
    info = machine()
    print(f"machine: {info['cpu']}, {info['cores']} cores, {info['memory_gib']} GiB, Python {info['python']}; "
          f"{time.strftime('%Y-%m-%d %H:%M')}", flush=True)
    rows = []
    with tempfile.TemporaryDirectory(prefix="pmx-first-hour-") as tmp:
        for target in args.targets:
            extra = [f"SYNTH_DATA={tmp}/synth"] if target == "train-estimator" else []
            row = time_target(target, extra)
            rows.append(row)
            m, s = divmod(row["wall_s"], 60)
            print(f"make {target}: {int(m)} min {s:04.1f} s (exit {row['returncode']}; {row['cpu_s']:.0f} CPU-s; load "
                  f"{row['load_before']:.1f} -> {row['load_after']:.1f})\n    {row['last_line']}", flush=True)
            if row["returncode"] != 0:
                print("\n".join("    " + x for x in row["output_tail"]), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": info, "date": time.strftime("%Y-%m-%d"), "rows": rows},
                                              indent=1))
    return 0 if all(r["returncode"] == 0 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
