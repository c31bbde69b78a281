"""Policy plug-ins for tests/test_verdicts.py: ones that fail in ways a run must not hide."""

import multiprocessing

from grasp_sim.errors import ConfigurationError
from grasp_sim.policies import make_policy
from grasp_sim.policies.base import Observation, Policy


class RaisesAfterFirst(Policy):
    """Answers its first call like the oracle, then raises on every later one (passes the check before round 0,
    then errors on most attempts)."""

    name = "raises_after_first"
    uses_ground_truth = True

    def __init__(self) -> None:
        self.oracle = make_policy("oracle")
        self.calls = 0

    def predict(self, obs: Observation):
        self.calls += 1
        if self.calls > 1:
            raise RuntimeError("inference server unreachable")
        return self.oracle.predict(obs)


def raises_after_first() -> Policy:
    return RaisesAfterFirst()


def _in_ray_actor() -> bool:
    import sys

    if "ray" not in sys.modules:
        return False
    import ray

    return ray.is_initialized() and ray.get_runtime_context().get_actor_id() is not None


def fails_in_workers() -> Policy:
    """Builds in the driver, refuses in a worker — a spawned process or a Ray actor (like a licence or a GPU
    only the driver has)."""
    if multiprocessing.parent_process() is not None or _in_ray_actor():
        raise ConfigurationError("the weights server refused this worker")
    return make_policy("oracle")
