"""Dask's overhead per trial (issue 13): the same scenario with the default process pool
(--jobs N) and with --cluster local:N, alternating order (A B B A ...), each a fresh
`kickbench run` subprocess into its own --out. Prints each run's command wall time
(with interpreter and cluster start-up) and run.json's wall_time_s (the trials alone:
from the first submission to the last row), and the ratios of the medians.

usage: python tools/bench_dask.py [--scenario paper_table1] [--trials 4] [--backend mujoco]
                                  [--workers 2] [--rounds 2] [--one-thread]

Dask's nanny starts each worker with OMP_NUM_THREADS=MKL_NUM_THREADS=OPENBLAS_NUM_THREADS=1
(distributed.nanny.pre-spawn-environ); the local pool's workers inherit the caller's
environment. --one-thread sets those three to 1 for both runs, so that the ratio is
Dask's own overhead and not the BLAS thread count.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def one(kind: str, args, out: Path) -> tuple[float, float, float, int]:
    flags = ["--jobs", str(args.workers)] if kind == "pool" else ["--cluster", f"local:{args.workers}"]
    cmd = [sys.executable, "-m", "kickbench.cli", "run", args.scenario, "--backend", args.backend,
           "--trials", str(args.trials), "--out", str(out), "--quiet", *flags]
    env = dict(os.environ, **({k: "1" for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
                              if args.one_thread else {}))
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)  # the run, its workers, Dask's scheduler
    if p.returncode not in (0, 1):  # 1: a trial failed (still a timing)
        sys.exit(f"{' '.join(cmd)}: exit {p.returncode}\n{p.stderr}")
    meta = json.loads((out / "run.json").read_text())
    return wall, float(meta["wall_time_s"]), cpu, int(meta["rows"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="paper_table1")
    ap.add_argument("--trials", type=int, default=4)
    ap.add_argument("--backend", default="mujoco")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--one-thread", action="store_true", help="OMP/MKL/OPENBLAS_NUM_THREADS=1 for both")
    args = ap.parse_args()
    times: dict[str, list[tuple[float, float, float]]] = {"pool": [], "dask": []}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for kind in (("pool", "dask") if r % 2 == 0 else ("dask", "pool")):
                wall, trials_wall, cpu, rows = one(kind, args, Path(tmp) / f"{kind}{r}")
                times[kind].append((wall, trials_wall, cpu))
                print(f"round {r} {kind:4s}: command {wall:7.2f} s  trials {trials_wall:7.2f} s  cpu {cpu:7.2f} s  "
                      f"({rows} rows, {trials_wall / rows:.3f} s/trial)", flush=True)
    med = {k: tuple(statistics.median(x[i] for x in v) for i in range(3)) for k, v in times.items()}
    print(f"\n{args.scenario} --trials {args.trials} on {args.backend}, {args.workers} workers, {args.rounds} rounds"
          f"{', one BLAS thread each' if args.one_thread else ''} (medians):")
    for k, label in (("pool", f"default pool --jobs {args.workers}"), ("dask", f"--cluster local:{args.workers}")):
        print(f"  {label:24s} command {med[k][0]:6.2f} s, trials {med[k][1]:6.2f} s, cpu {med[k][2]:6.2f} s")
    print(f"  dask / pool: command {med['dask'][0] / med['pool'][0]:.3f}, trials {med['dask'][1] / med['pool'][1]:.3f} "
          f"(wall overhead per trial {100 * (med['dask'][1] / med['pool'][1] - 1):+.1f} %), cpu "
          f"{med['dask'][2] / med['pool'][2]:.3f} ({(med['dask'][2] - med['pool'][2]) / rows:+.3f} cpu s per trial, "
          "start-up included)")


if __name__ == "__main__":
    main()
