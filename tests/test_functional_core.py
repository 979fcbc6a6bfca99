"""The controller is a functional core: jax.jit gives the numpy path's targets."""
import numpy as np
import pytest

from kickbench.core.controller import Controller, CtrlState, Obs
from kickbench.core.gait import plan_steps

jax = pytest.importorskip("jax")
jnp = pytest.importorskip("jax.numpy")


def test_jitted_controller_matches_numpy_over_a_recorded_trajectory(mujoco_backend):
    from kickbench.sim import simulate
    ctrl = Controller()
    plan = plan_steps(8, (0.15, 0.0, 0.1))
    rec = simulate(mujoco_backend, ctrl, plan, 4.0, record=True).recording.arrays()
    with jax.enable_x64(True):
        step = jax.jit(lambda p, s, o: ctrl.step(jnp, p, s, o)[:2])
        jplan = jax.tree.map(jnp.asarray, plan)
        s_np = ctrl.init_state(np, plan)
        s_jx = jax.tree.map(jnp.asarray, s_np)
        worst = 0.0
        for quat, gyro in zip(rec["base_quat"], rec["gyro"]):
            obs = Obs(quat, gyro)
            s_np, q_np, _ = ctrl.step(np, plan, s_np, obs)
            s_jx, q_jx = step(jplan, s_jx, Obs(jnp.asarray(quat), jnp.asarray(gyro)))
            worst = max(worst, float(np.abs(np.asarray(q_jx) - q_np).max()))
    assert len(rec["base_quat"]) == 400
    assert worst < 1e-5


def test_controller_vmaps_over_a_batch_of_plans():
    ctrl = Controller()
    plans = [plan_steps(4, (v, 0.0, 0.0), pad_to=12) for v in (0.0, 0.1, 0.2)]
    batch = jax.tree.map(lambda *xs: jnp.stack(xs), *plans)
    states = jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *[ctrl.init_state(np, p) for p in plans])
    obs = Obs(jnp.tile(jnp.array([1.0, 0.0, 0.0, 0.0]), (3, 1)), jnp.zeros((3, 3)))
    f = jax.jit(jax.vmap(lambda p, s, o: ctrl.step(jnp, p, s, o)[1]))
    for _ in range(150):  # into the first steps
        q = f(batch, states, obs)
        states = jax.vmap(lambda p, s, o: ctrl.step(jnp, p, s, o)[0])(batch, states, obs)
    q = np.asarray(q)
    assert q.shape == (3, 20) and np.all(np.isfinite(q))
    # Different commanded speeds give different targets; numpy agrees per trial.
    assert np.abs(q[0] - q[2]).max() > 1e-3
    s = ctrl.init_state(np, plans[2])
    for _ in range(150):
        s, qn, _ = ctrl.step(np, plans[2], s, Obs(np.array([1.0, 0, 0, 0]), np.zeros(3)))
    assert np.abs(qn - q[2]).max() < 1e-4
    assert isinstance(s, CtrlState)
