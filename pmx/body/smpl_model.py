"""Loading a user's SMPL model file (never bundled: the SMPL licence forbids redistribution).

Two layouts are read:

* the official ``.pkl`` (SMPL_NEUTRAL/MALE/FEMALE, 6890 vertices). It is a Python-2 pickle whose
  arrays are ``chumpy`` objects and whose ``J_regressor`` is a ``scipy.sparse`` matrix. It is read
  without chumpy through ``pmx.safe_load``'s restricted unpickler, which resolves NumPy's arrays,
  the plain containers and the exact names of ``_model_classes`` only: chumpy's ``Ch`` becomes a
  shim that keeps the pickled state (the array is its ``x`` entry), any other name is an error
  naming the file and the name; ``latin1`` decodes the Python-2 strings.
* an ``.npz`` with the same keys (``v_template``, ``shapedirs``, ``posedirs``, ``J_regressor``,
  ``weights``, ``kintree_table``, ``f``), as written by ``save_npz`` or by common conversion scripts.

Only SMPL's 24-joint tree is accepted (SMPL-H / SMPL-X files have 52 / 55 joints: use the SMPL file).
Shapes after loading: ``v_template`` (V, 3), ``shapedirs`` (V, 3, B), ``posedirs`` (V, 3, 207),
``J_regressor`` (24, V) dense, ``weights`` (V, 24), ``faces`` (F, 3) int, ``parents`` (24,).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pmx import safe_load
from pmx.body.smpl_tree import NUM_JOINTS, PARENTS

REQUIRED_KEYS = ("v_template", "shapedirs", "posedirs", "J_regressor", "weights", "kintree_table", "f")


@dataclass(frozen=True)
class SmplArrays:
    v_template: np.ndarray
    shapedirs: np.ndarray
    posedirs: np.ndarray
    J_regressor: np.ndarray
    weights: np.ndarray
    faces: np.ndarray
    parents: np.ndarray
    source: str = ""

    @property
    def num_vertices(self) -> int:
        return int(self.v_template.shape[0])

    @property
    def num_betas(self) -> int:
        return int(self.shapedirs.shape[-1])


class _ChumpyShim:
    """Stands in for chumpy's ``Ch`` while unpickling; keeps the pickled state."""

    def __init__(self, *args, **kwargs):
        self._state = {}

    def __setstate__(self, state):
        self._state = state if isinstance(state, dict) else {"state": state}

    def array(self):
        st = self._state
        if "x" in st:
            return np.asarray(st["x"])
        for v in st.values():  # some chumpy nodes wrap their value in another node
            if isinstance(v, _ChumpyShim):
                return v.array()
            if isinstance(v, np.ndarray):
                return v
        raise ValueError("a chumpy object in the model file holds no array")


def _model_classes() -> dict:
    """The names an official SMPL ``.pkl`` needs beyond ``pmx.safe_load.ALLOWED``, exact pairs: chumpy's
    array class (read as ``_ChumpyShim``: nothing of chumpy is imported) and the scipy sparse matrices
    of ``J_regressor`` under the module names of old (``scipy.sparse.csc``) and new scipy (``_csc``)."""
    import scipy.sparse
    extra = {("chumpy.ch", "Ch"): _ChumpyShim}
    for fmt in ("csc", "csr", "coo"):
        cls = getattr(scipy.sparse, f"{fmt}_matrix")
        extra.update({(f"scipy.sparse.{fmt}", cls.__name__): cls, (f"scipy.sparse._{fmt}", cls.__name__): cls})
    return extra


def _to_array(v, path: Path, key: str) -> np.ndarray:
    try:
        if isinstance(v, _ChumpyShim):
            return v.array()
        if type(v).__module__.startswith("scipy.sparse"):
            return np.asarray(type(v).toarray(v))   # the class's method, not one the file's state set
        return np.asarray(v)
    except Exception as e:   # a state that is not what chumpy or scipy pickled
        raise ValueError(f"{path}: {key} cannot be read as an array ({type(e).__name__}: {e})") from None


def _read_raw(path: Path) -> dict:
    if path.suffix == ".npz":
        return safe_load.read_npz(path)
    if path.suffix in (".pkl", ".pickle"):
        raw = safe_load.load_pickle(path, _model_classes())
        if not isinstance(raw, dict):
            raise ValueError(f"{path}: expected a pickled dict of model arrays, got {type(raw).__name__}")
        return raw
    raise ValueError(f"{path}: unknown SMPL model file type {path.suffix!r} (use the official .pkl or an .npz)")


def load_smpl_file(path) -> SmplArrays:
    """Read and check an SMPL model file; raises ValueError naming the file and the problem."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"SMPL model file {path} does not exist (download it from smpl.is.tue.mpg.de)")
    raw = _read_raw(path)
    missing = [k for k in REQUIRED_KEYS if k not in raw]
    if missing:
        raise ValueError(f"{path}: SMPL model file lacks {missing} (has {sorted(raw)})")
    a = {k: _to_array(raw[k], path, k) for k in REQUIRED_KEYS}
    v = a["v_template"].astype(np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"{path}: v_template has shape {v.shape}, expected (V, 3)")
    V = v.shape[0]
    sd = a["shapedirs"].astype(np.float64)
    if sd.ndim == 2 and sd.shape[1] == V * 3:           # (B, V*3) flattened layout
        sd = sd.reshape(-1, V, 3).transpose(1, 2, 0)
    if sd.ndim != 3 or sd.shape[:2] != (V, 3):
        raise ValueError(f"{path}: shapedirs has shape {sd.shape}, expected (V, 3, B) with V={V}")
    pd = a["posedirs"].astype(np.float64)
    npf = 9 * (NUM_JOINTS - 1)
    if pd.ndim == 2 and pd.shape == (npf, V * 3):        # (207, V*3) flattened layout
        pd = pd.reshape(npf, V, 3).transpose(1, 2, 0)
    if pd.shape != (V, 3, npf):
        raise ValueError(f"{path}: posedirs has shape {pd.shape}, expected ({V}, 3, {npf}); "
                         "SMPL-H/SMPL-X files are not supported, use the SMPL file")
    jr = a["J_regressor"].astype(np.float64)
    if jr.shape != (NUM_JOINTS, V):
        raise ValueError(f"{path}: J_regressor has shape {jr.shape}, expected ({NUM_JOINTS}, {V})")
    w = a["weights"].astype(np.float64)
    if w.shape != (V, NUM_JOINTS):
        raise ValueError(f"{path}: weights has shape {w.shape}, expected ({V}, {NUM_JOINTS})")
    kt = np.asarray(a["kintree_table"]).astype(np.int64)
    parents = kt[0].copy() if kt.ndim == 2 else kt.copy()
    parents[0] = -1
    if parents.shape != (NUM_JOINTS,) or tuple(int(p) for p in parents) != PARENTS:
        raise ValueError(f"{path}: kintree_table does not describe SMPL's 24-joint tree "
                         f"(parents {parents.tolist()})")
    f = np.asarray(a["f"]).astype(np.int64)
    if f.ndim != 2 or f.shape[1] != 3 or (f.size and (f.min() < 0 or f.max() >= V)):
        raise ValueError(f"{path}: faces f have shape {f.shape} or indices outside 0..{V - 1}")
    for name, arr in (("v_template", v), ("shapedirs", sd), ("posedirs", pd), ("J_regressor", jr),
                      ("weights", w)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{path}: {name} contains NaN or inf")
    return SmplArrays(v, sd, pd, jr, w, f, parents, source=str(path))


def save_npz(path, arrays: SmplArrays) -> None:
    """Write the chumpy-free ``.npz`` layout (for a faster, pickle-free load next time)."""
    kt = np.stack([arrays.parents, np.arange(NUM_JOINTS)]).astype(np.int64)
    kt[0, 0] = -1
    np.savez(path, v_template=arrays.v_template, shapedirs=arrays.shapedirs, posedirs=arrays.posedirs,
             J_regressor=arrays.J_regressor, weights=arrays.weights, kintree_table=kt, f=arrays.faces)
