"""Batched DLI inference for DLI-BP: K episodes step side by side in one process and share each network call.

A DLI call at batch 1 costs about as much as one at batch 8 (here: 2.4 ms and
2.6 ms on one thread of a busy core), and in a DLI-BP episode that call is the
largest cost after the physics. Each of the K episodes runs in its own thread
with its own twin, policy and random generators, and the episodes take turns: one
runs until its DLI asks for a prediction, then the next; their predictors
share one :class:`BatchedModel`, which evaluates the requests of all running
episodes in one forward pass, in episode order. A batch therefore always holds the same episodes in the same order,
whatever the threads' timing, so the episodes' numbers are reproducible for a
given group size (a different group size can change the last bits of the
network's output, so the group size is part of the experiment: ``[condition]
lockstep``).
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from lurebot_sim.runner.closed_loop import STOP, load_network, run_closed_loop
from lurebot_sim.runner.executors import single_thread


class BatchedModel:
    """One DLI network shared by ``members`` episodes, each of which sees it through :meth:`view`.

    The episodes take turns: one runs (its control steps, physics, fish) until
    it asks the network, then hands over to the next; the last one's request
    fires the batch and the first runs again. Only one thread is ever
    runnable, so the threads never compete for the interpreter lock.
    """

    def __init__(self, model, members: int):
        if members < 1:
            raise ValueError(f"members must be >= 1; got {members}")
        self.model = model
        self._lock = threading.Lock()
        self._wake = {m: threading.Condition(self._lock) for m in range(members)}
        self._active = list(range(members))
        self._turn = 0
        self._pending: dict[int, np.ndarray] = {}
        self._results: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._error: BaseException | None = None
        self.batches = 0
        self.requests = 0

    def view(self, member: int) -> "_MemberModel":
        return _MemberModel(self, member)

    def start(self, member: int) -> None:
        """Block until it is ``member``'s turn to run (call once, before its episode starts)."""
        with self._lock:
            self._wait(member, lambda: self._turn == member)

    def predict(self, member: int, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            if member not in self._active:
                raise RuntimeError(f"episode {member} has left the batch")
            self._pending[member] = x
            self.requests += 1
            self._hand_over(self._active.index(member) + 1)
            self._wait(member, lambda: member in self._results and self._turn == member)
            return self._results.pop(member)

    def leave(self, member: int) -> None:
        """An episode ended (or failed): the others no longer wait for it."""
        with self._lock:
            if member not in self._active:
                return
            i = self._active.index(member)
            self._active.remove(member)
            self._pending.pop(member, None)
            if self._turn == member and self._active:
                self._hand_over(i)

    def stop(self) -> None:
        """Wake every waiting episode with an error (the group is being interrupted)."""
        with self._lock:
            self._error = KeyboardInterrupt("the lockstep group was interrupted")
            for c in self._wake.values():
                c.notify_all()

    def _wait(self, member, ready):
        while not ready():
            if self._error is not None:
                raise RuntimeError("the batched DLI call failed in another episode") from self._error
            self._wake[member].wait()

    def _hand_over(self, position: int) -> None:
        # Called with the lock held. The turn goes to the next episode in order
        # that has not asked yet; when every running episode has asked, the batch fires.
        if self._active and set(self._pending) >= set(self._active):
            self._fire()
            self._turn = self._active[0]
        elif self._active:
            self._turn = self._active[position % len(self._active)]
        self._wake[self._turn].notify()

    def _fire(self) -> None:
        order = sorted(self._pending)
        xs = [self._pending[m] for m in order]
        sizes = [len(x) for x in xs]
        try:
            mu, sigma = self.model.predict(np.concatenate(xs))
        except BaseException as exc:  # every waiting episode is told, none waits forever
            self._error = exc
            self._pending.clear()
            for c in self._wake.values():
                c.notify_all()
            raise
        start = 0
        for m, n in zip(order, sizes):
            self._results[m] = (mu[start:start + n], sigma[start:start + n])
            start += n
        self._pending.clear()
        self.batches += 1


class _MemberModel:
    """What one episode's predictor sees: the real model, except that ``predict`` goes through the batch."""

    def __init__(self, batch: BatchedModel, member: int):
        self._batch = batch
        self._member = member

    def predict(self, x: np.ndarray):
        return self._batch.predict(self._member, x)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._batch.model, name)


def run_lockstep(exp, indices: list[int], seeds: list[int], paths: list, diverge_radius: float | None = None,
                 progress_files: list | None = None, metadata: list[dict] | None = None):
    """Run the DLI-BP episodes ``indices`` side by side; returns their Trajectories (or the exception each raised).

    ``metadata[j]``: the record of episode ``indices[j]`` (written with it; ``lockstep`` is added).
    """
    network = load_network(exp["dli"]["weights"])
    k = len(indices)
    batch = BatchedModel(network, k)
    results: list[Any] = [None] * k

    def one(j):
        try:
            # torch's thread count is per OS thread under OpenMP: a new thread starts at one per core
            # unless told, and the network's matrix products then split (and round) differently.
            single_thread()
            batch.start(j)
            meta = {**(metadata[j] if metadata else {}), "lockstep": k}
            results[j] = run_closed_loop(exp, indices[j], seeds[j], path=paths[j], diverge_radius=diverge_radius,
                                         metadata=meta, network=network, shared=batch.view(j), lockstep=k,
                                         progress_file=progress_files[j] if progress_files else None)
        except BaseException as exc:  # handed back to the caller, the other episodes go on
            results[j] = exc
        finally:
            batch.leave(j)

    if k == 1:
        one(0)
    else:
        threads = [threading.Thread(target=one, args=(j,), name=f"episode-{indices[j]}") for j in range(k)]
        for t in threads:
            t.start()
        try:
            for t in threads:
                t.join()
        except KeyboardInterrupt:
            # Ctrl-C in this process: every episode stops within a few steps (its partial file removed).
            STOP.set()
            batch.stop()
            for t in threads:
                t.join()
            STOP.clear()
            raise
    return results
