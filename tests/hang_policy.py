"""A policy plug-in for tests/test_faults.py: hangs on some objects (a sleep, a pure-Python spin), plans elsewhere."""

import time

from grasp_sim.policies import make_policy
from grasp_sim.policies.base import Observation, Policy


class HangOnSome(Policy):
    name = "hang_on_some"
    uses_ground_truth = True

    def __init__(self) -> None:
        self.oracle = make_policy("oracle")

    def predict(self, obs: Observation):
        w = obs.world
        names = {w.sm.object_names[i] for i in w.active_indices()}
        if "soda_can" in names:
            time.sleep(3600)  # blocked on I/O, say
        if "lego_brick" in names:
            while True:  # a runaway loop that never sleeps
                pass
        return self.oracle.predict(obs)


def factory() -> Policy:
    return HangOnSome()


class HangMasked(Policy):
    """Masks SIGALRM, then blocks: the alarm cannot interrupt it, only the worker's hang watchdog can."""

    name = "hang_masked"
    uses_ground_truth = True

    def __init__(self) -> None:
        self.oracle = make_policy("oracle")

    def predict(self, obs: Observation):
        import signal

        w = obs.world
        if "soda_can" in {w.sm.object_names[i] for i in w.active_indices()}:
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})
            time.sleep(3600)
        return self.oracle.predict(obs)


def masked() -> Policy:
    return HangMasked()
