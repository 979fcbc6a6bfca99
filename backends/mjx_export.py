"""The batch program kept on disk as exported StableHLO (jax.export), beside jax's cache.

jax's persistent compilation cache skips XLA's compile, but a warm process still traces and
lowers the whole closed loop to find its cache key: on jax's CPU, batch 2, 15.6 s of a 17.7 s
warm compile (docs/mjx.md, "The warm compile"). An exported program skips both: it is read
back (0.03 s), wrapped in a small jit whose lowering embeds it, and that wrapper's compile is
what the persistent cache then answers.

Every run goes through the exported program, cold or warm, so a warm run executes the same
StableHLO as the cold run that stored it. The file is keyed by a digest of everything the
program depends on (`program_digest`: the CompileKey, the scene, kickbench's own sources,
the versions of jax, jaxlib, mujoco and mujoco-mjx, the devices). Arguments and results
cross as flat lists of arrays, because the model's pytree types cannot be serialized. The
result's tree structure is pickled beside the program.

A file that cannot be read, or whose program fails to compile, is reported in one warning
and replaced.
"""
from __future__ import annotations

import hashlib
import os
import pickle
import warnings
from pathlib import Path
from typing import Any, Callable

SUFFIX = ".jaxexport"
FOLDER = "kickbench_programs"  # inside the persistent cache's folder
_SOURCE_DIGEST: str | None = None


def available() -> bool:
    """Exported programs serialize through flatbuffers, which jax does not require."""
    try:
        import flatbuffers  # noqa: F401
        from jax import export  # noqa: F401
    except ImportError:
        return False
    return True


def source_digest() -> str:
    """sha256 over kickbench's Python sources (core/, backends/ and the package's own
    modules): a changed controller, servo, trial rule or loop makes a new program."""
    global _SOURCE_DIGEST
    if _SOURCE_DIGEST is None:
        root = Path(__file__).resolve().parents[1]
        h = hashlib.sha256()
        for path in sorted(p for d in ("core", "backends", "kickbench") for p in (root / d).rglob("*.py")):
            h.update(str(path.relative_to(root)).encode())
            h.update(path.read_bytes())
        _SOURCE_DIGEST = h.hexdigest()
    return _SOURCE_DIGEST


def program_digest(key: Any, scene: Any, devices) -> str:
    """What a stored program depends on, hashed: the CompileKey (controller, robot, servo,
    shapes, options, timestep, dtype, device ids, early stop), the scene, the sources, the
    versions and the devices' platform and kind."""
    from importlib.metadata import version

    import jax
    h = hashlib.sha256()
    versions = [jax.__version__] + [version(p) for p in ("jaxlib", "mujoco", "mujoco-mjx")]
    for part in (repr(key), repr(scene), source_digest(), repr(versions),
                 repr([(d.platform, d.device_kind) for d in devices])):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:32]


class FlatProgram:
    """A compiled exported program called with the original (pytree) arguments."""

    def __init__(self, compiled, out_tree):
        self.compiled, self.out_tree = compiled, out_tree

    def __call__(self, *args):
        import jax
        return jax.tree_util.tree_unflatten(self.out_tree, self.compiled(*jax.tree_util.tree_leaves(args)))

    def memory_analysis(self):
        return self.compiled.memory_analysis()


class ProgramStore:
    """Exported batch programs in `folder` (one file per program digest)."""

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)
        self.loads = 0  # programs read back instead of traced, this process
        self.stores = 0

    def path(self, digest: str) -> Path:
        return self.folder / f"{digest}{SUFFIX}"

    def compile(self, fn: Callable, args: tuple, digest: str):
        """(FlatProgram, loaded): `fn` (a jitted function of `args`, pytrees of arrays or
        ShapeDtypeStructs) compiled from the stored program when there is one, else
        exported, stored and compiled."""
        import jax
        from jax import export
        leaves, in_tree = jax.tree_util.tree_flatten(args)
        path = self.path(digest)
        if path.exists():
            try:
                with open(path, "rb") as f:
                    out_tree = pickle.load(f)
                    exported = export.deserialize(bytearray(f.read()))
                program = FlatProgram(jax.jit(exported.call).lower(*leaves).compile(), out_tree)
                self.loads += 1
                return program, True
            except Exception as e:  # a truncated or foreign file: export it again
                warnings.warn(f"kickbench: stored MJX program {path} not used ({type(e).__name__}: {e}); "
                              "exporting it again", stacklevel=3)
        box = {}

        def flat(*xs):
            out = fn(*jax.tree_util.tree_unflatten(in_tree, xs))
            result, box["out_tree"] = jax.tree_util.tree_flatten(out)
            return result

        try:
            exported = export.export(jax.jit(flat))(*leaves)
            blob = exported.serialize()
        except Exception as e:  # e.g. a custom call jax.export does not vouch for: trace as before
            warnings.warn(f"kickbench: MJX program not exported ({type(e).__name__}: {str(e)[:300]}); "
                          "it is traced on every run", stacklevel=3)
            return fn.lower(*args).compile(), False
        program = FlatProgram(jax.jit(exported.call).lower(*leaves).compile(), box["out_tree"])
        self._write(path, box["out_tree"], blob)
        return program, False

    def _write(self, path: Path, out_tree, blob: bytes) -> None:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f".{path.name}.{os.getpid()}")
            with open(tmp, "wb") as f:
                pickle.dump(out_tree, f)
                f.write(blob)
            os.replace(tmp, path)  # another process writing the same program writes the same bytes
            self.stores += 1
        except OSError as e:
            warnings.warn(f"kickbench: MJX program not stored ({path}: {e})", stacklevel=3)
