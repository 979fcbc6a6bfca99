"""MJX across devices (issue 13): the batch sharded over jax devices (one program:
jax.shard_map over a one-axis Mesh), padded to a multiple of the device count, and jax's
persistent compilation cache (issue 15).

jax on CPU shows 4 devices with XLA_FLAGS=--xla_force_host_platform_device_count=4, which must
be set before jax starts: each run is a subprocess (the 4-device and the 1-device one run
side by side, each compiling its program). 7 kick trials (the batch is padded to 8 on 4
devices) with a short walk (only the feet colliding with the floor: a little less to
compile), 2 trials per device and call (KICKBENCH_MJX_CHUNK=2): on 4 devices one call, on 1
device four (the last padded). The rows agree to float32 rounding, not bit for bit: XLA
compiles the per-device program of a 4-partition (SPMD) program differently from a 1-device
program (optimized HLO of the two differs in loop-carry order and fusion; both are
deterministic), and a kick amplifies last bits (docs/mjx.md, "Devices"). Every discrete column
(case, placement, ok, fell, contact, contacts, rest) must be equal and every number equal to
1e-3 relative (observed: 2e-5, 5e-4 for a direction error of 0.15 deg). A third process reads
the 1-device run's compilation cache: no XLA compile, the same rows bit for bit. The cache is
the one every MJX test uses (KICKBENCH_JAX_CACHE, default ~/.cache/kickbench/jax; a temporary
folder if that is off), so a second run of the suite compiles nothing here."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("jax")
pytest.importorskip("mujoco.mjx")

pytestmark = pytest.mark.engine("mjx")
ROOT = Path(__file__).resolve().parents[1]
TIMING = {"wall_time_s", "real_time_factor"}

SCRIPT = r"""
import json, sys, time
from dataclasses import asdict, replace
import jax
from jax import monitoring
events = []
monitoring.register_event_listener(lambda name, **kw: events.append(name))
from kickbench.backends.mjx_backend import MjxBackend, MjxOptions
from kickbench.runner import Cell, run_batched
from kickbench.scenario import load
from kickbench.trials import scene_for
sc = load(sys.argv[1])
sc = replace(sc, kick_gait=replace(sc.kick_gait, steps_before=1, walk_after_s=0.2, timeout_s=3.0))
cells = [Cell("mjx", k.name, p, 0) for k in sc.kicks for p in range(4)][:7]
out = {"jax_devices": len(jax.devices())}
for n in map(int, sys.argv[2].split(",")):
    be = MjxBackend(MjxOptions(robot_floor_geoms="feet"), devices=n)
    be.build(scene_for(sc))
    e0 = len(events)
    t = time.perf_counter()
    rows = list(run_batched(be, sc, cells))
    ev = events[e0:]
    out[n] = dict(rows=[asdict(r) for r in rows], wall=time.perf_counter() - t, compile=sum(be.compile_times.values()),
                  devices=[str(d) for d in be.devices], chunk=be.chunk_size, cache=be.compile_cache,
                  loads=be.program_store.loads, stores=be.program_store.stores,
                  requests=ev.count("/jax/compilation_cache/compile_requests_use_cache"),
                  hits=ev.count("/jax/compilation_cache/cache_hits"))
print("RESULT " + json.dumps(out))
"""


def _start(counts: str, cache: Path | None) -> subprocess.Popen:
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu",
               KICKBENCH_MJX_CHUNK="2")
    if cache is not None:
        env["KICKBENCH_JAX_CACHE"] = str(cache)
    for k in ("KICKBENCH_MJX_DEVICES", "KICKBENCH_MJX_EARLY_STOP", "KICKBENCH_MJX_STOP_TICKS"):
        env.pop(k, None)
    return subprocess.Popen([sys.executable, "-c", SCRIPT, str(ROOT / "scenarios" / "placement_mjx.toml"), counts],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(p: subprocess.Popen) -> dict:
    try:
        stdout, stderr = p.communicate(timeout=600)
    except subprocess.TimeoutExpired:
        p.kill()
        raise
    assert p.returncode == 0, stderr[-3000:]
    line = next(x for x in stdout.splitlines() if x.startswith("RESULT "))
    out = json.loads(line[len("RESULT "):])
    for k, v in out.items():
        if k != "jax_devices":
            print(f"{k} device(s) {v['devices']}: chunk {v['chunk']}, compile {v['compile']:.1f} s, "
                  f"wall {v['wall']:.1f} s, cache requests {v['requests']} hits {v['hits']}")
    return out


def _strip(rows: list[dict]) -> list[str]:
    return [json.dumps({k: v for k, v in r.items() if k not in TIMING}, sort_keys=True) for r in rows]


def _close(a: dict, b: dict) -> dict:
    """The columns (not timing) where rows a and b differ beyond float32 rounding."""
    bad = {}
    for k, x in a.items():
        y = b[k]
        if k in TIMING or x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y)):
            continue
        if isinstance(x, float) and isinstance(y, float) and abs(x - y) <= 1e-3 * max(abs(x), abs(y)) + 1e-4:
            continue
        bad[k] = (x, y)
    return bad


@pytest.fixture(scope="module")
def sharded(tmp_path_factory):
    """The 4-device and the 1-device run, side by side."""
    off = os.environ.get("KICKBENCH_JAX_CACHE", "x").strip().lower() in ("", "0", "off", "none")
    cache = tmp_path_factory.mktemp("jax_cache") if off else None
    procs = {n: _start(n, cache) for n in ("4", "1")}
    out = {n: _finish(p) for n, p in procs.items()}
    assert all(o["jax_devices"] == 4 for o in out.values())
    return {n: o[n] for n, o in out.items()}, cache


def test_sharded_rows_equal_one_device(sharded):
    out, _ = sharded
    four, one = out["4"], out["1"]
    assert len(four["devices"]) == 4 and len(one["devices"]) == 1
    assert four["chunk"] == 8 and one["chunk"] == 2  # 2 trials per device and call
    assert len(four["rows"]) == len(one["rows"]) == 7  # the padding (an eighth lane) dropped
    assert [(r["case"], r["placement"]) for r in four["rows"]] == [(r["case"], r["placement"]) for r in one["rows"]]
    assert all(r["ok"] for r in four["rows"])
    assert any(r["contact"] for r in one["rows"]), "the short walk still kicks"
    assert [_close(a, b) for a, b in zip(four["rows"], one["rows"])] == [{}] * 7
    same = sum(x == y for x, y in zip(_strip(four["rows"]), _strip(one["rows"])))
    print(f"{same} of 7 rows bit-identical on 4 devices and on 1")
    assert four["requests"] >= 1 and one["requests"] >= 1  # the persistent cache is on (and now holds both)
    assert four["cache"] == one["cache"] and any(Path(one["cache"]).iterdir())


def test_second_process_reads_the_compilation_cache(sharded):
    """The same shapes in a new process: the program is read back exported (no tracing,
    backends/mjx_export.py) and its compile comes from the cache, rows unchanged."""
    out, cache = sharded
    again = _finish(_start("1", cache))["1"]
    assert again["cache"] == out["1"]["cache"]
    assert again["requests"] >= 1 and again["hits"] == again["requests"]
    assert again["loads"] >= 1 and again["stores"] == 0
    assert _strip(again["rows"]) == _strip(out["1"]["rows"])
