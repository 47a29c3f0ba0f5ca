"""How the learner drives its K actors: the `ActorPool` interface and its local-process transport.

A pool runs the exploring actors (Algorithm 1's actor lines 1-7) and the evaluator wherever its
transport puts them, and reports to its `PoolHost` (the `Trainer`): every environment step's
transitions, every evaluation, every dead actor before it is replaced. The learner, the replay,
evaluation records, checkpoints and resume are the host's and the same for every transport:

- `LocalActorPool` (`--backend local`): `spawn`ed processes on this machine, weights through shared
  memory, one pipe per child, step permits from `SharedCounters`;
- `locoman.rl.ray_actors.RayActorPool` (`--backend ray`): Ray Core actors on a cluster.

Both keep to the learner's samples-per-insert budget (`RateLimit`), restart a dead actor with a new
seed and give its unfinished steps back to the budget.
"""

from __future__ import annotations

import multiprocessing
import time
from dataclasses import dataclass
from multiprocessing.connection import Connection
from multiprocessing.connection import wait as wait_connections
from multiprocessing.process import BaseProcess
from typing import Any, Protocol

import numpy as np
import torch

from locoman.processes import children_ignore_interrupts
from locoman.rl.actor import Episode, RateLimit, SharedCounters, actor_process, evaluator_process
from locoman.rl.replay import Transition
from locoman.spec.training import TrainingSpec

MAX_RESTARTS = 10  # per actor slot; beyond that the run fails with the actor's error
EVAL_SEED_OFFSET = 1_000_000  # evaluation episodes never share seeds with exploration


class TrainingError(Exception):
    """The run cannot go on; the message is one line for the CLI (exit code 1)."""


class BackendError(TrainingError):
    """The actor backend cannot be used as asked (Ray missing, no cluster at --address): a usage error (exit 2)."""


class ClusterLostError(TrainingError):
    """The learner lost its connection to the actors' cluster; the run stopped at a checkpoint (exit 1)."""


def actor_seed(spec: TrainingSpec, actor: int, generation: int) -> int:
    """The seed of actor slot `actor`'s `generation`-th process: a restarted actor explores anew."""
    return spec.seed + 1 + actor + 1000 * generation


class PoolHost(Protocol):
    """What a pool reports to: the learner's side of the run (`Trainer`)."""

    def received(self, transitions: list[Transition], episode: Episode | None) -> None:
        """One environment step's N-step transitions (and the episode it ended)."""

    def evaluated(self, step: int, result: dict[str, Any], weights: np.ndarray) -> None:
        """The evaluation of the policy weights pushed at learner step `step`."""

    def restarting(self, actor: int | None, exitcode: int | None, error: str, restarts: int) -> None:
        """Actor slot `actor` (None: the evaluator) died; raises TrainingError past MAX_RESTARTS."""


class ActorPool(Protocol):
    """K exploring actors (and the evaluator, with `eval_process`) fed with weights, read for data."""

    @property
    def evaluating(self) -> bool:
        """Whether the pool's evaluator evaluates the pushed weights (else the learner evaluates)."""

    def start(
        self, weights: torch.Tensor, evaluated: torch.Tensor, learner_steps: int, env_steps: int, last_eval_step: int
    ) -> None:
        """Start the actors at the run's counters with the policy's flat weight vector (and the
        evaluator with `evaluated`'s: the same, or the Polyak average of `policy_average`)."""

    def push(self, weights: torch.Tensor, evaluated: torch.Tensor, learner_steps: int) -> None:
        """Algorithm 1 line 11: the actors act with these weights from their next step on; the
        evaluator's next evaluation takes `evaluated`."""

    def exchange(self, learner_steps: int, timeout: float) -> bool:
        """Report what arrived (waiting up to `timeout` s for something), replace dead actors, grant
        steps within the rate limit at `learner_steps`. False once the actors used up the budget."""

    def stop(self) -> None:
        """Tell the actors to stop now (an interrupt: the learner checkpoints meanwhile)."""

    def close(self) -> None:
        """Stop and collect every actor and the evaluator."""


@dataclass
class _ProcessSlot:
    process: BaseProcess | None = None
    connection: Connection | None = None
    restarts: int = 0
    done: bool = False
    received: int = 0  # environment steps received from the current process
    last_error: str = ""


def _read(slot: _ProcessSlot) -> tuple | None:
    """The next message on a child's pipe; None (and the pipe closed) once the child is gone."""
    assert slot.connection is not None
    try:
        return slot.connection.recv()
    except (EOFError, OSError):
        slot.connection.close()
        slot.connection = None
        return None


class LocalActorPool:
    """K `spawn`ed actor processes and the evaluator process on this machine.

    Weights go through shared memory every `actor_update_period` learner steps; each child sends one
    message per environment step (or evaluation) through its own pipe, so a killed actor cannot
    corrupt another's channel. Actors take a permit from `SharedCounters` before each step.
    """

    def __init__(
        self,
        host: PoolHost,
        target: str,
        spec: TrainingSpec,
        actors: int,
        total_steps: int,
        generations: list[int],
    ):
        self.host, self.target, self.spec, self.actors, self.total_steps = host, target, spec, actors, total_steps
        self.generations = generations  # the run's, checkpointed: seeds never repeat across restarts and resumes
        self.limit = RateLimit(spec, actors)
        self._context = multiprocessing.get_context("spawn")
        self._spec_json = spec.model_dump_json()
        self.slots = [_ProcessSlot() for _ in range(actors)]
        self.evaluator: _ProcessSlot | None = None
        self._last_eval_step = 0

    @property
    def evaluating(self) -> bool:
        return self.evaluator is not None

    def start(
        self, weights: torch.Tensor, evaluated: torch.Tensor, learner_steps: int, env_steps: int, last_eval_step: int
    ) -> None:
        context = self._context
        self._weights = context.RawArray("f", weights.numel())
        self._eval_weights = context.RawArray("f", evaluated.numel())  # the evaluator's
        self._weights_lock = context.Lock()
        self._flat = torch.frombuffer(self._weights, dtype=torch.float32)
        self._eval_flat = torch.frombuffer(self._eval_weights, dtype=torch.float32)
        self.counters = SharedCounters(
            env_steps=context.Value("q", env_steps),
            learner_steps=context.RawValue("q", learner_steps),
            weights_version=context.RawValue("q", 0),
            stop=context.Event(),
            permits=context.RawArray("q", self.actors),
            weights_step=context.RawValue("q", learner_steps),
        )
        self.push(weights, evaluated, learner_steps)
        self._last_eval_step = max(0, last_eval_step)
        for index in range(self.actors):
            self._start_actor(index)
        if self.spec.eval_process:
            self._start_evaluator()

    def push(self, weights: torch.Tensor, evaluated: torch.Tensor, learner_steps: int) -> None:
        with self._weights_lock:
            self._flat.copy_(weights)
            self._eval_flat.copy_(evaluated)
            self.counters.weights_version.value += 1
            self.counters.weights_step.value = learner_steps

    def exchange(self, learner_steps: int, timeout: float) -> bool:
        self.counters.learner_steps.value = learner_steps
        self._receive(timeout)
        self._supervise()
        self._receive_evaluations()
        return not all(slot.done for slot in self.slots)

    def stop(self) -> None:
        self.counters.stop.set()

    # -- the actors -------------------------------------------------------------------------------
    def _start_actor(self, index: int) -> None:
        slot = self.slots[index]
        receiver, sender = self._context.Pipe(duplex=False)
        seed = actor_seed(self.spec, index, self.generations[index])
        self.generations[index] += 1
        process = self._context.Process(
            target=actor_process,
            name=f"locoman-actor-{index}",
            daemon=True,
            args=(
                self.target,
                self._spec_json,
                index,
                seed,
                self.actors,
                self.total_steps,
                self.counters,
                self._weights,
                self._weights_lock,
                sender,
            ),
        )
        with children_ignore_interrupts():  # Ctrl-C is the learner's (it checkpoints, then stops us)
            process.start()
        sender.close()  # the child holds the only write end: its death gives EOF here
        slot.process, slot.connection, slot.received, slot.done = process, receiver, 0, False

    def _receive(self, timeout: float) -> None:
        connections = [slot.connection for slot in self.slots if slot.connection is not None]
        if not connections:
            time.sleep(timeout)
            return
        ready = set(wait_connections(connections, timeout=timeout))
        for slot in self.slots:
            while slot.connection is not None and slot.connection in ready and slot.connection.poll():
                message = _read(slot)
                if message is None:
                    break
                self._handle(slot, message)

    def _handle(self, slot: _ProcessSlot, message: tuple) -> None:
        if message[0] == "data":
            _, transitions, episode = message
            slot.received += 1
            self.host.received(transitions, episode)
        elif message[0] == "done":
            slot.done = True
        elif message[0] == "error":
            slot.last_error = message[1]

    def _supervise(self) -> None:
        for index, slot in enumerate(self.slots):
            assert slot.process is not None
            if slot.done or slot.process.is_alive():
                continue
            if slot.connection is not None:  # read what it sent before it died
                self._receive(timeout=0.0)
                if slot.done:
                    continue
            slot.process.join()
            # The dead process's permits for steps that never arrived go back to the budget.
            with self.counters.env_steps.get_lock():
                self.counters.env_steps.value -= self.counters.permits[index] - slot.received
                self.counters.permits[index] = 0
            slot.restarts += 1
            error = slot.last_error or f"exit code {slot.process.exitcode}"
            self.host.restarting(index, slot.process.exitcode, error, slot.restarts)
            if slot.connection is not None:
                slot.connection.close()
                slot.connection = None
            slot.last_error = ""
            self._start_actor(index)

    # -- the evaluator process (Acme's evaluator: evaluation never pauses the actors) ---------------
    def _start_evaluator(self) -> None:
        receiver, sender = self._context.Pipe(duplex=False)
        process = self._context.Process(
            target=evaluator_process,
            name="locoman-evaluator",
            daemon=True,
            args=(
                self.target,
                self._spec_json,
                self.spec.seed + EVAL_SEED_OFFSET,
                self._last_eval_step,
                self.counters,
                self._eval_weights,
                self._weights_lock,
                sender,
            ),
        )
        with children_ignore_interrupts():  # Ctrl-C is the learner's (it checkpoints, then stops us)
            process.start()
        sender.close()
        restarts = self.evaluator.restarts if self.evaluator is not None else 0
        self.evaluator = _ProcessSlot(process=process, connection=receiver, restarts=restarts)

    def _receive_evaluations(self) -> None:
        slot = self.evaluator
        if slot is None:
            return
        while slot.connection is not None and slot.connection.poll():
            message = _read(slot)
            if message is None:
                break
            if message[0] == "eval":
                _, step, result, vector = message
                self._last_eval_step = step
                self.host.evaluated(step, result, vector)
            elif message[0] == "error":
                slot.last_error = message[1]
        assert slot.process is not None
        if not slot.process.is_alive() and slot.connection is None:
            slot.process.join()
            slot.restarts += 1
            error = slot.last_error or f"exit code {slot.process.exitcode}"
            self.host.restarting(None, slot.process.exitcode, error, slot.restarts)
            self._start_evaluator()

    def close(self) -> None:
        self.counters.stop.set()
        deadline = time.monotonic() + 5.0
        evaluator, self.evaluator = self.evaluator, None  # the final evaluation runs in the learner
        for slot in self.slots + ([evaluator] if evaluator is not None else []):
            if slot.process is None:
                continue
            while slot.process.is_alive() and time.monotonic() < deadline:
                if slot.connection is not None and slot.connection.poll(0.01):  # unblock a full pipe
                    try:
                        slot.connection.recv()
                    except (EOFError, OSError):
                        slot.connection = None
                slot.process.join(0.01)
            if slot.process.is_alive():
                slot.process.terminate()
                slot.process.join(1.0)
            if slot.connection is not None:
                slot.connection.close()
