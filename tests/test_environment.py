"""The installed engines are whole: a broken install fails here by name, instead of
turning into skipped tests or an AttributeError deep inside an engine's import."""
import importlib
import importlib.metadata as md
import os

import pytest


def _dist_version(name: str) -> str | None:
    try:
        return md.version(name)
    except md.PackageNotFoundError:
        return None


def test_mujoco_dists_agree():
    # mujoco >= 4 is split: the `mujoco` dist is a shim over `mujoco-core`, and both write the
    # `mujoco` package. Versions that differ mean one overwrote the other's files (pip falling
    # back to an older `mujoco` when a newer one's dependencies are missing: pyproject's cap).
    core, shim = _dist_version("mujoco-core"), _dist_version("mujoco")
    if core is None or shim is None:
        pytest.skip(f"not the split install (mujoco {shim}, mujoco-core {core}): nothing to compare")
    assert int(shim.split(".")[0]) >= 4, (
        f"mujoco {shim} (monolithic) is installed beside mujoco-core {core}: both write the `mujoco` "
        "package; reinstall with `pip install --force-reinstall 'kickbench[mujoco,test]'`")
    assert core == shim, f"mujoco {shim} and mujoco-core {core} differ: install them at one version"
    assert importlib.import_module("mujoco").__version__ == core


def _required() -> list[str]:
    return os.environ.get("KICKBENCH_REQUIRE", "").replace(",", " ").split()


@pytest.mark.parametrize("module", _required() or [pytest.param(None, marks=pytest.mark.skip(
    reason="KICKBENCH_REQUIRE is not set (make test sets it to what its install provides)"))])
def test_required_module_imports(module):
    # make test installs these; a failed import there would otherwise skip their tests silently
    try:
        importlib.import_module(module)
    except Exception as err:  # an engine's import can fail with any error, not only ImportError
        pytest.fail(f"KICKBENCH_REQUIRE names {module!r}, which does not import: {type(err).__name__}: {err}")


def test_mjx_takes_the_installed_mujoco_model():
    # mujoco-mjx asks only for a minimum mujoco, so pip may pair it with a newer mujoco whose
    # model it cannot read (mujoco-mjx 3.17 with mujoco 4.1: no geom_solmix): every MJX and Warp
    # test would then error in put_model. pyproject caps mujoco for that pairing.
    mujoco = pytest.importorskip("mujoco")
    try:
        from mujoco import mjx
    except ImportError as err:
        pytest.skip(f"mujoco.mjx is not installed: {err}")
    m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><body><freejoint/><geom size=".1"/></body>'
                                       '</worldbody></mujoco>')
    try:
        mx = mjx.put_model(m)
    except Exception as err:
        pytest.fail(f"mujoco-mjx {_dist_version('mujoco-mjx')} cannot read a mujoco {mujoco.__version__} model "
                    f"({type(err).__name__}: {err}): install the pair pyproject allows "
                    "(pip install --force-reinstall 'kickbench[mjx,test]')")
    assert mx.nq == m.nq == 7
