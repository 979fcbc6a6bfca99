"""Warp backend: the MuJoCo scene on MuJoCo Warp, the same jitted closed loop as MJX.

MuJoCo Warp (the physics written in NVIDIA Warp kernels) is called from jax through
MJX's Warp implementation, ``mujoco.mjx.put_model(m, impl="warp")``: every
``mjx.step`` of the loop becomes one XLA foreign-function call into MuJoCo Warp's
kernels (on a GPU captured once as a CUDA graph and replayed), batched over the
vmapped trials as MuJoCo Warp worlds. Everything else is the MJX backend's program,
unchanged (backends/mjx_loop.py): the functional controller (core.controller, jit and
vmap), the servo torques (core.servo) and the turf rolling resistance (core.turf) at
every physics step, the physical sanity checks (core.sanity), the fall rule, the
ball placement, the kick metrics and the rest rule (core.kick_metrics), the early
stop, the per-trial outcomes and the runner's rows (kickbench.batch_kicks). The
reasons for this design, against stepping MuJoCo Warp from a host loop, are in
docs/warp.md.

What differs from MJX (impl="jax"), all in backends/mjx_model.py and mjx_loop.py:
- the data: MuJoCo Warp keeps one pool of contacts for all the worlds of a call, so a
  batch program gets data whose pool holds (trials per device) x (contacts per world)
  (MjxModel.batch_data), and the per-world bounds are the most this scene can have
  (mjx_model.warp_sizes: MJX's static contact list and constraint rows), so that the
  pool holds every world's worst case and a trial's contacts never depend on the others
  (an overflow would still print MuJoCo Warp's warning: those stay on);
- the ball-robot touch reads the pooled contacts of its own world (its vmap lane).

Installs with ``pip install 'kickbench[warp]'`` (warp-lang; MuJoCo Warp itself comes
with mujoco-mjx, under mujoco.mjx.third_party). Runs on a CUDA GPU, and on Warp's CPU
device (slowly: tests/test_warp_parity.py).
"""
from __future__ import annotations

import os
from typing import Any

import numpy as np

from .mjx_backend import FIDELITY as MJX_FIDELITY
from .mjx_backend import MjxBackend

# MJX's, but for the contact solver: MuJoCo Warp's, with the contact pool bounded per world
FIDELITY: dict[str, str] = dict(MJX_FIDELITY, **{
    "contact model": "soft, elliptic cone, impratio 10, MuJoCo Warp's Newton (or CG) with the MJX backend's fixed "
                     "small iteration budget, float32; contacts and constraint rows bounded per world by the "
                     "scene's maximum (no overflow)"})

INSTALL_HINT = "pip install 'kickbench[warp]' (MuJoCo Warp comes with mujoco-mjx >= 3.17, warp-lang with its [warp] extra)"

def mjx_warp_pin() -> str | None:
    """The warp-lang version mujoco-mjx's [warp] extra pins (None: it pins none)."""
    import re
    from importlib.metadata import requires
    for req in requires("mujoco-mjx") or ():
        m = re.match(r"warp-lang\s*==\s*([^\s;]+)\s*;.*extra\s*==\s*['\"]warp['\"]", req)
        if m:
            return m.group(1)
    return None


# MuJoCo Warp prints a line from the device for every world and step that reaches its solver's
# iteration cap. With the fixed small budget (MjxOptions.iterations, float32) that is nearly every
# step by design, as on MJX, so those two warnings are off; the overflows (contacts, constraint
# rows, broadphase) still print.
QUIET_OVERFLOW = ("ITERATIONS", "LS_ITERATIONS")


def quiet_warp(warp) -> None:
    """No banner and no line per kernel module loaded: warp.config.quiet (warp-lang 1.18),
    log_level (1.20, where quiet is gone); warnings and errors still print."""
    warp.config.quiet = True
    if hasattr(warp, "LOG_WARNING"):
        warp.config.log_level = warp.LOG_WARNING


class WarpBackend(MjxBackend):
    """MjxBackend on MuJoCo Warp: the same options (MjxOptions: solver, iterations,
    line-search iterations, integrator, ...), devices, early stop, chunking and
    results (BatchResult); KICKBENCH_MJX_* settings apply to it too, with
    KICKBENCH_WARP_CHUNK for the trials per device and call.

    Option (scenario `[backend.warp]`, `--backend-option`): graph_mode, how the CUDA
    graph of each MuJoCo Warp call is captured (warp.JaxCallableGraphMode): "auto"
    (MJX's default: "warp" on a GPU, "jax" on the CPU), "warp" (Warp captures it and
    replays it while the call's buffers stay where they were), "warp_staged" (against
    staging buffers, for buffers that move), "jax" (XLA captures it as part of its own
    graphs) or "none" (kernels launched one by one); KICKBENCH_WARP_GRAPH_MODE sets it
    when the option is "auto"."""

    name = "warp"
    extra = "warp"
    impl = "warp"
    # MuJoCo Warp's kernels are foreign-function calls registered by the process, which an
    # exported program cannot carry: the warp loop is traced each run (backends/mjx_export.py)
    exports_programs = False
    GRAPH_MODES = ("auto", "warp", "warp_staged", "warp_staged_ex", "jax", "none")

    def __init__(self, options=None, device=None, devices=None, stop_check_ticks: int | None = None,
                 early_stop: bool | None = None, graph_mode: str = "auto") -> None:
        super().__init__(options, device=device, devices=devices, stop_check_ticks=stop_check_ticks,
                         early_stop=early_stop)
        mode = graph_mode.strip().lower()
        if mode == "auto":
            mode = os.environ.get("KICKBENCH_WARP_GRAPH_MODE", "auto").strip().lower() or "auto"
        if mode not in self.GRAPH_MODES:
            raise ValueError(f"warp graph_mode must be one of {', '.join(self.GRAPH_MODES)}, got {graph_mode!r}")
        self.graph_mode = mode
        self.chunk_per_device = int(os.environ.get("KICKBENCH_WARP_CHUNK", str(self.chunk_per_device)))
        self.chunk_size = self.chunk_per_device

    @classmethod
    def engine_version(cls) -> str:
        from importlib.metadata import version
        try:
            import warp
        except ImportError as e:
            raise ModuleNotFoundError(f"No module named 'warp' ({INSTALL_HINT})", name="warp") from e
        quiet_warp(warp)
        import jax
        import mujoco.mjx.warp as mjxw
        if not mjxw.WARP_INSTALLED or getattr(mjxw, "mujoco_warp", None) is None:
            raise ImportError(f"mujoco.mjx cannot load MuJoCo Warp ({INSTALL_HINT})")
        pinned = mjx_warp_pin()
        if pinned is not None and warp.__version__ != pinned:
            # measured: warp-lang 1.20.1 under mujoco-mjx 3.17 (built against 1.18.0) hands the
            # float32 loop float64 arrays, and the first kick metric fails to trace
            raise ImportError(f"warp-lang {warp.__version__} is installed, but mujoco-mjx {version('mujoco-mjx')} "
                              f"was built against warp-lang {pinned} (pip install warp-lang=={pinned}; {INSTALL_HINT})")
        return (f"MuJoCo Warp (mujoco-mjx {version('mujoco-mjx')} impl=warp), warp-lang {warp.__version__}, "
                f"jax {jax.__version__}")

    def _build_kwargs(self) -> dict[str, Any]:
        mode = None
        if self.graph_mode != "auto":
            import warp
            mode = getattr(warp.JaxCallableGraphMode, self.graph_mode.upper())
        return dict(impl="warp", graph_mode=mode)

    def build(self, scene, options=None) -> None:
        type(self).engine_version()  # a clear error when warp is missing (and the banner off)
        super().build(scene, options)
        mm = self.mjx_model
        o = mm.mx.opt
        from mujoco.mjx.warp import mjwp_types
        quiet = 0
        for flag in QUIET_OVERFLOW:
            quiet |= int(getattr(mjwp_types.OverflowType, flag))
        mx = mm.mx.replace(opt=o.replace(_impl=o._impl.replace(warn_overflow=int(o._impl.warn_overflow) & ~quiet)))
        object.__setattr__(mm, "mx", mx)

    def settings(self) -> dict[str, Any]:
        s = super().settings()
        mode = self.mjx_model.mx.opt._impl.graph_mode
        s.update(engine=self.engine_version(), graph_mode=getattr(mode, "name", str(mode)).lower())
        return s

    def _contacts(self) -> tuple[np.ndarray, np.ndarray]:
        """MjxBackend.observe's contacts from MuJoCo Warp's contact pool (one world: the
        first nacon contacts)."""
        w = self._d._impl
        n = int(np.asarray(w.nacon).reshape(-1)[0])
        return np.asarray(w.contact__geom)[:n], np.asarray(w.contact__dist)[:n] < 0.0


__all__ = ["FIDELITY", "WarpBackend"]
