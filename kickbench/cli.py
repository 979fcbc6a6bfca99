"""kickbench command line: run scenarios, list backends and scenarios, write reports."""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from . import tables
from .scenario import ScenarioError, load

def _scenario_dir() -> Path:
    """The shipped scenarios: package data of kickbench.scenarios, in a wheel or a checkout."""
    from importlib.resources import files
    return Path(str(files("kickbench.scenarios")))


SCENARIO_DIR = _scenario_dir()


def _resolve(path: str) -> Path:
    p = Path(path)
    if p.exists() or p.suffix:
        return p
    return SCENARIO_DIR / f"{path}.toml"


EXIT_OK, EXIT_TRIAL_FAILED, EXIT_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


def resume_command(argv: list[str]) -> str:
    """The command line that resumes an interrupted run: the same arguments less --rerun
    (which would start over) and --rerun-failed (the failed rows it removed rerun anyway)."""
    import os
    import shlex
    prog = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ""
    head = ["kickbench"] if prog == "kickbench" else [sys.executable, "-m", "kickbench.cli"]
    return shlex.join(head + [a for a in argv if a not in ("--rerun", "--rerun-failed")])


def _option_value(text: str):
    """A --backend-option value: a TOML scalar (10, 0.5, true, "x") when it reads as one,
    else the text itself (PGS)."""
    import tomllib
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
    return value if isinstance(value, (bool, int, float, str)) else text


def backend_option_overrides(sc, backends: list[str], specs: list[str]):
    """`sc` with the --backend-option BACKEND.KEY=VALUE (or KEY=VALUE when one backend
    runs) settings merged over its [backend.<name>] tables, each checked against the
    backend's constructor options (ValueError naming the option and what is allowed)."""
    from .backends.registry import check_options
    from .scenario import backend_options_tuple

    merged = {b: sc.options_for(b) for b, _ in sc.backend_options}
    for spec in specs:
        key, eq, text = spec.partition("=")
        if not eq or not key.strip():
            raise ValueError(f"--backend-option {spec!r}: expected KEY=VALUE or BACKEND.KEY=VALUE")
        name, dot, key = key.strip().rpartition(".")
        if not dot:
            if len(backends) != 1:
                raise ValueError(f"--backend-option {spec!r}: this run has the backends {', '.join(backends)}: "
                                 f"name one, BACKEND.{key}=VALUE")
            name = backends[0]
        elif name not in backends:
            raise ValueError(f"--backend-option {spec!r}: backend {name!r} is not run here (the run's backends: "
                             f"{', '.join(backends)})")
        merged.setdefault(name, {})[key] = _option_value(text)
    for name in list(merged):
        merged[name] = check_options(name, merged[name], "--backend-option")
    return dataclasses.replace(sc, backend_options=backend_options_tuple(merged))


def cmd_run(args) -> int:
    from .backends.registry import BackendUnavailable, backend_info
    from .runner import run

    try:
        sc = load(_resolve(args.scenario))
    except ScenarioError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    backends = args.backend or list(sc.backends)
    twice = sorted({b for b in backends if backends.count(b) > 1})
    if twice:
        print(f"error: --backend {twice[0]!r} is given {backends.count(twice[0])} times: name each backend once",
              file=sys.stderr)
        return 2
    if args.rerun and (args.rerun_failed or args.append_new):
        flag = "--rerun-failed" if args.rerun_failed else "--append-new"
        print(f"error: --rerun starts over (deleting --out's rows): {flag} keeps them; give one of the two",
              file=sys.stderr)
        return 2
    if (args.rerun_failed or args.append_new) and args.out is None:
        print(f"error: {'--rerun-failed' if args.rerun_failed else '--append-new'} needs --out (the results "
              "directory whose rows it keeps)", file=sys.stderr)
        return 2
    if args.out is not None and not args.out.strip():
        print(f"error: --out {args.out!r}: expected a directory path (leave --out out to write nothing)", file=sys.stderr)
        return 2
    for b in backends:
        try:
            info = backend_info(b)
        except BackendUnavailable as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        if not info.available:
            print(f"error: backend {b!r} is unavailable: {info.version}", file=sys.stderr)
            return 2
    from .scenario import check_backend_cases
    try:  # the same check the scenario's own backends list gets, for --backend overrides
        check_backend_cases(sc.path, backends, sc.walks, sc.kicks)
    except ScenarioError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.backend_option:
        try:
            sc = backend_option_overrides(sc, backends, args.backend_option)
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    from .backends.registry import get_backend
    for b in backends:  # a constructor refusing an option's value: one line, before anything runs
        if sc.options_for(b):
            try:
                get_backend(b, sc.options_for(b))
            except (TypeError, ValueError) as e:
                print(f"error: backend {b!r} refused its options {sc.options_for(b)} ([backend.{b}] in {sc.path}, "
                      f"--backend-option): {e}", file=sys.stderr)
                return 2
    local_cluster = None
    if args.scheduler is not None and args.cluster is not None:
        print("error: --scheduler uses a running Dask cluster, --cluster local:N starts one: give one of the two",
              file=sys.stderr)
        return 2
    if args.scheduler is not None or args.cluster is not None:
        flag = "--scheduler" if args.scheduler is not None else "--cluster"
        from .runner import _is_batched
        batched = [b for b in backends if _is_batched(b)]
        if batched:
            print(f"error: {flag}: backend {batched[0]!r} batches trials on this host's accelerator and runs "
                  "locally: leave {flag} out for it (CPU backends only on Dask)".replace("{flag}", flag), file=sys.stderr)
            return 2
        if args.cluster is not None:
            from .cluster import ClusterError, parse_cluster
            try:
                local_cluster = parse_cluster(args.cluster)
            except ClusterError as e:
                print(f"error: {e}", file=sys.stderr)
                return 2
        elif "://" not in args.scheduler and not args.scheduler.strip():
            print("error: --scheduler: expected an address such as tcp://HOST:8786", file=sys.stderr)
            return 2
    if args.timeout is not None:
        if not sc.kicks or sc.kick_gait is None:
            print(f"error: --timeout: {sc.path} has no kick trials ([kick_gait] timeout_s)", file=sys.stderr)
            return 2
        sc = dataclasses.replace(sc, kick_gait=dataclasses.replace(sc.kick_gait, timeout_s=args.timeout))
    trials = args.trials or sc.trials
    out = Path(args.out) if args.out else None
    from .results import ResultsError
    from .runner import RunInterrupted
    try:
        rows = run(sc, backends, trials, args.jobs, out, progress=not args.quiet, rerun=args.rerun,
                   rerun_failed=args.rerun_failed, append_new=args.append_new, scheduler=args.scheduler,
                   local_cluster=local_cluster)
    except ResultsError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except RunInterrupted as e:
        if out is None:
            print(f"interrupted ({e.signame}): {e.done} of {e.total} trials finished, nothing saved (no --out); "
                  f"run again with --out DIR to make a run resumable", file=sys.stderr)
        else:
            print(f"interrupted ({e.signame}): {e.done} of {e.total} trials on disk in {out / 'trials.csv'}; "
                  f"resume with: {resume_command(args.argv)}", file=sys.stderr)
        return EXIT_INTERRUPTED
    print(tables.summary(sc, rows))
    if out is not None:
        print(f"\nrows: {out / 'trials.csv'}  run info: {out / 'run.json'}")
    return 0 if all(r.ok for r in rows) else 1


def cmd_backends(args) -> int:
    from .backends.registry import list_backends
    print(f"{'backend':10s} {'state':12s} {'extra':10s} version / reason")
    for info in list_backends():
        state = "available" if info.available else "unavailable"
        print(f"{info.name:10s} {state:12s} {info.extra:10s} {info.version}")
    return 0


def cmd_scenarios(args) -> int:
    for p in sorted(SCENARIO_DIR.glob("*.toml")):
        try:
            sc = load(p)
            print(f"{p.stem:24s} {sc.description}")
        except ScenarioError as e:
            print(f"{p.stem:24s} INVALID: {e}")
    return 0


def _size(text: str) -> tuple[int, int]:
    w, x, h = text.lower().partition("x")
    if not x or not w.isdigit() or not h.isdigit():
        raise argparse.ArgumentTypeError(f"{text!r}: expected WIDTHxHEIGHT, e.g. 640x480")
    return int(w), int(h)


def cmd_render(args) -> int:
    import os
    os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco
    from . import render
    if not args.mp4 and not args.gif:
        print("error: give --mp4 OUT.mp4 and/or --gif OUT.gif", file=sys.stderr)
        return 2
    try:
        if args.mp4:
            render.check_even(args.size, "--size")
            render._imageio_ffmpeg()
        trial = render.load_trial(Path(args.dir), args.case, args.trial, args.engine, args.placement)
        render.check_rendering(trial.sc)  # EGL present? (one line if not, before simulating)
        replay = render.resimulate(trial)
        print(f"re-simulated {render.describe(replay)}")
        for note in replay.notes:
            print(f"warning: {note}", file=sys.stderr)
        if args.mp4:
            n = render.write_mp4(Path(args.mp4), render.render_frames(replay, args.fps, args.size, args.start, args.end),
                                 args.fps, args.size)
            print(f"wrote {args.mp4} ({n} frames at {args.fps:g} fps, {args.size[0]}x{args.size[1]})")
        if args.gif:
            n = render.write_gif(Path(args.gif), render.render_frames(replay, args.gif_fps, args.gif_size, args.start,
                                                                      args.end), args.gif_fps,
                                 comment=render.describe(replay))
            mb = Path(args.gif).stat().st_size / 2**20
            print(f"wrote {args.gif} ({n} frames at {args.gif_fps:g} fps, {args.gif_size[0]}x{args.gif_size[1]}, "
                  f"{mb:.2f} MB)")
            if mb > render.GIF_MAX_BYTES / 2**20:
                print(f"warning: {args.gif} is over 2 MB: a shorter --start/--end, a smaller --gif-size or "
                      "--gif-fps makes it smaller", file=sys.stderr)
    except render.RenderError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


def cmd_report(args) -> int:
    from .report import write_report
    if args.gifs:
        import os
        os.environ.setdefault("MUJOCO_GL", "egl")
        from .render import RenderError, RenderUnavailable, report_gifs
        try:
            report_gifs(Path(args.dir), log=lambda line: print(line, file=sys.stderr if line.startswith("warning") else
                                                               sys.stdout))
        except RenderUnavailable as e:  # the report goes on without them
            print(f"warning: no GIFs: {e}", file=sys.stderr)
        except RenderError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    try:
        path = write_report(Path(args.dir), require_run_json=True)
    except (OSError, ValueError) as e:  # ResultsError is a ValueError: one line, exit 2
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    from .runner import default_jobs

    ap = argparse.ArgumentParser(prog="kickbench", description=__doc__)
    from .results import kickbench_version
    ap.add_argument("--version", action="version", version=f"kickbench {kickbench_version()}")
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run a scenario's benchmark matrix")
    r.add_argument("scenario", help="scenario file, or the name of a shipped scenario")
    r.add_argument("--backend", action="append", help="backend name (repeatable); default: the scenario's")
    r.add_argument("--trials", type=int, help="trials per cell (overrides the scenario)")
    r.add_argument("--timeout", type=float, help="kick trials end at this sim time, s (overrides [kick_gait] timeout_s; "
                   "MJX simulates at most that long and stops a batch once every trial has rested or fallen)")
    r.add_argument("--jobs", type=int, default=default_jobs(), help="parallel processes (default: all cores)")
    r.add_argument("--out", help="directory for trials.csv and run.json (resumable)")
    r.add_argument("--rerun", action="store_true",
                   help="start over: delete --out's trials.csv and run.json (a resume refuses rows of another "
                        "scenario content, kickbench version or engine version)")
    r.add_argument("--rerun-failed", action="store_true",
                   help="remove --out's failed rows (ok=false: errors, diverged, WorkerDied) from trials.csv and run "
                        "those trials again; the other rows are kept")
    r.add_argument("--append-new", action="store_true",
                   help="accept an --out of another scenario content (e.g. a case added): keep its rows as they are "
                        "and run only the trials not on disk; the file then mixes scenario versions (a warning, "
                        "run.json's content_hashes, the report's top say so)")
    r.add_argument("--scheduler", metavar="ADDRESS",
                   help="run every trial on this running Dask cluster, e.g. tcp://HOST:8786 (kickbench[dask]; "
                        "CPU backends; docs/cluster.md)")
    r.add_argument("--cluster", metavar="local[:N]",
                   help="start a Dask LocalCluster of N worker processes (default: all cores) and run on it")
    r.add_argument("--backend-option", action="append", metavar="[BACKEND.]KEY=VALUE",
                   help="a backend constructor option (repeatable), over the scenario's [backend.<name>] table; "
                        "BACKEND. may be left out when one backend runs; VALUE is read as TOML (10, 0.5, true), "
                        "else as text. The options change rows: they are part of the scenario content (resume)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_run)
    sub.add_parser("backends", help="list backends, their state and engine version").set_defaults(func=cmd_backends)
    sub.add_parser("scenarios", help="list the shipped scenarios").set_defaults(func=cmd_scenarios)
    rep = sub.add_parser("report", help="write DIR/report.md and plots from DIR/trials.csv")
    rep.add_argument("dir")
    rep.add_argument("--gifs", action="store_true",
                     help="first render DIR/kick_<case>.gif for each kick case (its first trial on the run's first "
                          "backend, from 1 s before the kick step, 320x240 at 15 fps; see `kickbench render`), "
                          "which the report embeds; without EGL a warning line, and the report is written anyway")
    rep.set_defaults(func=cmd_report)
    ren = sub.add_parser(
        "render", help="re-simulate one recorded kick trial and write it as an MP4 and/or GIF",
        description="Re-simulate one kick trial of a results directory (the scenario from its run.json, the seed, "
                    "case, placement and trial from its trials.csv row: the same experiment, its ball distance "
                    "checked against the recorded one) and draw it offscreen with MuJoCo's renderer (MUJOCO_GL=egl), "
                    "the camera following the ball. MuJoCo trials are re-simulated and drawn on MuJoCo; MJX trials "
                    "are re-simulated on CPU MuJoCo with the same placement and seed; PyBullet and DART trials are "
                    "re-simulated on their own engine, and the robot's joint angles, trunk pose and ball position "
                    "recorded there are replayed in MuJoCo's renderer, on the model built from the same robot "
                    "description. MP4: imageio-ffmpeg (pip install 'kickbench[render]'); GIF: Pillow. Needs EGL.")
    ren.add_argument("dir", metavar="RUN_DIR", help="results directory (trials.csv, run.json)")
    ren.add_argument("--case", required=True, help="kick case name")
    ren.add_argument("--trial", type=int, required=True, help="trial index")
    ren.add_argument("--engine", help="the row's backend (needed when the case ran on several)")
    ren.add_argument("--placement", type=int, help="placement index (needed when the trial ran at several)")
    ren.add_argument("--mp4", metavar="OUT.mp4", help="write an H.264 MP4 here")
    ren.add_argument("--gif", metavar="OUT.gif", help="write an animated GIF here (small: see --gif-size, --gif-fps)")
    ren.add_argument("--fps", type=float, default=30.0, help="MP4 frames per second (default 30)")
    ren.add_argument("--size", type=_size, default=(640, 480), help="MP4 WIDTHxHEIGHT (default 640x480)")
    ren.add_argument("--gif-fps", type=float, default=15.0, help="GIF frames per second (default 15)")
    ren.add_argument("--gif-size", type=_size, default=(320, 240), help="GIF WIDTHxHEIGHT (default 320x240)")
    ren.add_argument("--start", type=float, default=0.0, help="first frame's sim time, s (default 0)")
    ren.add_argument("--end", type=float, help="end of the video, sim time s (default: the trial's end)")
    ren.set_defaults(func=cmd_render)
    argv = list(sys.argv[1:] if argv is None else argv)
    args = ap.parse_args(argv)
    args.argv = argv
    if getattr(args, "trials", None) is not None and args.trials < 1:
        ap.error("--trials must be >= 1")
    if getattr(args, "timeout", None) is not None and not 2.0 <= args.timeout <= 300.0:
        ap.error("--timeout must be from 2 to 300 s")
    if getattr(args, "jobs", 1) < 1:
        ap.error("--jobs must be >= 1")
    if args.cmd == "render":
        if args.fps <= 0 or args.gif_fps <= 0:
            ap.error("--fps and --gif-fps must be > 0")
        if args.start < 0 or (args.end is not None and args.end <= args.start):
            ap.error("--start must be >= 0 and --end after it")
    try:
        return args.func(args)
    except KeyboardInterrupt:  # Ctrl-C before a run started (loading, engine look-ups): nothing was written
        print("interrupted (SIGINT) before any trial ran", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
