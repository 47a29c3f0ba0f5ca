"""D4PG actors on Ray (`locoman train --backend ray`): Algorithm 1's K actors as Ray Core actors.

The learner, its replay and everything the run directory holds stay in the `Trainer` (this
process, the Ray driver); only the transport differs from `LocalActorPool`:

- each `RayActor` holds its own environment, policy copy and N-step builder (an `ActorLoop`, the
  same code as a local actor process) and is seeded as a local actor would be;
- weights go out through the object store (`ray.put` once per `actor_update_period` learner steps;
  an actor gets the reference with its next call only when its copy is older);
- transitions come back in batches: each call `steps(weights, learner_steps, permits, seconds)`
  grants up to `permits` environment steps and returns their transitions after them or after
  `seconds`, whichever comes first. The driver grants only what the rate limit allows
  (`RateLimit.env_steps_allowed`), so actors never run ahead of the samples-per-insert budget;
  a call's unused permits go back to the budget when it returns;
- a dead actor (killed, its node lost, an exception in its environment) is replaced by a new one
  with a new seed, and the permits of its call in flight go back to the budget: its unfinished
  steps are redone;
- the learner probes the cluster's GCS every few seconds: when it cannot reach it, the run stops
  with a checkpoint and a `ClusterLostError` (Ray would otherwise end the driver after a minute).

Importing this module imports Ray; `locoman.rl.train.ray_backend()` says how to install it.
"""

from __future__ import annotations

import ipaddress
import logging
import math
import os
import signal
import socket
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, TypeVar

import numpy as np
import ray
import torch
from ray.actor import ActorHandle, ActorProxy
from ray.exceptions import ActorUnavailableError, RayActorError, RayTaskError

from locoman.rl.actor import ActorLoop, Episode, RateLimit, env_and_policy, evaluate
from locoman.rl.actor_pool import (
    EVAL_SEED_OFFSET,
    BackendError,
    ClusterLostError,
    PoolHost,
    TrainingError,
    actor_seed,
)
from locoman.rl.envs import is_task_file
from locoman.rl.replay import Transition
from locoman.spec.training import TrainingSpec

MAX_PERMITS = 1000  # environment steps granted per call at most
BATCH_SECONDS = 0.5  # a call returns after this long even with permits left: data arrives steadily
PROBE_PERIOD_S = 2.0  # how often the learner checks that it still reaches the cluster
PROBE_TRIES = 3  # failed connections, a second apart, before the cluster counts as lost

Step = tuple[list[Transition], Episode | None]
KEEP_WEIGHTS = np.zeros(0, dtype=np.float32)


class RayActor:
    """One exploring actor in a Ray worker process: an `ActorLoop` stepped in granted batches."""

    def __init__(self, target: str, spec_json: str, actor_id: int, seed: int):
        torch.set_num_threads(1)
        spec = TrainingSpec.model_validate_json(spec_json)
        env, self.policy = env_and_policy(target, spec)
        self.loop = ActorLoop(target, spec, actor_id, seed, self.policy, env=env)

    @ray.method
    def node(self) -> str:
        """The node the actor runs on (its first call: the actor is up once this returns)."""
        return ray.get_runtime_context().get_node_id()

    @ray.method
    def steps(self, weights: np.ndarray, learner_steps: int, permits: int, seconds: float) -> list[Step]:
        """Up to `permits` environment steps (fewer once `seconds` have passed), with `weights` first
        unless empty (`KEEP_WEIGHTS`: the actor has the newest already)."""
        if weights.size:  # actor line 1: the latest pushed weights
            torch.nn.utils.vector_to_parameters(torch.tensor(weights), self.policy.parameters())
        deadline = time.monotonic() + seconds
        done: list[Step] = []
        while len(done) < permits and (not done or time.monotonic() < deadline):
            done.append(self.loop.step(learner_steps))
        return done


class RayEvaluator:
    """The evaluator as a Ray actor: the deterministic policy on the run's evaluation seeds."""

    def __init__(self, target: str, spec_json: str, seed: int):
        torch.set_num_threads(1)
        self.spec = TrainingSpec.model_validate_json(spec_json)
        self.env, self.policy = env_and_policy(target, self.spec)
        self.policy.eval()
        self.seed = seed

    @ray.method
    def node(self) -> str:
        return ray.get_runtime_context().get_node_id()

    @ray.method
    def evaluate(self, weights: np.ndarray) -> dict[str, Any]:
        torch.nn.utils.vector_to_parameters(torch.tensor(weights), self.policy.parameters())
        result = evaluate(self.policy, self.env, self.spec.eval_episodes, self.seed)
        assert result is not None  # only a stop event ends an evaluation early
        return result


# -- the cluster ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class RayCluster:
    """The Ray cluster a run's actors live on."""

    address: str | None  # --address as given; None: a Ray instance started for this run
    gcs_address: str  # host:port of the cluster's GCS, probed to notice a lost connection
    cpus_here: int  # CPUs this machine's node offers the cluster: actors Ray may place beside the learner


@contextmanager
def connect(address: str | None, cpus: int) -> Iterator[RayCluster]:
    """Connect to the cluster at `address`, or start a Ray instance of `cpus` CPUs on loopback for the
    run when None; at the end (also after an interrupt) disconnect, or shut that instance down.

    A Ray this process had initialised before (a test's, a notebook's) is used and left running.
    """
    if ray.is_initialized():
        yield _cluster(address)
        return
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    handlers = {number: signal.getsignal(number) for number in (signal.SIGINT, signal.SIGTERM)}
    try:
        if address is None:
            with loopback_only():
                ray.init(address="local", num_cpus=cpus, include_dashboard=False, logging_level=logging.WARNING)
        else:
            check_address(address)
            # Ray maps 127.0.0.1 to this machine's network address unless told it cannot form a cluster.
            with loopback_only() if _is_loopback(address.rpartition(":")[0]) else nullcontext():
                ray.init(address=address, logging_level=logging.WARNING)
    except (ConnectionError, RuntimeError, ValueError) as error:
        if address is not None:
            raise BackendError(f"--address {address}: no Ray cluster to connect to ({_first_line(error)})") from None
        raise TrainingError(f"could not start a local Ray instance ({_first_line(error)})") from None
    finally:  # ray.init installs its own SIGTERM handler; the run's (a checkpoint, then exit 1) comes back
        if threading.current_thread() is threading.main_thread():
            for number, handler in handlers.items():
                if handler is not None:
                    signal.signal(number, handler)
    try:
        yield _cluster(address)
    finally:
        ray.shutdown()


def check_address(address: str) -> None:
    """A BackendError at once when nothing listens at a host:port `address` (Ray would retry for minutes)."""
    host, _, port = address.rpartition(":")
    if host and port.isdigit():
        reason = _unreachable(host, int(port))
        if reason is not None:
            raise BackendError(f"--address {address}: no Ray cluster to connect to ({reason})")


def _cluster(address: str | None) -> RayCluster:
    context = ray.get_runtime_context()
    here = context.get_node_id()
    cpus = next((node["Resources"].get("CPU", 0) for node in ray.nodes() if node["NodeID"] == here), 0)
    return RayCluster(address, context.gcs_address, int(cpus))


@contextmanager
def loopback_only() -> Iterator[None]:
    """Ray binds every interface unless it believes it cannot form a cluster (its switch for Windows
    and macOS); an instance for one run needs no network, so it listens on 127.0.0.1 only."""
    from ray._private import ray_constants

    name, previous_env = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", os.environ.get("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER")
    previous = ray_constants.ENABLE_RAY_CLUSTER
    os.environ[name], ray_constants.ENABLE_RAY_CLUSTER = "0", False  # the env var reaches Ray's processes
    try:
        yield
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = previous
        if previous_env is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = previous_env


def _kill(handle: ActorProxy[RayActor] | ActorProxy[RayEvaluator] | None) -> None:
    if isinstance(handle, ActorHandle):  # what .remote() returns (ActorProxy also admits the class, for typing)
        ray.kill(handle, no_restart=True)


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return host == "localhost"


def _unreachable(host: str, port: int, tries: int = 1) -> str | None:
    """Why a TCP connection to host:port fails (`tries` times, a second apart), None when it succeeds."""
    reason = ""
    for attempt in range(tries):
        try:
            with socket.create_connection((host.strip("[]"), port), timeout=1.0):
                return None
        except OSError as error:
            reason = error.strerror or type(error).__name__
            if attempt + 1 < tries:
                time.sleep(1.0)
    return reason


def _first_line(error: BaseException) -> str:
    return (str(error).strip().splitlines() or [type(error).__name__])[0]


def _actor_error(error: BaseException) -> str:
    """One line on why a Ray actor's call failed: the exception it raised, else Ray's reason."""
    if isinstance(error, RayTaskError) and error.cause is not None:
        return f"{type(error.cause).__name__}: {_first_line(error.cause)}"
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    if isinstance(error, RayActorError) and error.actor_init_failed:  # the traceback ends with the exception
        return lines[-1] if lines else type(error).__name__
    return lines[0] if lines else type(error).__name__


# -- the pool ------------------------------------------------------------------------------------
Remote = TypeVar("Remote", "RayActor", "RayEvaluator")


@dataclass
class _RaySlot(Generic[Remote]):
    name: str = ""
    handle: ActorProxy[Remote] | None = None
    call: ray.ObjectRef | None = None  # the call in flight
    permits: int = 0  # environment steps granted to the call in flight
    version: int = -1  # weights version the actor holds
    up: bool = False  # its first call (node) returned: it may be granted steps
    restarts: int = 0


class RayActorPool:
    """K `RayActor`s (and a `RayEvaluator` with `eval_process`) on `cluster`, driven from the learner."""

    def __init__(
        self,
        host: PoolHost,
        cluster: RayCluster,
        target: str,
        spec: TrainingSpec,
        actors: int,
        total_steps: int,
        generations: list[int],
        warn: Callable[[str], None],
    ):
        self.host, self.cluster, self.spec, self.actors, self.total_steps = host, cluster, spec, actors, total_steps
        self.generations, self.warn = generations, warn
        # Ray workers do not share the learner's working directory: a task file goes by its full path.
        self.target = str(Path(target).resolve()) if is_task_file(target) else target
        self.limit = RateLimit(spec, actors)
        self._spec_json = spec.model_dump_json()
        self._actor_class = ray.remote(num_cpus=1, max_restarts=0)(RayActor)
        self._evaluator_class = ray.remote(num_cpus=1, max_restarts=0)(RayEvaluator)
        self.slots: list[_RaySlot[RayActor]] = [_RaySlot() for _ in range(actors)]
        self.evaluator: _RaySlot[RayEvaluator] | None = None
        self._started = 0  # environment steps granted (E), less those given back
        self._learner_steps = 0
        self._version = 0
        self._weights = np.zeros(0, dtype=np.float32)
        self._eval_weights = self._weights
        self._weights_ref: ray.ObjectRef[np.ndarray] | None = None
        self._weights_step = 0
        self._last_eval_step = 0
        self._evaluating: tuple[int, np.ndarray] | None = None  # learner step and weights of the evaluation in flight
        self._probed = time.monotonic()
        self._lost = False

    @property
    def evaluating(self) -> bool:
        return self.evaluator is not None

    def start(
        self, weights: torch.Tensor, evaluated: torch.Tensor, learner_steps: int, env_steps: int, last_eval_step: int
    ) -> None:
        self._started, self._learner_steps = env_steps, learner_steps
        self._last_eval_step = max(0, last_eval_step)
        need = self.actors + (1 if self.spec.eval_process else 0)
        have = ray.cluster_resources().get("CPU", 0)
        if have < need:
            self.warn(
                f"warning: the Ray cluster has {have:g} CPUs for {need} actors (one CPU each, the evaluator "
                "included): some wait until CPUs free up"
            )
        self.push(weights, evaluated, learner_steps)
        for index in range(self.actors):
            self._start_actor(index)
        if self.spec.eval_process:
            self._start_evaluator()

    def push(self, weights: torch.Tensor, evaluated: torch.Tensor, learner_steps: int) -> None:
        self._weights = weights.numpy().copy()
        self._weights_ref = ray.put(self._weights)
        # kept: the evaluation of these weights records them (put in the object store when evaluated)
        self._eval_weights = self._weights if evaluated is weights else evaluated.numpy().copy()
        self._version += 1
        self._weights_step = learner_steps

    def exchange(self, learner_steps: int, timeout: float) -> bool:
        self._learner_steps = learner_steps
        if time.monotonic() - self._probed >= PROBE_PERIOD_S:
            self._check_cluster()
        self._grant()
        self._evaluate_if_due()
        calls = {slot.call: index for index, slot in self._indexed() if slot.call is not None}
        if not calls:
            time.sleep(timeout)
        elif ray.wait(list(calls), num_returns=1, timeout=timeout)[0]:
            ready, _ = ray.wait(list(calls), num_returns=len(calls), timeout=0)
            for ref in ready:
                self._collect(calls[ref], ref)
            self._grant()  # at once: the actors work while the learner learns
        return any(slot.call is not None for slot in self.slots) or self._started < self.total_steps

    def stop(self) -> None:
        if self._lost:  # nothing to tell: Ray calls would only wait for the cluster
            return
        for _, slot in self._indexed():
            _kill(slot.handle)
            slot.handle, slot.call = None, None

    def close(self) -> None:
        self.stop()
        self.evaluator = None  # the final evaluation runs in the learner

    # -- granting steps (the rate limit) and collecting them ----------------------------------------
    def _indexed(self) -> list[tuple[int | None, _RaySlot[RayActor] | _RaySlot[RayEvaluator]]]:
        """(index, slot) of every actor, then (None, slot) of the evaluator."""
        evaluator = [(None, self.evaluator)] if self.evaluator is not None else []
        return [*enumerate(self.slots), *evaluator]

    def _grant(self) -> None:
        """Give the idle actors the steps the rate limit allows, split evenly, the newest weights with them."""
        budget = min(self.limit.env_steps_allowed(self._learner_steps), self.total_steps) - self._started
        idle = [slot for slot in self.slots if slot.up and slot.handle is not None and slot.call is None]
        for position, slot in enumerate(idle):
            if budget <= 0:
                return
            permits = min(MAX_PERMITS, math.ceil(budget / (len(idle) - position)))
            weights = self._weights_ref if slot.version != self._version else KEEP_WEIGHTS
            assert slot.handle is not None and weights is not None
            slot.call = slot.handle.steps.remote(weights, self._learner_steps, permits, BATCH_SECONDS)
            slot.permits, slot.version = permits, self._version
            self._started += permits
            budget -= permits

    def _collect(self, index: int | None, ref: ray.ObjectRef) -> None:
        """The result of actor `index`'s call (None: the evaluator's): steps, an evaluation, or its death."""
        slot = self._slot(index)
        permits, slot.call, slot.permits = slot.permits, None, 0
        try:
            result = ray.get(ref)
        except ActorUnavailableError:  # maybe for a moment (its node is slow to answer): ask it again
            self._started -= permits
            self._check_cluster()
            if not slot.up and slot.handle is not None:
                slot.call = slot.handle.node.remote()
            return
        except (RayActorError, RayTaskError) as error:  # it died, or its environment raised: replace it
            self._started -= permits  # its unfinished steps go back to the budget
            self._replace(index, error)
            return
        if not slot.up:  # the answer to its first call, `node`
            slot.up = True
        elif index is None:
            assert self._evaluating is not None
            (step, weights), self._evaluating = self._evaluating, None
            self._last_eval_step = step
            self.host.evaluated(step, result, weights)
        else:
            self._started -= permits - len(result)  # permits it had no time for
            for transitions, episode in result:
                self.host.received(transitions, episode)

    def _slot(self, index: int | None) -> _RaySlot[RayActor] | _RaySlot[RayEvaluator]:
        if index is not None:
            return self.slots[index]
        assert self.evaluator is not None
        return self.evaluator

    def _replace(self, index: int | None, error: BaseException) -> None:
        self._check_cluster()  # a lost cluster is not a dead actor
        slot = self._slot(index)
        _kill(slot.handle)  # an actor whose environment raised is still alive
        slot.handle, slot.restarts = None, slot.restarts + 1
        self.host.restarting(index, None, _actor_error(error), slot.restarts)
        if index is None:
            self._evaluating = None
            self._start_evaluator()
        else:
            self._start_actor(index)

    # -- starting actors ----------------------------------------------------------------------------
    def _start_actor(self, index: int) -> None:
        slot = self.slots[index]
        generation = self.generations[index]
        self.generations[index] += 1
        slot.name = f"locoman-actor-{index}.{generation}"
        slot.handle = self._actor_class.options(name=slot.name).remote(
            self.target, self._spec_json, index, actor_seed(self.spec, index, generation)
        )
        slot.call, slot.permits, slot.version, slot.up = slot.handle.node.remote(), 0, -1, False

    def _start_evaluator(self) -> None:
        slot: _RaySlot[RayEvaluator] = self.evaluator or _RaySlot()
        slot.name = f"locoman-evaluator.{slot.restarts}"
        slot.handle = self._evaluator_class.options(name=slot.name).remote(
            self.target, self._spec_json, self.spec.seed + EVAL_SEED_OFFSET
        )
        slot.call, slot.up = slot.handle.node.remote(), False
        self.evaluator = slot

    def _evaluate_if_due(self) -> None:
        """The newest pushed weights, once `eval_period` learner steps passed since those last evaluated."""
        slot = self.evaluator
        if slot is None or not slot.up or slot.handle is None or slot.call is not None:
            return
        if self._weights_step < self._last_eval_step + self.spec.eval_period:
            return
        assert self._weights_ref is not None
        weights = self._weights_ref if self._eval_weights is self._weights else ray.put(self._eval_weights)
        slot.call = slot.handle.evaluate.remote(weights)
        self._evaluating = (self._weights_step, self._eval_weights)

    # -- the connection to the cluster --------------------------------------------------------------
    def _check_cluster(self) -> None:
        """Raise ClusterLostError when the cluster's GCS cannot be reached (PROBE_TRIES times, 1 s apart)."""
        host, _, port = self.cluster.gcs_address.rpartition(":")
        reason = _unreachable(host, int(port), tries=PROBE_TRIES)
        if reason is None:
            self._probed = time.monotonic()
            return
        self._lost = True
        where = self.cluster.address or "started for this run"
        raise ClusterLostError(
            f"lost the connection to the Ray cluster ({where}; its GCS {self.cluster.gcs_address}: {reason})"
        )
