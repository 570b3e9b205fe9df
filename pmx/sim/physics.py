"""MJX's two physics implementations under pmx's environment: the one place where they differ.

``impl`` (``EnvConfig.impl``, ``--impl``) is ``"jax"`` (MJX's JAX implementation), ``"warp"``
(MJX-Warp: NVIDIA Warp kernels called from JAX, which needs the optional ``warp-lang`` package,
pmx's ``warp`` extra) or ``"auto"``: the faster of the two on the device by pmx's own measurement
(``AUTO``; docs/environment.md, "Physics implementation"). ``Physics`` holds the resolved choice
for one scene and a number of worlds stepped together, and makes what differs:

* the MJX model (``put_model``). Warp's is told not to print "solver iterations limit reached":
  this scene's Newton solver uses all its 3 iterations (5 line-search ones) at every step, where
  MJX-JAX stops silently; Warp's other overflow notices (contacts, constraints) stay on;
* a fresh world's data (``make_data``). MJX-JAX's comes from the world's (possibly randomised)
  ``mjx.Model``. Warp's comes from the ``mujoco.MjModel``, and its contact arrays are one pool shared
  by all the worlds stepped together (``naconmax`` slots, not batched; ``contact__worldid`` says
  whose a contact is), so it is sized ``num_worlds`` x MJX-JAX's contact slots of one world, with
  MJX-JAX's constraint rows of one world (``njmax``; Warp's own default for this scene is smaller).

Everything else is common to both and lives elsewhere: ``mjx.step`` under ``vmap`` with per-world
model fields through ``in_axes`` (``pmx.sim.randomize``), the public sensors the contact forces
are read from (``pmx.sim.quantities.robot_view``), and the per-world merge of an auto-reset,
``mjx.Data.where`` (MJX-JAX: a per-leaf ``where``; Warp: the same, but the shared contact arrays
are kept rather than merged). Under ``"jax"`` pmx calls MJX exactly as it did before this choice
existed, so its numbers are unchanged bit for bit.
"""

from __future__ import annotations

import dataclasses
import sys

import jax
import jax.numpy as jnp
import mujoco
import mujoco.mjx.warp as _mjx_warp
from mujoco import mjx

from pmx.sim.config import IMPL_CHOICES, WARP_REQUIREMENT

IMPLS = tuple(c for c in IMPL_CHOICES if c != "auto")   # ("jax", "warp")
# "auto" by JAX backend: the implementation pmx measured to be faster there. The CPU: MJX-JAX, 3.4-8.4x
# MJX-Warp's raw physics and 3.6-7.6x its full env at 16 and 64 worlds on the 2-core dev box, two
# measurements on a loaded box (experiments/results/warp_cpu_probe/). The GPU (CUDA): MJX-Warp, `bench/gpu_run.sh bench-impl 4096 8192` on one
# H200 (experiments/results/gpu_bench_impl_h200/): its full env 2.77x MJX-JAX's at 4096 worlds, 2.98x at 8192.
# A backend without an entry gets AUTO_UNMEASURED.
AUTO = {"cpu": "jax", "gpu": "warp"}
AUTO_UNMEASURED = "jax"
WARP_INSTALL = f"pip install {WARP_REQUIREMENT} (pmx's `warp` extra: pip install -e '.[warp]')"
# on an NVIDIA GPU the `cuda` extras bring Warp with jax's CUDA build
WARP_ON_GPU = "pip install -e '.[cuda]' (or '.[cuda13]'), which installs jax's CUDA build and " + WARP_REQUIREMENT
_fallback_said: set = set()


# MJX's functions that the environment calls, each jitted once per process. JAX caches the trace of a
# jitted function by its arguments' types, so every later env of this scene in the process (another
# config or number of worlds, the reset beside the step, a trainer's shape probe) reuses MJX's traced
# step and kinematics instead of tracing them again (tests and a process that builds several envs gain
# most). `python -m bench.mjx_trace [--plain]` times it: on the 2-core AMD EPYC box (2026-12-24) the
# vmapped env step traced in 9.3 s for the first env of a process and 3.6-4.2 s for the next two, against
# 12.8, 10.5 and 11.1 s with the plain functions. XLA inlines the nested calls: the env's outputs are the
# same bits as with the plain functions (`python -m bench.mjx_trace --compare-bits`: 60 steps of 4 PSP
# worlds, qpos, observations and rewards; same there under full and minimal XLA optimisation).
step = jax.jit(mjx.step)
kinematics = jax.jit(mjx.kinematics)
com_pos = jax.jit(mjx.com_pos)


class PhysicsImplError(ValueError):
    """An implementation that is not one of the choices, or that cannot run here."""


def warp_installed() -> bool:
    """Whether MJX found NVIDIA Warp when it was imported (the flag MJX itself checks)."""
    return bool(_mjx_warp.WARP_INSTALLED)


def resolve(impl: str, backend: str | None = None) -> str:
    """``"jax"`` or ``"warp"`` for the choice ``impl`` on the JAX ``backend`` (default: JAX's default
    backend): ``"auto"`` is ``AUTO``'s entry for the backend, falling back to ``"jax"`` where that
    entry is ``"warp"`` and Warp is not installed (saying so once per backend on stderr, with the
    extra that installs it); the others are themselves."""
    if impl not in IMPL_CHOICES:
        raise PhysicsImplError(f"physics implementation {impl!r}: expected one of {', '.join(IMPL_CHOICES)}")
    if impl != "auto":
        return impl
    backend = jax.default_backend() if backend is None else backend
    picked = AUTO.get(backend, AUTO_UNMEASURED)
    if picked == "warp" and not warp_installed():
        if backend not in _fallback_said:
            _fallback_said.add(backend)
            print(f"[pmx] physics 'auto' on {backend}: MJX-Warp (measured faster here) needs NVIDIA Warp, which is "
                  f"not installed; running MJX-JAX. Install it: {WARP_ON_GPU}", file=sys.stderr, flush=True)
        return "jax"
    return picked


def require(impl: str, backend: str | None = None) -> str:
    """``resolve(impl, backend)``, refusing ``"warp"`` with an error naming the package to install
    where Warp is not installed."""
    impl = resolve(impl, backend)
    if impl == "warp" and not warp_installed():
        raise PhysicsImplError(f"physics implementation 'warp' (MJX-Warp) needs NVIDIA Warp, which is not "
                               f"installed in this Python: {WARP_INSTALL}; or choose impl 'jax'")
    return impl


def world_sizes(mj_model: mujoco.MjModel) -> tuple[int, int]:
    """MJX-JAX's contact slots and constraint rows of one world of ``mj_model``: what Warp gets per world."""
    d = mjx.make_data(mj_model, impl="jax")
    return int(d._impl.ncon), int(d._impl.nefc)


@dataclasses.dataclass(frozen=True, eq=False)
class Physics:
    """One scene's physics under one implementation, for ``num_worlds`` worlds stepped together
    (``of`` builds it; ``for_worlds`` changes the count)."""
    impl: str                    # "jax" or "warp" (resolved)
    mj_model: mujoco.MjModel
    num_worlds: int = 1
    contact_slots: int = 0       # warp: MJX-JAX's contact slots of one world (naconmax = num_worlds x this)
    constraint_rows: int = 0     # warp: MJX-JAX's constraint rows of one world (njmax)

    @classmethod
    def of(cls, mj_model: mujoco.MjModel, impl: str = "auto", num_worlds: int = 1) -> "Physics":
        """The physics of ``mj_model`` under the choice ``impl`` (``require``: a clear error for a
        Warp that is not installed)."""
        impl = require(impl)
        if num_worlds < 1:
            raise ValueError(f"num_worlds must be at least 1, got {num_worlds}")
        if impl == "warp":
            ncon, nefc = world_sizes(mj_model)
            return cls(impl, mj_model, num_worlds, ncon, nefc)
        return cls(impl, mj_model, num_worlds)

    def for_worlds(self, num_worlds: int) -> "Physics":
        """The same physics for ``num_worlds`` worlds: itself under MJX-JAX, whose worlds share nothing."""
        if num_worlds < 1:
            raise ValueError(f"num_worlds must be at least 1, got {num_worlds}")
        if self.impl == "jax" or num_worlds == self.num_worlds:
            return self
        return dataclasses.replace(self, num_worlds=num_worlds)

    def put_model(self) -> mjx.Model:
        """The MJX model of the scene (Warp's without its iteration-limit notice)."""
        mx = mjx.put_model(self.mj_model, impl=self.impl)
        if self.impl == "warp":
            from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType
            quiet = mx.opt._impl.warn_overflow & ~(OverflowType.ITERATIONS | OverflowType.LS_ITERATIONS)
            mx = mx.tree_replace({"opt._impl.warn_overflow": int(quiet)})
        return mx

    def make_data(self, model: mjx.Model) -> mjx.Data:
        """A fresh one-world ``mjx.Data``. MJX-JAX: of ``model`` (a world's model); Warp: of the
        ``MjModel`` (``model`` is not read), contact room for ``num_worlds`` worlds."""
        if self.impl == "jax":
            return mjx.make_data(model)
        return mjx.make_data(self.mj_model, impl="warp", naconmax=self.num_worlds * self.contact_slots,
                             njmax=self.constraint_rows)

    def worlds(self, model: mjx.Model, n: int, qpos, qvel=None, ctrl=None) -> mjx.Data:
        """``n`` worlds at one state (float32 ``qpos``, and ``qvel`` / ``ctrl`` where given), batched
        on axis 0 as ``vmap`` of ``mjx.step`` takes them (Warp's contact arrays one pool for the ``n``)."""
        phys = self.for_worlds(n)
        fields = {k: jnp.asarray(v, jnp.float32) for k, v in (("qpos", qpos), ("qvel", qvel), ("ctrl", ctrl))
                  if v is not None}
        return jax.jit(jax.vmap(lambda _: phys.make_data(model).replace(**fields)))(jnp.arange(n))
