"""Exported batch programs (backends/mjx_export.py, issue 15's warm compile): a program is
stored once, read back by a new store without tracing, gives the same results and result
structure, and a damaged file is replaced, not trusted. The kick loop itself is covered by
test_mjx_shard (a second process reads it back: the same rows bit for bit)."""
from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np
import pytest

jax = pytest.importorskip("jax")
pytest.importorskip("flatbuffers")
pytestmark = pytest.mark.engine("mjx")

from kickbench.backends.mjx_export import ProgramStore, program_digest  # noqa: E402


class Out(NamedTuple):
    total: object
    parts: dict


def _fn():
    traced = []

    @jax.jit
    def fn(x, params):
        traced.append(1)  # runs only while jax traces
        y = jax.numpy.sin(x) * params["gain"] + params["offset"]
        return Out(total=y.sum(), parts={"y": y, "none": None})
    return fn, traced


def _args():
    return (np.linspace(0.0, 1.0, 8, dtype=np.float32),
            {"gain": np.float32(2.0), "offset": jax.ShapeDtypeStruct((8,), np.float32)})


def test_a_stored_program_is_read_back_without_tracing(tmp_path):
    fn, traced = _fn()
    program, loaded = ProgramStore(tmp_path).compile(fn, _args(), "abc")
    assert not loaded and len(traced) == 1 and (tmp_path / "abc.jaxexport").exists()
    fn2, traced2 = _fn()
    again = ProgramStore(tmp_path)
    program2, loaded2 = again.compile(fn2, _args(), "abc")
    assert loaded2 and again.loads == 1 and traced2 == []
    x, off = np.linspace(0.0, 1.0, 8, dtype=np.float32), np.arange(8, dtype=np.float32)
    a, b = program(x, {"gain": np.float32(2.0), "offset": off}), program2(x, {"gain": np.float32(2.0), "offset": off})
    assert isinstance(b, Out) and set(b.parts) == {"y", "none"} and b.parts["none"] is None
    np.testing.assert_array_equal(np.asarray(a.parts["y"]), np.asarray(b.parts["y"]))
    np.testing.assert_allclose(np.asarray(b.parts["y"]), np.sin(x) * 2.0 + off, rtol=1e-6)


def test_a_damaged_file_is_exported_again(tmp_path):
    fn, _ = _fn()
    (tmp_path / "abc.jaxexport").write_bytes(b"not a program")
    store = ProgramStore(tmp_path)
    with pytest.warns(UserWarning, match="not used"):
        program, loaded = store.compile(fn, _args(), "abc")
    assert not loaded and store.stores == 1
    x = np.zeros(8, np.float32)
    assert float(program(x, {"gain": np.float32(1.0), "offset": np.ones(8, np.float32)}).total) == 8.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert ProgramStore(tmp_path).compile(_fn()[0], _args(), "abc")[1]  # the replacement loads


def test_the_digest_names_what_the_program_depends_on():
    devices = jax.devices()[:1]
    base = program_digest(("key", 1), "scene", devices)
    assert base == program_digest(("key", 1), "scene", devices)
    assert base != program_digest(("key", 2), "scene", devices)
    assert base != program_digest(("key", 1), "another scene", devices)
