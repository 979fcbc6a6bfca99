"""A third-party backend package, as a user would write one: it registers
`example` in the `kickbench.backends` entry-point group (see its dist-info)."""
from kickbench.backends.mujoco_backend import MujocoBackend


class ExampleBackend(MujocoBackend):
    """MuJoCo with the PGS solver: a different engine configuration under a new name."""

    name = "example"
    extra = "example"

    @classmethod
    def engine_version(cls) -> str:
        return "example-0.1 on mujoco " + MujocoBackend.engine_version()

    def build(self, scene, **options):
        super().build(scene, solver="PGS", **options)
