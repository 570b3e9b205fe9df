"""The log of a training run directory, for every trainer (the policy trainer, the estimator).

One ``RunLogger`` writes three things: rows of ``metrics.jsonl`` (one JSON object a line; a resume
first drops the rows after its checkpoint, ``metrics_log.drop_rows_after``), TensorBoard scalars in
``tb/`` when tensorboardX can write there (when it cannot, one note on stderr says why and the rest
is still written), and progress lines on the console. What a row holds and how its line reads is the
trainer's: ``pmx.rl.logging.PolicyLogger`` (one row per iteration, keyed by ``iteration``) and
``pmx.estimator.train`` (records keyed by ``step``). Nothing here knows a stage.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from pmx.run.metrics_log import drop_rows_after


class RunLogger:
    def __init__(self, run_dir: Path, resume_key: str, append: bool = False, resume_from: int | None = None,
                 prefix: str = "[pmx]", quiet: bool = False):
        """Open ``run_dir/metrics.jsonl`` (``append``: continue it, else start it empty) and ``tb/``.

        With ``append`` and ``resume_from`` (the checkpoint's ``resume_key`` value, e.g. its iteration
        or step), the rows whose ``resume_key`` exceeds it are removed first, with a note: they belong
        to work after the last finished checkpoint, which the resume runs again."""
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.path = self.run_dir / "metrics.jsonl"
        self.prefix, self.quiet = prefix, quiet
        if append and resume_from is not None:
            n = drop_rows_after(self.path, resume_key, resume_from)
            if n:
                self.say(f"{self.path}: removed {n} rows after {resume_key} {resume_from} "
                         f"(run after the last finished checkpoint; they are run again)")
        self.jsonl = open(self.path, "a" if append else "w")
        try:
            from tensorboardX import SummaryWriter
            self.tb = SummaryWriter(str(self.run_dir / "tb"))
        except Exception as e:  # tensorboardX missing or tb/ unwritable: metrics.jsonl is still written
            self.tb = None
            print(f"{prefix} no TensorBoard events for this run ({type(e).__name__}: {e}); "
                  f"{self.path} and the plots are still written", file=sys.stderr, flush=True)

    def say(self, text: str) -> None:
        """A note on the console, after the run's prefix (nothing when ``quiet``)."""
        if not self.quiet:
            print(self.prefix, text, flush=True)

    def progress(self, line: str) -> None:
        """A progress line on the console as it is (nothing when ``quiet``)."""
        if not self.quiet:
            print(line, flush=True)

    def write(self, row: dict, step: int, scalars: dict | None = None) -> dict:
        """Append ``row`` to metrics.jsonl (flushed) and add ``scalars`` (tag -> value; by default the
        row) to TensorBoard at ``step``: finite floats only, so counters and ids stay out of tb/."""
        self.jsonl.write(json.dumps(row) + "\n")
        self.jsonl.flush()
        self.add_scalars(row if scalars is None else scalars, step)
        return row

    def add_scalars(self, scalars: dict, step: int) -> None:
        """TensorBoard only (no metrics.jsonl row): the finite floats of ``scalars`` at ``step``."""
        if self.tb is not None:
            for tag, v in scalars.items():
                if isinstance(v, float) and math.isfinite(v):
                    self.tb.add_scalar(tag, v, step)
            self.tb.flush()

    def close(self) -> None:   # idempotent: a trainer closes the log before its final save and on a stop
        self.jsonl.close()
        if self.tb is not None:
            self.tb.close()
            self.tb = None
