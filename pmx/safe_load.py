"""Reading a user's data files so that no code in them runs (docs/untrusted_files.md).

NumPy files are read without pickle: ``read_npz`` / ``read_npy`` look at each array's header before
reading it and refuse an object array (pickled Python objects, which unpickling would have to call
into) with an ``UntrustedFileError`` naming the file and the key; a file that is no zip archive (or
no ``.npy``), such as a raw pickle renamed ``.npz``, is refused before anything is read.
``read_npz_without_objects`` returns the other arrays and only the names of the object arrays, for a
format whose object key is optional (AMASS's ``gender``).

Two released formats are pickles: MotionPRO's ``smpl.npy`` (``np.save`` of a dict of arrays) and the
official SMPL ``.pkl`` model files. They go through ``load_pickle`` / ``read_npy_pickle``, one
restricted unpickler that resolves only the exact ``(module, name)`` pairs of ``ALLOWED``: NumPy's
array reconstruction functions, ``dtype`` and ``ndarray``, and the plain containers (names, never
whole modules), plus the pairs a caller adds for its format (the SMPL loader's chumpy stand-in and
scipy's sparse matrices, ``pmx.body.smpl_model``). Any other name, and so whatever a crafted file
asks for (``builtins.exec``, ``os.system``), is an ``UntrustedFileError`` naming the file and the
refused name, raised before it is called. A floor module: it imports nothing of pmx.
"""

from __future__ import annotations

import _codecs
import collections
import importlib
import pickle
import zipfile
from pathlib import Path
from typing import IO, Mapping

import numpy as np
from numpy.lib import format as npy_format

ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")   # a zip archive with members, an empty one
PICKLE_PROTOCOLS = tuple(bytes([0x80, p]) for p in range(2, 6))   # what pickle protocols 2-5 start with


class UntrustedFileError(ValueError):
    """A data file that pmx does not read as it is; the message names the file and the problem."""

    def __init__(self, path, problem: str):
        self.path, self.problem = Path(path), problem
        super().__init__(f"{path}: {problem}")


def _numpy_module(name: str):
    """NumPy 2's ``numpy._core.<name>`` (NumPy 1's ``numpy.core.<name>``)."""
    try:
        return importlib.import_module(f"numpy._core.{name}")
    except ImportError:
        return importlib.import_module(f"numpy.core.{name}")


def _allowed() -> dict[tuple[str, str], object]:
    multiarray, numeric = _numpy_module("multiarray"), _numpy_module("numeric")
    table: dict[tuple[str, str], object] = {("numpy", "ndarray"): np.ndarray, ("numpy", "dtype"): np.dtype}
    for core in ("numpy.core", "numpy._core"):   # the spelling depends on the NumPy that wrote the file
        table[(f"{core}.multiarray", "_reconstruct")] = multiarray._reconstruct   # ndarray.__reduce__
        table[(f"{core}.multiarray", "scalar")] = multiarray.scalar               # NumPy scalars
        table[(f"{core}.numeric", "_frombuffer")] = numeric._frombuffer           # protocol-5 arrays
    for builtins in ("builtins", "__builtin__"):   # Python 3's name; Python 2's (and protocol 2's)
        for kind in (dict, list, tuple, set, frozenset, bytes, bytearray, complex):
            table[(builtins, kind.__name__)] = kind
    table[("collections", "OrderedDict")] = collections.OrderedDict
    table[("_codecs", "encode")] = _codecs.encode   # how a protocol-2 pickle of Python 3 holds bytes
    return table


# (module, name) -> the object a pickle may name: nothing here runs code of the file's choosing
ALLOWED = _allowed()


class _RestrictedUnpickler(pickle.Unpickler):
    def __init__(self, fh: IO[bytes], path, allowed: Mapping[tuple[str, str], object], encoding: str):
        super().__init__(fh, encoding=encoding)
        self._path, self._allowed = path, allowed

    def find_class(self, module, name):
        try:
            return self._allowed[(module, name)]
        except KeyError:
            raise UntrustedFileError(self._path, f"refused to unpickle {module}.{name}: pmx unpickles only NumPy "
                                                 "arrays and plain containers (docs/untrusted_files.md)") from None

    def persistent_load(self, pid):
        raise UntrustedFileError(self._path, "refused a pickle with persistent references")


def unpickle(fh: IO[bytes], path, extra: Mapping[tuple[str, str], object] | None = None,
             encoding: str = "latin1"):
    """The object pickled in the open binary file ``fh`` (read from ``path``, named in errors),
    resolving only ``ALLOWED`` and the pairs ``extra``. ``latin1`` reads Python 2's byte strings
    as NumPy does for its own arrays."""
    allowed = {**ALLOWED, **(extra or {})}
    try:
        return _RestrictedUnpickler(fh, path, allowed, encoding).load()
    except UntrustedFileError:
        raise
    except Exception as e:   # truncated or not a pickle: pickle raises several types
        raise UntrustedFileError(path, f"not a readable pickle ({type(e).__name__}: {e})") from None


def load_pickle(path, extra: Mapping[tuple[str, str], object] | None = None):
    """``unpickle`` of the file at ``path``."""
    path = _existing(path)
    with open(path, "rb") as fh:
        return unpickle(fh, path, extra)


def _existing(path) -> Path:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    return path


def _head(path: Path, n: int = 8) -> bytes:
    with open(path, "rb") as fh:
        return fh.read(n)


def _what_it_is(head: bytes) -> str:
    """What a file that starts with ``head`` is, for a message saying that it is not what was asked."""
    if head.startswith(PICKLE_PROTOCOLS):
        return "a Python pickle, which pmx does not load from a data file"
    if head.startswith(npy_format.MAGIC_PREFIX):
        return "a single .npy array"
    if head.startswith(ZIP_MAGIC):
        return "a zip archive"
    return "empty" if not head else f"another format (it starts with {head!r})"


def _require_npy(path: Path) -> None:
    head = _head(path)
    if not head.startswith(npy_format.MAGIC_PREFIX):
        raise UntrustedFileError(path, f"not a .npy array: the file is {_what_it_is(head)}")


def _dtype(fh: IO[bytes], path, what: str) -> np.dtype:
    """The dtype in the ``.npy`` header at the start of ``fh`` (the file position left after it)."""
    try:
        version = npy_format.read_magic(fh)
        if version == (1, 0):
            _, _, dtype = npy_format.read_array_header_1_0(fh)
        elif version == (2, 0):
            _, _, dtype = npy_format.read_array_header_2_0(fh)
        else:
            raise ValueError(f".npy format version {version[0]}.{version[1]}, pmx reads 1.0 and 2.0")
    except Exception as e:   # NumPy raises ValueError, EOFError, SyntaxError for bad headers
        raise UntrustedFileError(path, f"{what}: not a readable .npy array ({e})") from None
    return dtype


def _object_refusal(path, what: str) -> UntrustedFileError:
    return UntrustedFileError(path, f"{what} is an object array (pickled Python objects), which pmx does not "
                                    "load from a data file (docs/untrusted_files.md)")


def _read_array(fh: IO[bytes], path, what: str) -> np.ndarray:
    try:
        return npy_format.read_array(fh, allow_pickle=False)
    except Exception as e:   # truncated data, a bad CRC, a header that lies about the size
        raise UntrustedFileError(path, f"cannot read {what} ({type(e).__name__}: {e})") from None


def npz_keys(path) -> list[str]:
    """The array names of the ``.npz`` at ``path``, nothing read but the zip's directory."""
    return [name[:-4] for name in _npz_members(_existing(path))[1]]


def _npz_members(path: Path) -> tuple[zipfile.ZipFile, list[str]]:
    head = _head(path)
    if not head.startswith(ZIP_MAGIC):
        raise UntrustedFileError(path, f"not an .npz archive (a zip of .npy arrays): the file is {_what_it_is(head)}")
    try:
        zf = zipfile.ZipFile(path)
    except Exception as e:   # a cut archive: no central directory
        raise UntrustedFileError(path, f"not a readable .npz archive ({type(e).__name__}: {e})") from None
    return zf, [n for n in zf.namelist() if n.endswith(".npy")]


def read_npz_without_objects(path) -> tuple[dict[str, np.ndarray], list[str]]:
    """``(arrays, object_keys)`` of the ``.npz`` at ``path``: every array whose dtype holds no
    Python objects, and the names of those that do, which are never read."""
    path = _existing(path)
    zf, members = _npz_members(path)
    arrays, objects = {}, []
    with zf:
        for member in members:
            key = member[:-4]
            try:
                fh = zf.open(member)
            except Exception as e:
                raise UntrustedFileError(path, f"cannot read array {key!r} ({type(e).__name__}: {e})") from None
            with fh:
                if _dtype(fh, path, f"array {key!r}").hasobject:
                    objects.append(key)
                    continue
            with zf.open(member) as fh:
                arrays[key] = _read_array(fh, path, f"array {key!r}")
    return arrays, objects


def read_npz(path) -> dict[str, np.ndarray]:
    """Every array of the ``.npz`` at ``path``; an object array is an ``UntrustedFileError``."""
    arrays, objects = read_npz_without_objects(path)
    if objects:
        raise _object_refusal(path, f"array {objects[0]!r}")
    return arrays


def read_npy(path) -> np.ndarray:
    """The array of the ``.npy`` at ``path``; an object array is an ``UntrustedFileError``."""
    path = _existing(path)
    _require_npy(path)
    with open(path, "rb") as fh:
        if _dtype(fh, path, "the file").hasobject:
            raise _object_refusal(path, "the file")
        fh.seek(0)
        return _read_array(fh, path, "the array")


def read_npy_pickle(path, extra: Mapping[tuple[str, str], object] | None = None):
    """The content of a ``.npy`` at ``path`` that may be ``np.save`` of Python objects (a dict of
    arrays): a plain array as ``read_npy`` reads it; an object array through ``unpickle``."""
    path = _existing(path)
    _require_npy(path)
    with open(path, "rb") as fh:
        if not _dtype(fh, path, "the file").hasobject:
            fh.seek(0)
            return _read_array(fh, path, "the array")
        return unpickle(fh, path, extra)
