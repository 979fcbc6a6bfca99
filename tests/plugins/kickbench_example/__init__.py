"""A third-party backend package, as a user would write one: it registers
`example` in the `kickbench.backends` entry-point group (see its dist-info), takes
two options (its constructor's keywords, set by a scenario's [backend.example] table
or `kickbench run --backend-option`), declares what it cannot represent (FIDELITY),
and runs kickbench's conformance suite in its own tests (test_example_plugin.py)."""
from kickbench.backends.mujoco_backend import FIDELITY as MUJOCO_FIDELITY
from kickbench.backends.mujoco_backend import MujocoBackend

SOLVERS = ("PGS", "CG", "Newton")

FIDELITY = dict(MUJOCO_FIDELITY, **{"contact model": "MuJoCo's, with the options' solver (default PGS) and "
                                                     "iteration budget (default 50)"})


class ExampleBackend(MujocoBackend):
    """MuJoCo with the PGS solver: a different engine configuration under a new name."""

    name = "example"
    extra = "example"

    def __init__(self, solver: str = "PGS", iterations: int = 50) -> None:
        super().__init__()
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
        if iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {iterations}")
        self.solver, self.iterations = solver, iterations

    @classmethod
    def engine_version(cls) -> str:
        return "example-0.1 on mujoco " + MujocoBackend.engine_version()

    def build(self, scene, **options):
        super().build(scene, **{"solver": self.solver, "iterations": self.iterations, **options})
