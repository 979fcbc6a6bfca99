"""Offscreen MuJoCo rendering (MUJOCO_GL=egl): a filmstrip PNG of a trial, and kick videos of
recorded trials (`kickbench render RUN_DIR --case NAME --trial I --mp4 OUT.mp4 / --gif OUT.gif`,
`kickbench report DIR --gifs`).

A recorded trial is rebuilt from its run directory: the scenario from run.json (the content
the row ran, `scenario_from_dict`), the case, placement, trial index and seed from its
trials.csv row. A trial's randomization depends only on those, so re-simulating it is the
same experiment; its ball distance is checked against the recorded one (a warning when they
differ). How each engine's trial is drawn:

- MuJoCo: re-simulated on MuJoCo, every recorded state drawn by MuJoCo's renderer.
- MJX: re-simulated on CPU MuJoCo with the same placement and seed (MJX's float32 GPU batch is
  not replayed: the distance differs from the recorded one by MJX's numerics, and a note says so).
- PyBullet, DART (and any other backend): re-simulated on their own engine; the robot's joint
  angles, trunk pose and ball position are recorded at every observation (each 10 ms control
  tick, each physics step near the kick) and replayed in MuJoCo's renderer, on the MuJoCo model
  built from the same robot description (core.mjcf). The ball's spin is not replayed (it is a
  plain sphere).

The camera follows the ball once it is placed (before: the robot), looking from the side of
the kick's heading, and backs off as the ball rolls away so the robot stays in view. MP4s are
written with imageio-ffmpeg (`pip install 'kickbench[render]'`), GIFs with Pillow (small:
320x240 at 15 fps by default). Rendering needs EGL (libEGL and a driver: a GPU's or Mesa's);
without it `RenderUnavailable` says so in one line, and nothing else of kickbench needs it.
"""
from __future__ import annotations

import bisect
import dataclasses
import json
import math
import os
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

GIF_SIZE = (320, 240)
GIF_FPS = 15
GIF_MAX_BYTES = 2 * 1024 * 1024
MP4_SIZE = (640, 480)
MP4_FPS = 30
# Engines drawn from their own re-simulation, the others re-simulated on (and drawn by) MuJoCo.
RESIMULATE_ON = {"mjx": "mujoco", "warp": "mujoco"}
EGL_HINT = ("kickbench render draws with MuJoCo offscreen through EGL (MUJOCO_GL=egl): it needs libEGL and "
            "a driver (a GPU's, or Mesa's llvmpipe)")


class RenderError(ValueError):
    """A trial that cannot be rendered as asked (one line, exit 2)."""


class RenderUnavailable(RenderError):
    """Rendering cannot run here: no EGL, or no video writer installed."""


# --- the recorded trial ---------------------------------------------------------------
def _build(tp, value):
    """`value` (JSON: dicts, lists, scalars) as type `tp` (dataclasses, tuples, unions)."""
    if value is None:
        return None
    if dataclasses.is_dataclass(tp):
        hints = typing.get_type_hints(tp)
        return tp(**{f.name: _build(hints[f.name], value[f.name]) for f in dataclasses.fields(tp)
                     if f.name in value})
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        return _build(inner[0], value) if len(inner) == 1 else value
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_build(args[0], v) for v in value)
        return tuple(_build(a, v) for a, v in zip(args, value))
    if tp is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, list):  # Any: a backend option's list value, frozen as the parser does
        return tuple(_build(typing.Any, v) for v in value)
    return value


def scenario_from_dict(data: dict):
    """The Scenario whose dataclasses.asdict (as JSON) is `data`: run.json's `scenario`.
    Keys the current Scenario lacks are ignored, missing ones take their defaults."""
    from .scenario import Scenario
    return _build(Scenario, data)


@dataclass
class RecordedTrial:
    """One trials.csv row and the scenario content it ran."""

    directory: Path
    sc: typing.Any  # kickbench.scenario.Scenario
    row: typing.Any  # kickbench.results.TrialRow
    engine_version: str  # run.json's engine version of the row's backend
    notes: list[str] = field(default_factory=list)  # warnings about the rebuild

    @property
    def engine(self) -> str:
        return self.row.backend

    @property
    def simulated_on(self) -> str:
        return RESIMULATE_ON.get(self.row.backend, self.row.backend)


def _run_json(directory: Path) -> dict:
    path = directory / "run.json"
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RenderError(f"{path}: missing: rendering rebuilds the trial from the run's record "
                          "(`kickbench run SCENARIO --out DIR` writes it)") from None
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise RenderError(f"{path}: not a readable run.json ({e})") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("scenario"), dict):
        raise RenderError(f"{path}: holds no scenario record")
    return meta


def load_trial(directory: Path, case: str, trial: int, engine: str | None = None,
               placement: int | None = None) -> RecordedTrial:
    """The row of `case`, trial `trial` (and `placement`, `engine`: needed only where the
    run has several) in DIR/trials.csv, with the scenario it ran (run.json; a row of an
    earlier content, --append-new, gets that content from previous_scenarios)."""
    from .results import ResultsError, content_hash, read_rows_strict
    from .seeds import trial_seed

    directory = Path(directory)
    if not directory.is_dir():
        raise RenderError(f"{directory}: no such results directory")
    try:
        rows = read_rows_strict(directory / "trials.csv")
    except FileNotFoundError:
        raise RenderError(f"{directory / 'trials.csv'}: no trials.csv") from None
    except (ResultsError, OSError) as e:
        raise RenderError(str(e)) from None
    meta = _run_json(directory)
    cases = sorted({r.case for r in rows})
    if case not in cases:
        raise RenderError(f"{directory}: no case {case!r} in trials.csv; its cases: {', '.join(cases)}")
    rows = [r for r in rows if r.case == case]
    if rows[0].approach == "walk":
        raise RenderError(f"case {case!r} is a walk: kickbench render draws kick trials")
    engines = sorted({r.backend for r in rows})
    if engine is None:
        if len(engines) > 1:
            raise RenderError(f"case {case!r} ran on {', '.join(engines)}: give --engine NAME")
        engine = engines[0]
    if engine not in engines:
        raise RenderError(f"case {case!r} has no rows on {engine!r}; it ran on {', '.join(engines)}")
    rows = [r for r in rows if r.backend == engine and r.trial == trial]
    placements = sorted({r.placement for r in rows})
    if not rows:
        raise RenderError(f"{engine} {case!r}: no trial {trial} in trials.csv")
    if placement is None:
        if len(placements) > 1:
            raise RenderError(f"{engine} {case!r} trial {trial} ran at placements {placements[0]}..{placements[-1]}: "
                              "give --placement P")
        placement = placements[0]
    rows = [r for r in rows if r.placement == placement]
    if not rows:
        raise RenderError(f"{engine} {case!r} trial {trial}: no placement {placement} (placements: "
                          f"{', '.join(map(str, placements))})")
    row = rows[-1]
    notes = []
    scenario = meta["scenario"]
    if row.scenario_hash and row.scenario_hash != meta.get("content_hash"):
        earlier = (meta.get("previous_scenarios") or {}).get(row.scenario_hash)
        if earlier is None:
            notes.append(f"the row's scenario content {row.scenario_hash[:19]} is not run.json's and not recorded "
                         "there: re-simulated with run.json's scenario")
        else:
            scenario = earlier
    try:
        sc = scenario_from_dict(scenario)
    except (KeyError, TypeError, ValueError) as e:
        raise RenderError(f"{directory / 'run.json'}: its scenario record does not rebuild a scenario ({e})") from None
    expected = row.scenario_hash or meta.get("content_hash")
    if expected and content_hash(dataclasses.asdict(sc)) != expected:
        notes.append("the rebuilt scenario's content hash differs from the recorded one (a run of another "
                     "kickbench version?): the re-simulation may differ")
    names = [w.name for w in sc.walks] + [k.name for k in sc.kicks]
    if case not in names:
        raise RenderError(f"case {case!r} is not in the run's scenario record")
    seed = trial_seed(sc, names.index(case), row.placement, row.trial)
    if seed != row.seed:
        notes.append(f"the row's seed {row.seed} is not the scenario's {seed} for this trial: the row's is used")
    return RecordedTrial(directory, sc, row, str((meta.get("engines") or {}).get(engine, "")), notes)


# --- re-simulation ----------------------------------------------------------------------
@dataclass(frozen=True)
class State:
    """What is drawn of one instant: the trunk pose, the joints, the ball (MuJoCo: its qpos)."""

    t: float
    base_pos: np.ndarray
    base_quat: np.ndarray
    joint_q: np.ndarray
    ball_pos: np.ndarray
    qpos: np.ndarray | None = None


class _Recorder:
    """The backend, observed: every observe() (each control tick, each physics step of
    the kick metrics' window) also keeps the drawn state. Everything else is the
    backend's own (the simulation is unchanged)."""

    def __init__(self, backend, keep_qpos: bool):
        self._backend, self._keep_qpos = backend, keep_qpos
        self.states: list[State] = []

    def __getattr__(self, name):
        return getattr(self._backend, name)

    def observe(self):
        o = self._backend.observe()
        qpos = np.array(self._backend.data.qpos) if self._keep_qpos else None
        self.states.append(State(float(o.t), np.array(o.base_pos), np.array(o.base_quat), np.array(o.joint_q),
                                 np.array(o.ball_pos), qpos))
        return o


@dataclass
class Replay:
    trial: RecordedTrial
    row: typing.Any  # the re-simulated TrialRow
    states: list[State]
    heading: float  # rad, the kick's planned heading
    t_kick: float  # s, start of the kick step
    notes: list[str]
    target_yaw: float | None = None  # rad, where the kick sends the ball (a lateral kick's target; None: heading)

    @property
    def duration(self) -> float:
        return float(self.row.sim_time_s)


def resimulate(trial: RecordedTrial) -> Replay:
    """Run the recorded trial again on its engine (MJX: CPU MuJoCo), recording the drawn
    state; compare its ball distance with the recorded one."""
    from .backends.mujoco_backend import MujocoBackend
    from .backends.registry import BackendUnavailable, backend_info, get_backend
    from .kick_trial import run_kick, setup_kick
    from .trials import controller_for, scene_for

    sc, row = trial.sc, trial.row
    name = trial.simulated_on
    try:
        info = backend_info(name)
    except BackendUnavailable as e:
        raise RenderError(str(e)) from None
    if not info.available:
        raise RenderError(f"the trial ran on {row.backend}; re-simulating it needs {name}, which is unavailable: "
                          f"{info.version}")
    notes = list(trial.notes)
    if name == row.backend and trial.engine_version and info.version != trial.engine_version:
        notes.append(f"recorded on {name} {trial.engine_version}, re-simulated on {info.version}")
    be = get_backend(name, sc.options_for(name))
    be.build(scene_for(sc))
    rec = _Recorder(be, keep_qpos=type(be) is MujocoBackend)
    kick = next(k for k in sc.kicks if k.name == row.case)
    controller = controller_for(sc)
    new = run_kick(rec, sc, kick, row.placement, row.trial, row.seed, controller=controller)
    su = setup_kick(sc, kick, controller, row.placement, row.seed)
    same = round(new.ball_distance_m, 9) == round(row.ball_distance_m, 9) or (
        math.isnan(new.ball_distance_m) and math.isnan(row.ball_distance_m))
    if row.backend in RESIMULATE_ON:
        notes.append(f"an {row.backend} trial, re-simulated on CPU {name} with the same placement and seed: ball "
                     f"{new.ball_distance_m:.3f} m here, {row.ball_distance_m:.3f} m in the {row.backend} row "
                     f"({row.backend}'s float32 batch is not replayed)")
    elif not same:
        notes.append(f"the re-simulated ball distance {new.ball_distance_m:.9g} m differs from the recorded "
                     f"{row.ball_distance_m:.9g} m (commit {row.commit[:10] or '?'} recorded it)")
    if new.error:
        notes.append(f"the re-simulation failed: {new.error}")
    return Replay(trial, new, rec.states, float(su.heading), float(su.t_kick_start), notes,
                  float(su.target_yaw) if su.omni else None)


# --- drawing ------------------------------------------------------------------------------
def frame_times(duration: float, fps: float, start: float = 0.0, end: float | None = None) -> np.ndarray:
    """Frame k at start + k / fps, round((end - start) x fps) frames (at least one)."""
    end = duration if end is None else min(end, duration)
    n = max(1, int(round((end - start) * fps)))
    return start + np.arange(n) / fps


class _Scene:
    """MuJoCo's renderer on the model of the trial's scene, and the ball-following camera."""

    def __init__(self, sc, width: int, height: int):
        os.environ.setdefault("MUJOCO_GL", "egl")
        try:
            import mujoco

            from .backends.mujoco_backend import MujocoBackend
            from .trials import scene_for
            self.be = MujocoBackend()
            self.be.build(scene_for(sc))
            vis = self.be.model.vis.global_
            vis.offwidth, vis.offheight = max(vis.offwidth, width), max(vis.offheight, height)
            self.renderer = mujoco.Renderer(self.be.model, height=height, width=width)
        except ImportError as e:
            raise RenderUnavailable(f"offscreen rendering is unavailable ({type(e).__name__}: {e}): {EGL_HINT}; "
                                    "MuJoCo itself: pip install 'kickbench[mujoco]'") from None
        except Exception as e:  # EGL missing or without a driver: mujoco raises its own kinds
            raise RenderUnavailable(f"offscreen rendering is unavailable ({type(e).__name__}: "
                                    f"{str(e).strip().splitlines()[0] if str(e).strip() else 'no detail'}): "
                                    f"{EGL_HINT}") from None
        self._mj = mujoco
        self.cam = mujoco.MjvCamera()

    def close(self):
        self.renderer.close()

    def draw(self, st: State, lookat, distance: float, azimuth: float) -> np.ndarray:
        from .backends.base import ResetState
        if st.qpos is not None:
            self.be.data.qpos[:] = st.qpos
            self._mj.mj_forward(self.be.model, self.be.data)
        else:
            self.be.reset(ResetState(base_pos=st.base_pos, base_quat=st.base_quat, joint_q=st.joint_q,
                                     ball_pos=st.ball_pos))
        cam = self.cam
        cam.lookat[:] = lookat
        cam.distance, cam.azimuth, cam.elevation = distance, azimuth, -14.0
        self.renderer.update_scene(self.be.data, cam)
        return self.renderer.render().copy()


def check_rendering(sc) -> None:
    """RenderUnavailable (one line) unless MuJoCo can draw offscreen here: run it before
    simulating anything."""
    _Scene(sc, 16, 16).close()


PLACED_WITHIN = 8.0  # m: the ball is in play once this close to the robot (it waits 42 m away before)


def camera_path(states: list[State], times: np.ndarray, fps: float, tau: float = 0.25):
    """(lookat (n, 3), distance (n,)): the robot's trunk until the ball is placed, then
    60 % of the way from the robot to the ball, backing off with their distance so
    both stay in view; smoothed over `tau` s."""
    ts = [s.t for s in states]
    picked = [states[max(0, bisect.bisect_right(ts, t + 1e-9) - 1)] for t in times]
    look, dist = np.zeros((len(times), 3)), np.zeros(len(times))
    a = 1.0 - math.exp(-1.0 / (fps * tau))
    for i, st in enumerate(picked):
        robot, ball = st.base_pos[:2], st.ball_pos[:2]
        sep = float(np.linalg.norm(ball - robot))
        if sep < PLACED_WITHIN:
            target, d = robot + 0.6 * (ball - robot), max(3.0, 0.85 * sep + 1.9)
        else:
            target, d = robot, 3.0
        raw = np.array([target[0], target[1], 0.55])
        look[i] = raw if i == 0 else look[i - 1] + a * (raw - look[i - 1])
        dist[i] = d if i == 0 else dist[i - 1] + a * (d - dist[i - 1])
    return picked, look, dist


def render_frames(replay: Replay, fps: float, size: tuple[int, int], start: float = 0.0, end: float | None = None,
                  caption: bool = True):
    """The video's frames (height, width, 3) uint8, one per frame_times entry."""
    width, height = size
    times = frame_times(replay.duration, fps, start, end)
    scene = _Scene(replay.trial.sc, width, height)
    try:
        picked, look, dist = camera_path(replay.states, times, fps)
        # square to the ball's path, so the ball rolls to the right: from the kicking leg's side for a
        # forward kick, from behind the robot for one sent sideways
        aim = replay.heading if replay.target_yaw is None else replay.target_yaw
        azimuth = math.degrees(aim) + 90.0
        label = _label(replay)
        for t, st, la, d in zip(times, picked, look, dist):
            img = scene.draw(st, la, float(d), azimuth)
            yield _caption(img, f"{label}  t = {t:5.2f} s") if caption else img
    finally:
        scene.close()


def _label(replay: Replay) -> str:
    row = replay.trial.row
    how = "" if replay.trial.simulated_on == row.backend and row.backend == "mujoco" else         (" (re-simulated on CPU MuJoCo)" if row.backend in RESIMULATE_ON else " (replayed in MuJoCo)")
    return f"{row.backend}{how}  {row.case}  trial {row.trial}  ball {replay.row.ball_distance_m:.2f} m"


def _caption(img: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw
    from PIL import ImageFont
    im = Image.fromarray(img)
    draw = ImageDraw.Draw(im)
    try:
        font = ImageFont.load_default(size=max(9, img.shape[0] // 34))
    except TypeError:  # Pillow < 10.1: the fixed bitmap font
        font = ImageFont.load_default()
    box = draw.textbbox((4, 2), text, font=font)
    draw.rectangle((0, 0, img.shape[1], box[3] + 3), fill=(255, 255, 255))
    draw.text((4, 2), text, fill=(0, 0, 0), font=font)
    return np.asarray(im)


# --- writers --------------------------------------------------------------------------------
def _imageio_ffmpeg():
    try:
        import imageio_ffmpeg
    except ImportError:
        raise RenderUnavailable("--mp4 needs imageio-ffmpeg: pip install 'kickbench[render]'") from None
    return imageio_ffmpeg


def write_mp4(path: Path, frames, fps: float, size: tuple[int, int]) -> int:
    """H.264 MP4 of `frames` (imageio-ffmpeg's bundled ffmpeg); returns the frame count."""
    ff = _imageio_ffmpeg()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = ff.write_frames(str(path), size, fps=fps, codec="libx264", pix_fmt_in="rgb24", pix_fmt_out="yuv420p",
                             quality=7, macro_block_size=1, ffmpeg_log_level="error")
    writer.send(None)
    n = 0
    try:
        for f in frames:
            writer.send(np.ascontiguousarray(f))
            n += 1
    finally:
        writer.close()
    return n


def write_gif(path: Path, frames, fps: float, comment: str = "", colors: int = 64) -> int:
    """An animated GIF of `frames` (Pillow), one palette of `colors` from the first frame for
    all (small files, no palette flicker); `comment` goes into the file (the report's caption)."""
    from PIL import Image
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ims = []
    palette = None
    for f in frames:
        im = Image.fromarray(f)
        if palette is None:
            palette = im.quantize(colors=colors, method=Image.Quantize.MEDIANCUT)
        ims.append(im.quantize(palette=palette, dither=Image.Dither.NONE))
    if not ims:
        raise RenderError("no frames to write")
    ims[0].save(path, save_all=True, append_images=ims[1:], duration=int(round(1000.0 / fps)), loop=0,
                optimize=True, comment=comment.encode())
    return len(ims)


def check_even(size: tuple[int, int], what: str) -> None:
    if any(v < 16 or v % 2 for v in size):
        raise RenderError(f"{what} {size[0]}x{size[1]}: expected even sizes of at least 16 pixels (H.264's 4:2:0)")


# --- the report's GIFs -------------------------------------------------------------------
def gif_name(case: str) -> str:
    return f"kick_{case}.gif"


def report_gifs(directory: Path, log=print, start_before_kick: float | None = 1.0) -> list[Path]:
    """One GIF per kick case in DIR (DIR/kick_<case>.gif): the first trial of the case (lowest
    trial index, placement 0, an ok row) on the run's first backend, 320x240 at 15 fps, from
    `start_before_kick` s before the kick step (None: the whole trial) to the trial's end."""
    from .results import read_rows_strict
    directory = Path(directory)
    meta = _run_json(directory)
    rows = [r for r in read_rows_strict(directory / "trials.csv") if r.approach != "walk"]
    order = [b for b in meta.get("backends") or [] if any(r.backend == b for r in rows)] or \
        sorted({r.backend for r in rows})
    out = []
    checked = False
    for case in dict.fromkeys(r.case for r in rows):
        mine = [r for r in rows if r.case == case and r.backend in order]
        mine.sort(key=lambda r: (order.index(r.backend), not r.ok, r.placement, r.trial))
        if not mine:
            continue
        r = mine[0]
        trial = load_trial(directory, case, r.trial, r.backend, r.placement)
        if not checked:
            check_rendering(trial.sc)
            checked = True
        replay = resimulate(trial)
        for note in replay.notes:
            log(f"warning: {case}: {note}")
        start = max(0.0, replay.t_kick - start_before_kick) if start_before_kick is not None else 0.0
        path = directory / gif_name(case)
        n = write_gif(path, render_frames(replay, GIF_FPS, GIF_SIZE, start=start), GIF_FPS, comment=describe(replay))
        log(f"wrote {path} ({n} frames, {path.stat().st_size / 1e6:.2f} MB)")
        if path.stat().st_size > GIF_MAX_BYTES:
            log(f"warning: {path} is over {GIF_MAX_BYTES / 2**20:.0f} MB")
        out.append(path)
    return out


def describe(replay: Replay) -> str:
    """One sentence of what a video shows (the GIF's comment, the report's caption)."""
    row, sim = replay.trial.row, replay.trial.simulated_on
    how = (f"re-simulated on {row.backend}" if sim == row.backend == "mujoco" else
           f"an {row.backend} trial re-simulated on CPU {sim}" if row.backend in RESIMULATE_ON else
           f"re-simulated on {row.backend}, its states replayed in MuJoCo's renderer")
    return (f"`{row.case}`, trial {row.trial} (placement {row.placement}, seed {row.seed}) on {row.backend}: {how}; "
            f"ball {replay.row.ball_distance_m:.2f} m (recorded {row.ball_distance_m:.2f} m)")


def gif_section(directory: Path, cases) -> list[str]:
    """The report's kick videos: DIR/kick_<case>.gif of each case that has one, captioned
    with what it shows (the GIF's comment)."""
    lines = []
    for case in cases:
        path = Path(directory) / gif_name(case)
        if not path.is_file():
            continue
        try:
            from PIL import Image
            with Image.open(path) as im:
                comment = im.info.get("comment", b"")
            comment = comment.decode("utf-8", "replace") if isinstance(comment, bytes) else str(comment)
        except Exception:  # an unreadable GIF is still linked, without a caption
            comment = ""
        lines += [f"![{path.stem}]({path.name})", "", comment or f"`{case}`", ""]
    if lines:
        lines = ["## Kick videos", "", "One trial per case, re-simulated from run.json and trials.csv (the same "
                 "seed: the caption compares its ball distance with the recorded one) and drawn with MuJoCo's "
                 "renderer, the camera following the ball; PyBullet and DART trials are replayed there from their "
                 "own engine's states. `kickbench report DIR --gifs` makes them (the case's first trial on the run's "
                 "first backend, from 1 s before the kick step, 320x240 at 15 fps); `kickbench render` any trial, "
                 "as MP4 or GIF.", "", *lines]
    return lines


def filmstrip(backend, controller, plan, duration: float, out: Path, frames: int = 8, ball_pos=(20.0, 20.0, 0.11),
              width: int = 320, height: int = 400, times=None, camera_distance: float = 2.6, azimuth: float = 120.0,
              title: str | None = None) -> Path:
    """Run the trial on the MuJoCo backend and tile `frames` snapshots in one PNG."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import mujoco

    from .sim import simulate

    times = list(times) if times is not None else list(np.linspace(0.0, duration, frames + 1)[1:])
    renderer = mujoco.Renderer(backend.model, height=height, width=width)
    cam = mujoco.MjvCamera()
    cam.distance, cam.azimuth, cam.elevation = camera_distance, azimuth, -15.0
    shots: list[tuple[float, np.ndarray]] = []

    def tick(obs, info):
        if times and obs.t >= times[0] - 1e-9:
            cam.lookat[:] = (obs.base_pos[0] + 0.3 * (ball_pos[0] < 10), obs.base_pos[1], 0.55)
            renderer.update_scene(backend.data, cam)
            shots.append((obs.t, renderer.render().copy()))
            times.pop(0)
        return False

    simulate(backend, controller, plan, duration, ball_pos=ball_pos, on_tick=tick, stop_on_fall=False)
    renderer.close()
    fig, axes = plt.subplots(1, len(shots), figsize=(2.0 * len(shots), 2.6), dpi=110)
    for ax, (t, img) in zip(np.atleast_1d(axes), shots):
        ax.imshow(img)
        ax.set_title(f"t = {t:.2f} s", fontsize=8)
        ax.axis("off")
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
