"""Stand-ins for the packages that ``import mjlab.tasks`` needs but mjlab's throughput benchmark never calls.

mjlab 1.6.0 imports every task when ``mjlab.tasks`` is imported (``mjlab.utils.lab_api.tasks.importer``),
and its tasks' training runners and viewers import viser, mjviser, wandb, rsl-rl-lib and tensordict at
module level; ``mjlab/__init__.py`` points mediapy at imageio-ffmpeg's bundled ffmpeg binary (68 MB).
Stepping an environment (``ManagerBasedRlEnv.step``) touches none of them, so the site folder that
``bench/pack_mjlab_site.sh`` packs for the GPU machine carries these small modules in their place:

    python bench/mjlab_standins.py SITE_DIR     # writes SITE_DIR/_mjlab_standin.py and SITE_DIR/<package>/

Each stand-in package answers any attribute (``viser.GuiHandle``, ``rsl_rl.runners.OnPolicyRunner``) and
any submodule (``viser.transforms``, ``rsl_rl.models.mlp_model``) with a stand-in class that can be
subclassed and annotated with; creating one raises ``StandinError``, naming it, so a code path that
does need the real package fails loudly instead of doing nothing. The two functions mjlab calls at import
(``imageio_ffmpeg.get_ffmpeg_exe``, ``mediapy.set_ffmpeg``) are defined. This file is also the
``_mjlab_standin`` module the packages import; it imports nothing outside the standard library.
"""

from __future__ import annotations

import abc
import importlib.abc
import importlib.machinery
import shutil
import sys
import types
from pathlib import Path

# package -> source of the names it must define for real (called at import time)
STANDINS = {
    "viser": "",
    "mjviser": "",
    "wandb": "",
    "rsl_rl": "",
    "tensordict": "",
    "imageio_ffmpeg": "def get_ffmpeg_exe():\n    return 'ffmpeg'   # mjlab/__init__.py asks once; nothing runs it\n",
    "mediapy": "def set_ffmpeg(path):\n    pass\n",
}
MODULE = "_mjlab_standin"


class StandinError(RuntimeError):
    pass


class _StandinMeta(abc.ABCMeta):   # ABCMeta: mjlab mixes stand-ins with its abstract classes
    def __getattr__(cls, name):   # viser.transforms.SO3.from_x: a further stand-in
        if name.startswith("__"):
            raise AttributeError(name)
        return standin_class(f"{cls.__qualname__}.{name}", cls.__module__)

    def __or__(cls, other):       # `viser.GuiHandle | None` evaluated in an annotation
        return cls

    __ror__ = __or__


class _Standin(metaclass=_StandinMeta):
    _standin_name = "a stand-in"

    def __init__(self, *args, **kwargs):   # a subclass's too: it names the stand-in it derives from
        raise StandinError(f"{self._standin_name} is a stand-in (bench/mjlab_standins.py): "
                           f"install the real package to use it")


def standin_class(qualname: str, module: str) -> type:
    return _StandinMeta(qualname.rpartition(".")[2], (_Standin,),
                        {"__module__": module, "__qualname__": qualname, "_standin_name": f"{module}.{qualname}"})


def _module_getattr(module_name: str):
    def __getattr__(name):
        if name.startswith("__"):
            raise AttributeError(name)
        return standin_class(name, module_name)
    return __getattr__


def make_standin(module: types.ModuleType) -> None:
    """Turns ``module`` into a stand-in: unknown attributes are stand-in classes."""
    module.__getattr__ = _module_getattr(module.__name__)
    if not hasattr(module, "__path__"):
        module.__path__ = []   # a package, so that submodules import through the finder


class _Finder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Serves every submodule of a stand-in package as a stand-in module."""

    def find_spec(self, fullname, path=None, target=None):
        top = fullname.partition(".")[0]
        if "." in fullname and top in STANDINS and getattr(sys.modules.get(top), "__mjlab_standin__", False):
            return importlib.machinery.ModuleSpec(fullname, self, is_package=True)
        return None

    def create_module(self, spec):
        return None

    def exec_module(self, module):
        module.__mjlab_standin__ = True
        make_standin(module)


_FINDER = _Finder()


def install(package_globals: dict) -> None:
    """Called from each stand-in package's ``__init__``: makes it (and its submodules) stand-ins."""
    package_globals["__mjlab_standin__"] = True
    make_standin(sys.modules[package_globals["__name__"]])
    if _FINDER not in sys.meta_path:
        sys.meta_path.append(_FINDER)


def init_source(package: str) -> str:
    return (f'"""Stand-in for {package}: mjlab imports it, its throughput benchmark never calls it '
            f'(pmx bench/mjlab_standins.py)."""\n'
            f"import {MODULE}\n\n{STANDINS[package]}\n{MODULE}.install(globals())\n")


def write(site: Path) -> list[str]:
    """Writes the stand-in packages into ``site``; returns their names."""
    site = Path(site)
    site.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(__file__, site / f"{MODULE}.py")
    for package in STANDINS:
        (site / package).mkdir(exist_ok=True)
        (site / package / "__init__.py").write_text(init_source(package))
    return list(STANDINS)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    print("stand-ins:", " ".join(write(Path(sys.argv[1]))))
