"""Seed derivation: a trial's random stream from the scenario's seed and the
trial's place in the matrix (kickbench.runner re-exports trial_seed)."""
from __future__ import annotations

from .scenario import Scenario


def trial_seed(sc: Scenario, case_index: int, placement: int, trial: int) -> int:
    """The trial's randomization depends on the scenario, case, placement and
    trial only, never on the backend: trial i is the same experiment everywhere."""
    import numpy as np
    return int(np.random.SeedSequence([sc.seed, case_index, placement, trial]).generate_state(1)[0])
