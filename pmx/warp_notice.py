"""Keeps mujoco-mjx's notice that the optional Warp backend is missing away from users.

``mujoco.mjx.warp``, which every ``import mujoco.mjx`` loads, ``print``s two lines to stdout when
NVIDIA Warp is not installed::

    Failed to import warp: No module named 'warp'
    Failed to import mujoco_warp: No module named 'warp'

pmx runs that backend only under ``impl="warp"`` (``pmx.sim.physics``), which needs Warp installed,
where MJX prints no such line; without Warp these lines are noise on every command. ``install()`` (called by ``pmx/__init__.py``) puts a finder first on ``sys.meta_path`` that,
for that one module only, runs its import with stdout captured and then writes back everything but
those two exact lines. Any other output of the import, a Warp that is installed but fails to load
(a different message), and every warning of any other module reach the user unchanged; nothing is
imported early (the finder acts only when something imports mjx).
"""

from __future__ import annotations

import contextlib
import importlib.abc
import io
import sys

MODULE = "mujoco.mjx.warp"
NOTICES = frozenset({
    "Failed to import warp: No module named 'warp'",
    "Failed to import mujoco_warp: No module named 'warp'",
})


def without_notices(text: str, notices=NOTICES) -> str:
    """``text`` less its lines that are exactly one of ``notices``."""
    return "".join(line for line in text.splitlines(keepends=True) if line.rstrip("\r\n") not in notices)


class _QuietLoader(importlib.abc.Loader):
    """Runs the wrapped loader's ``exec_module`` with stdout captured, then echoes it less the notices."""

    def __init__(self, loader, notices):
        self._loader = loader
        self._notices = notices

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module):
        captured = io.StringIO()
        try:
            with contextlib.redirect_stdout(captured):
                self._loader.exec_module(module)
        finally:
            rest = without_notices(captured.getvalue(), self._notices)
            if rest:
                sys.stdout.write(rest)

    def __getattr__(self, name):   # get_code, get_source, get_filename, is_package, ...
        return getattr(self._loader, name)


class QuietImportFinder(importlib.abc.MetaPathFinder):
    """Finds ``module`` with the other finders and wraps its loader in ``_QuietLoader``."""

    def __init__(self, module: str = MODULE, notices=NOTICES):
        self.module = module
        self.notices = frozenset(notices)

    def find_spec(self, fullname, path, target=None):
        if fullname != self.module:
            return None
        for finder in sys.meta_path:
            if finder is self or isinstance(finder, QuietImportFinder) or not hasattr(finder, "find_spec"):
                continue
            spec = finder.find_spec(fullname, path, target)
            if spec is not None:
                if spec.loader is not None and hasattr(spec.loader, "exec_module"):
                    spec.loader = _QuietLoader(spec.loader, self.notices)
                return spec
        return None


def install() -> None:
    """Put the finder for ``mujoco.mjx.warp`` first on ``sys.meta_path`` (once per process)."""
    if not any(isinstance(f, QuietImportFinder) and f.module == MODULE for f in sys.meta_path):
        sys.meta_path.insert(0, QuietImportFinder())
