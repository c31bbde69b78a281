"""Run a protocol: rounds of scenes, attempts within rounds, one JSON line per attempt, then the tables.

Work is split by *round* (a scene and its attempts until the table is clear, ``max_consecutive_failures`` failures
in a row, or ``max_attempts``). Each round is seeded from ``(protocol seed, round index)`` alone and starts from a
full reset of the world, so a round's outcomes do not depend on which worker ran it or what ran before: 1 and 2
workers give the same results. Workers are processes started with ``spawn`` (forking after an EGL context hangs),
each with one compiled model, one renderer, one IK solver, reused for every round.
"""

from __future__ import annotations

import logging
import math
import os
import signal
import threading
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from grasp_sim.bench.outcomes import Outcome
from grasp_sim.bench.protocols import Protocol
from grasp_sim.bench.results import AttemptRecord, ResultsWriter, scan_results

log = logging.getLogger("grasp_sim.bench")
VERSION = "0.1.0"
#: Where rounds run: ``process`` (local spawn pool, the default) or ``ray`` (see :mod:`grasp_sim.bench.ray_backend`).
BACKENDS = ("process", "ray")
#: Default per-attempt limit on the policy's prediction and planning, in seconds.
DEFAULT_ATTEMPT_TIMEOUT = 120.0


class _AttemptTimeout(BaseException):
    """Raised by the alarm inside a policy that overran its time; a BaseException so ``except Exception`` in a
    plug-in cannot swallow it."""


@contextmanager
def _time_limit(seconds: float | None):
    """Interrupt the block after ``seconds`` (wall time) with :class:`_AttemptTimeout`.

    Uses ``SIGALRM``, so it needs the main thread of a POSIX process (pool workers, Ray actors and the in-process
    runner all run rounds there); elsewhere the block runs unlimited, with a warning in the log. Python code and
    sleeps are interrupted; a C extension that never returns to Python is not (its round is then only ended by
    killing the worker).
    """
    if not seconds or not hasattr(signal, "setitimer") or threading.current_thread() is not threading.main_thread():
        if seconds:
            log.warning("attempt timeout of %.3g s not enforced: not in the main thread of a POSIX process", seconds)
        yield
        return

    def on_alarm(signum, frame):
        raise _AttemptTimeout()

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, float(seconds))
    _HARD_DEADLINE[0] = time.monotonic() + HARD_KILL_FACTOR * float(seconds) + HARD_KILL_GRACE
    try:
        yield
    finally:
        _HARD_DEADLINE[0] = None
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


#: A worker whose policy is still running ``HARD_KILL_FACTOR * timeout + HARD_KILL_GRACE`` s after it started (the
#: alarm did not get through: signals masked, or native code waiting) ends itself; its round is then re-run once
#: and recorded as ``worker_crash``, like any dead worker's.
HARD_KILL_FACTOR = 1.5
HARD_KILL_GRACE = 2.0
_HARD_DEADLINE: list[float | None] = [None]


def _start_hang_watchdog(period: float = 0.25) -> None:
    """Watchdog thread of a worker process (never of the driver): exit when a policy overran its hard deadline."""

    def watch() -> None:
        while True:
            time.sleep(period)
            deadline = _HARD_DEADLINE[0]
            if deadline is not None and time.monotonic() > deadline:
                log.error("a policy ignored its attempt timeout; ending worker process %d", os.getpid())
                os._exit(70)

    threading.Thread(target=watch, name="grasp_sim-hang-watch", daemon=True).start()


@dataclass(frozen=True)
class RoundTask:
    protocol: Protocol
    policy: str
    policy_kwargs: tuple[tuple[str, Any], ...]
    round: int
    seed: int
    figure_dir: str | None = None  # save a figure of this round's first attempt here
    refine: bool = False  # grasp refinement on the depth image (reported separately)
    video_path: str | None = None  # write an MP4 of this round's motion here
    attempt_timeout: float | None = None  # s: a policy that takes longer per attempt is cut off (policy_timeout)


def round_seed(protocol_seed: int, round_index: int) -> int:
    """The seed of one round, from the protocol seed and the round index only."""
    return int(np.random.SeedSequence([protocol_seed, round_index]).generate_state(1)[0])


# ------------------------------------------------------------------------------------- worker side
_WORKER: dict[str, Any] = {}


def _worker_state(protocol: Protocol, policy: str, policy_kwargs: tuple) -> dict[str, Any]:
    key = (protocol.name, protocol.scene_config(), protocol.noise, policy, policy_kwargs)
    if _WORKER.get("key") != key:
        from grasp_sim.grasping.execution import Executor
        from grasp_sim.policies import make_policy
        from grasp_sim.policies.oracle import gripper_geometry
        from grasp_sim.world.world import World

        if "world" in _WORKER:
            _WORKER["world"].close()
        world = World(protocol.scene_config(), noise=protocol.noise)
        kwargs = dict(policy_kwargs)
        pol = make_policy(policy, **kwargs)
        _WORKER.update(
            key=key,
            world=world,
            executor=Executor(world),
            policy=pol,
            gripper=gripper_geometry(protocol.gripper),
        )
    return _WORKER


def _grasp_dict(planned) -> dict[str, Any] | None:
    if planned is None:
        return None
    wg = planned.world
    out: dict[str, Any] = {
        "position": list(wg.position),
        "yaw": wg.yaw,
        "width": wg.width,
        "quality": wg.quality,
        "target_id": wg.target_id,
    }
    if planned.image is not None:
        ig = planned.image
        out.update(u=ig.u, v=ig.v, theta=ig.theta, width_px=ig.width_px)
    return out


def plan_round(protocol: Protocol, world, rng: np.random.Generator, round_index: int):
    """The scene of one round: single → object ``round // attempts_per_object``; file → the scene file;
    otherwise the protocol's generator with its parameters."""
    from grasp_sim.world.scenes import load_scene_file, plan_scene

    pool, layout = world.sm.object_names, world.sm.layout
    if protocol.scene == "single":
        return plan_scene("single", pool, layout, rng, index=round_index // protocol.attempts_per_object)
    if protocol.scene == "file":
        return load_scene_file(protocol.scene_file, pool, layout)
    return plan_scene(protocol.scene, pool, layout, rng, **protocol.scene_params)


def run_round(task: RoundTask) -> list[dict[str, Any]]:
    """Run one round in this process; returns its attempt records (as dicts)."""
    from grasp_sim.grasping.selection import InvalidMapsError
    from grasp_sim.policies.base import Observation
    from grasp_sim.policies.pipeline import NoGraspError, plan_from_output

    pr = task.protocol
    st = _worker_state(pr, task.policy, task.policy_kwargs)
    world, executor, policy = st["world"], st["executor"], st["policy"]
    rng = np.random.default_rng(task.seed)
    pool = world.sm.object_names
    t_round = time.perf_counter()
    plan = plan_round(pr, world, rng, task.round)
    world.reset(list(plan.placements))
    t0 = time.perf_counter()
    world.settle(max_time=plan.settle_time)
    settle_time = time.perf_counter() - t0
    presented = len(world.active_indices())
    names = [pool[i] for i in world.active_indices()]
    scene = {
        "type": pr.scene,
        "objects": names,
        "arm": pr.arm,
        "gripper": pr.gripper,
        "camera": pr.camera,
        "appearance": pr.appearance.to_dict(),
    }
    max_attempts = 1 if pr.scene == "single" else pr.max_attempts
    video = _VideoWriter(world, task.video_path) if task.video_path else None
    executor.frame_callback = video.frame if video else None
    records: list[dict[str, Any]] = []
    removed = fails_in_row = 0
    overhead = time.perf_counter() - t_round - settle_time
    for attempt in range(max_attempts):
        t_att = time.perf_counter()
        timings = {
            "physics": settle_time if attempt == 0 else 0.0,
            "render": 0.0,
            "inference": 0.0,
            "ik": 0.0,
        }
        planned = None
        target_name = None
        t0 = time.perf_counter()
        rgbd = world.capture(rng)
        timings["render"] = time.perf_counter() - t0
        ws = world.sm.layout.workspace
        obs = Observation(
            rgbd=rgbd,
            table_z=0.0,
            world=world if policy.uses_ground_truth else None,
            workspace=(*ws.x, *ws.y),
            stroke=st["gripper"].stroke,
        )
        outcome: Outcome | None = None
        t0 = time.perf_counter()
        try:
            with _time_limit(task.attempt_timeout):
                output = policy.predict(obs)
                planned = plan_from_output(
                    output,
                    obs,
                    st["gripper"],
                    sigma=policy.selection_sigma,
                    refine=task.refine,
                    min_quality=policy.min_quality,
                )
        except _AttemptTimeout:
            planned = None
            outcome = Outcome.fail(
                "policy_timeout", f"the policy did not answer within {task.attempt_timeout:g} s (--attempt-timeout)"
            )
        except NoGraspError as e:
            outcome = Outcome.fail("no_grasp", str(e))
        except InvalidMapsError as e:
            outcome = Outcome.fail("policy_error", f"invalid policy output: {e}")
        except Exception as e:  # a policy that raises: recorded, the run goes on
            log.error(
                "policy %s raised in %s round %d:\n%s",
                task.policy,
                pr.name,
                task.round,
                traceback.format_exc(),
            )
            outcome = Outcome.fail("policy_error", f"{type(e).__name__}: {e}")
        timings["inference"] = time.perf_counter() - t0
        if planned is not None and planned.world.target_id >= 0:
            target_name = pool[planned.world.target_id]
        res = None
        if outcome is None:
            try:
                res = executor.execute(planned.world)
            except Exception as e:  # a bug of ours, not the policy's: recorded, the run goes on
                log.error("execution raised in %s round %d:\n%s", pr.name, task.round, traceback.format_exc())
                outcome = Outcome.fail("unstable_sim", f"execution raised {type(e).__name__}: {e}")
                fails_in_row = pr.max_consecutive_failures
        if res is not None:
            timings["physics"] += res.timings["physics"]
            timings["ik"] += res.timings["ik"]
            if res.object_index is not None:
                target_name = pool[res.object_index]
            outcome = Outcome.ok(res.placed) if res.lifted else Outcome.fail(res.reason or "empty_grasp", res.message)
            if res.lifted:
                removed += 1
            if res.reason == "unstable_sim":
                fails_in_row = pr.max_consecutive_failures  # a broken simulation ends the round
        if task.figure_dir and attempt == 0:
            _save_figure(task, rgbd, planned, outcome, target_name)
        fails_in_row = 0 if outcome.success else fails_in_row + 1
        if outcome.reason != "unstable_sim":
            t0 = time.perf_counter()
            world.settle(max_time=0.5)  # whatever was disturbed comes to rest; fallen objects leave the table
            timings["physics"] += time.perf_counter() - t0
        if pr.scene == "single" and target_name is None:
            target_name = pool[plan.placements[0].index]
        done = (
            not world.active_indices()
            or fails_in_row >= max(1, pr.max_consecutive_failures)
            or attempt + 1 >= max_attempts
            or outcome.reason in ("unstable_sim", "no_grasp")  # nothing moved: a retry would be identical
        )
        total = time.perf_counter() - t_att + (overhead if attempt == 0 else 0.0)
        timings["bookkeeping"] = max(0.0, total - sum(timings.values()))
        timings["total"] = total
        rec = AttemptRecord(
            protocol=pr.name,
            policy=task.policy,
            refine=task.refine,
            round=task.round,
            attempt=attempt,
            seed=task.seed,
            scene=scene,
            object=target_name,
            grasp=_grasp_dict(planned),
            outcome=outcome,
            objects_presented=presented,
            objects_removed=removed,
            round_done=done,
            timings=timings,
            version=VERSION,
        )
        records.append(rec.to_dict())
        if done:
            break
    if video is not None:
        video.close()
        executor.frame_callback = None
    return records


class _VideoWriter:
    """MP4 frames from the scene's side camera, one every ``Executor.frame_every`` steps (25 fps of sim time)."""

    def __init__(self, world, path: str, width: int = 640, height: int = 480):
        import cv2
        import mujoco

        from grasp_sim.world.scene import VIDEO_CAMERA_NAME

        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fps = 1.0 / (20 * world.model.opt.timestep)
        self._cv2 = cv2
        self._world = world
        self._cam = VIDEO_CAMERA_NAME
        self._renderer = mujoco.Renderer(world.model, height=height, width=width)
        self._out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
        if not self._out.isOpened():
            raise OSError(f"cannot write video {path}")

    def frame(self) -> None:
        self._renderer.update_scene(self._world.data, camera=self._cam)
        self._out.write(self._cv2.cvtColor(self._renderer.render(), self._cv2.COLOR_RGB2BGR))

    def close(self) -> None:
        self._out.release()
        self._renderer.close()


def _save_figure(task: RoundTask, rgbd, planned, outcome: Outcome, target: str | None) -> None:
    from grasp_sim.bench.figures import save_attempt_figure

    verdict = "lifted" if outcome.success else outcome.reason
    title = f"{task.protocol.name} round {task.round}: {task.policy} → {target or '-'} ({verdict})"
    image = planned.image if planned is not None else None
    if image is None and planned is not None:
        from grasp_sim.grasping.selection import world_grasp_to_image

        image = world_grasp_to_image(planned.world, rgbd.K, rgbd.T_world_cam)
    path = Path(task.figure_dir) / f"{task.protocol.name}_round{task.round:04d}.png"
    save_attempt_figure(path, rgbd.rgb, rgbd.depth, planned.maps if planned else None, image, title=title)


def _exit_with_parent(parent: int, period: float = 1.0) -> None:
    """Watchdog thread of a worker: exit when the driver process is gone (killed drivers left orphans)."""
    import threading

    def watch() -> None:
        while True:
            time.sleep(period)
            if os.getppid() != parent:
                os._exit(0)

    threading.Thread(target=watch, name="grasp_sim-parent-watch", daemon=True).start()


def _worker_init() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import multiprocessing

    if multiprocessing.parent_process() is not None:
        _exit_with_parent(os.getppid())
        _start_hang_watchdog()
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass


def _crash_records(task: RoundTask, message: str) -> list[dict[str, Any]]:
    pr = task.protocol
    rec = AttemptRecord(
        protocol=pr.name,
        policy=task.policy,
        refine=False,
        round=task.round,
        attempt=0,
        seed=task.seed,
        scene={
            "type": pr.scene,
            "objects": [],
            "arm": pr.arm,
            "gripper": pr.gripper,
            "camera": pr.camera,
            "appearance": pr.appearance.to_dict(),
        },
        object=None,
        grasp=None,
        outcome=Outcome.fail("worker_crash", message),
        objects_presented=0,
        objects_removed=0,
        round_done=True,
        timings={},
        version=VERSION,
    )
    return [rec.to_dict()]


# ------------------------------------------------------------------------------------- driver side
@dataclass
class RunSummary:
    results_path: Path
    records: list[AttemptRecord]
    rounds_run: int
    rounds_skipped: int
    wall_time: float


def run_protocol(
    protocol: Protocol,
    policy: str,
    out_dir: Path,
    workers: int = 1,
    policy_kwargs: dict[str, Any] | None = None,
    resume: bool = False,
    progress: bool = True,
    figures: int = 4,
    refine: bool = False,
    videos: int = 0,
    backend: str = "process",
    address: str | None = None,
    attempt_timeout: float | None = DEFAULT_ATTEMPT_TIMEOUT,
) -> RunSummary:
    """Run every round of ``protocol`` not yet in ``out_dir/results.jsonl`` and return all its records.

    backend: ``process`` (spawned local workers; in this process when ``workers == 1``) or ``ray`` (``workers``
    Ray actors on the cluster at ``address``, a local one when None). attempt_timeout: seconds the policy may take
    per attempt (None: unlimited).
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if backend not in BACKENDS:
        from grasp_sim.errors import UnknownNameError

        raise UnknownNameError("backend", backend, BACKENDS)
    if address is not None and backend != "ray":
        raise ValueError(f"--address is for the ray backend only (backend is {backend!r})")
    if attempt_timeout is not None and not (attempt_timeout > 0 and math.isfinite(attempt_timeout)):
        raise ValueError(f"attempt_timeout must be a positive number of seconds or None, got {attempt_timeout!r}")
    out_dir = Path(out_dir)
    path = out_dir / "results.jsonl"
    if path.exists() and not resume:
        raise FileExistsError(f"{path} exists: pass --resume to continue it, or choose another --out")
    kw = tuple(sorted((policy_kwargs or {}).items()))
    done_rounds: set[int] = set()
    if path.exists():
        for r in scan_results(path).records:
            if r.protocol == protocol.name and r.round_done:
                done_rounds.add(r.round)
    fig_dir = out_dir / "figures"
    tasks = [
        RoundTask(
            protocol,
            policy,
            kw,
            r,
            round_seed(protocol.seed, r),
            str(fig_dir) if r < figures else None,
            refine,
            str(out_dir / "videos" / f"{protocol.name}_round{r:04d}.mp4") if r < videos else None,
            attempt_timeout,
        )
        for r in _round_order(protocol)
        if r not in done_rounds
    ]
    t_start = time.perf_counter()
    bar = _progress(len(tasks), protocol.name, progress)
    with ResultsWriter(path) as writer:

        def sink(rows: list[dict[str, Any]]) -> None:
            for row in rows:
                writer.write(AttemptRecord.from_dict(row))
            bar.update(1)

        if backend == "ray":
            from grasp_sim.bench.ray_backend import run_ray

            run_ray(tasks, workers, sink, address=address)
        elif workers == 1:
            _worker_init()
            for t in tasks:
                sink(run_round(t))
        else:
            _run_pool(tasks, workers, sink)
    bar.close()
    records = [r for r in scan_results(path).records if r.protocol == protocol.name]
    return RunSummary(path, records, len(tasks), len(done_rounds), time.perf_counter() - t_start)


def _round_order(protocol: Protocol) -> list[int]:
    return list(range(protocol.n_rounds))


def _run_pool(tasks: list[RoundTask], workers: int, sink) -> None:
    """Distribute rounds over spawned worker processes, at most ``workers`` in flight.

    When a worker dies, every round that was in flight is a suspect: each is re-run alone in a fresh one-worker
    pool; one that kills its worker again is recorded as ``worker_crash`` (it ran twice), the others' results are
    kept. The remaining rounds go on in a new pool.
    """
    ctx = get_context("spawn")
    queue = sorted(tasks, key=lambda t: t.round)
    while queue:
        suspects: list[RoundTask] = []
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init) as ex:
            running: dict = {}
            broken = False
            while (queue or running) and not broken:
                while queue and len(running) < workers:
                    t = queue.pop(0)
                    running[ex.submit(run_round, t)] = t
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for f in done:
                    try:
                        rows = f.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    sink(rows)
                    del running[f]
            if broken:  # every round still in flight may have been the one that killed its worker
                suspects = list(running.values())
        for t in suspects:
            with ProcessPoolExecutor(max_workers=1, mp_context=ctx, initializer=_worker_init) as solo:
                try:
                    sink(solo.submit(run_round, t).result())
                except BrokenProcessPool:
                    sink(_crash_records(t, "the worker process died twice while running this round"))


class _NoBar:
    def update(self, n: int) -> None: ...
    def close(self) -> None: ...


def _progress(total: int, name: str, enabled: bool):
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, desc=name, unit="round", dynamic_ncols=True)


__all__ = ["BACKENDS", "DEFAULT_ATTEMPT_TIMEOUT", "RoundTask", "RunSummary", "round_seed", "run_protocol", "run_round"]
