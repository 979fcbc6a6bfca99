"""The paper's Fig. 3 (planned and measured leg swing angle, phases marked) and a
filmstrip of one maximum-impulse kick, on MuJoCo: reports/leg_angle.png and
reports/kick_filmstrip.png."""
import argparse
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from kickbench.backends.mujoco_backend import MujocoBackend  # noqa: E402
from kickbench.kick_trial import run_kick  # noqa: E402
from kickbench.plots import leg_angle_plot  # noqa: E402
from kickbench.scenario import load  # noqa: E402
from kickbench.trials import controller_for, scene_for  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper_table1.toml"))
    ap.add_argument("--out", default=str(ROOT / "reports"))
    ap.add_argument("--no-film", action="store_true")
    args = ap.parse_args()
    sc = load(args.scenario)
    be = MujocoBackend()
    be.build(scene_for(sc))
    ctrl = controller_for(sc)
    kick = next(k for k in sc.kicks if k.approach == "max_impulse")
    row, trace, setup = run_kick(be, sc, kick, 0, 0, 0, controller=ctrl, trace=True)
    out = Path(args.out)
    mi = setup.mi
    how = "planned from the robot model" if kick.plan == "robot" else "Eqs. 1-9 with the scenario's choices"
    title = (f"{kick.name} on MuJoCo ({how}), ball {row.ball_distance_m:.2f} m\n"
             f"theta_k = {mi.theta_k:.2f} rad, omega_k = {mi.omega_k:.2f} rad/s, alpha_k = {mi.alpha_k:.1f} rad/s^2, "
             f"t_k = {mi.t_k:.2f} s")
    print(leg_angle_plot(trace, setup, out / "leg_angle.png", title=title, impact_time=row.first_contact_time_s))
    if not args.no_film:
        from kickbench.render import filmstrip
        t0 = setup.t_kick_start
        times = [t0 - 0.05 + 0.1 * i for i in range(10)]
        # Re-run the same (deterministic) trial with the ball already where run_kick put it.
        ball_pos = setup.ball_pos
        print(filmstrip(be, ctrl, setup.plan, times[-1] + 0.05, out / "kick_filmstrip.png", times=times,
                        ball_pos=ball_pos, azimuth=90.0, camera_distance=2.4,
                        title="maximum-impulse in-walk kick, MuJoCo (side view)"))


if __name__ == "__main__":
    main()
