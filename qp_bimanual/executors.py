"""Where a sweep's independent runs execute: this process, local worker processes, or a
Ray cluster (``qp-bimanual study --executor local|ray``).

Every executor maps one picklable function over argument lists and returns the results
in the order given, so a sweep's result does not depend on where it ran: each run is
seeded by its own arguments and shares no state with the others (runs in spawned
processes or Ray workers inherit no threads or solver state).

Ray is an optional extra (``pip install -e ".[ray]"``). With ``ray_address`` set the
sweep joins that running cluster (``auto``, ``HOST:PORT`` or ``ray://HOST:10001``),
whose workers must have this package installed; without it a local Ray instance with
``jobs`` CPUs is started for the sweep and shut down after it.
"""

from __future__ import annotations

import multiprocessing
import socket
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

from qp_bimanual.errors import ConfigError, MissingDependencyError

EXECUTORS: tuple[str, ...] = ("local", "ray")
RAY_INSTALL = 'pip install -e ".[ray]"'
CONNECT_TIMEOUT_S = 5.0  # [s] a cluster address must answer within this (Ray retries for minutes)


@dataclass(frozen=True)
class Executor:
    """How to run a sweep.

    Attributes:
        kind: ``local`` (``jobs`` spawned worker processes; 1: this process) or ``ray``.
        jobs: local worker processes, or the CPUs of a local Ray instance [-].
        ray_address: a running Ray cluster to join (None: start a local instance).
    """

    kind: str = "local"
    jobs: int = 1
    ray_address: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in EXECUTORS:
            raise ConfigError(f"executor must be one of {', '.join(EXECUTORS)}, got {self.kind!r}")
        if isinstance(self.jobs, bool) or not isinstance(self.jobs, int) or self.jobs < 1:
            raise ConfigError(f"jobs must be an integer >= 1, got {self.jobs!r}")
        if self.ray_address is not None:
            if self.kind != "ray":
                raise ConfigError("a Ray address needs the ray executor (--executor ray)")
            if not isinstance(self.ray_address, str) or not self.ray_address.strip():
                raise ConfigError(f"the Ray address must be a non-empty string, got "
                                  f"{self.ray_address!r}")  # fmt: skip

    def map(self, fn: Callable[..., Any], *args: Sequence[Any]) -> list[Any]:
        """``[fn(a, b, ...) for a, b, ... in zip(*args)]``, in that order."""
        calls = list(zip(*args))
        if not calls:
            return []
        if self.kind == "ray":
            return _ray_map(fn, calls, self.jobs, self.ray_address)
        if self.jobs == 1:
            return [fn(*call) for call in calls]
        # spawned workers: nothing (threads, solver state) is inherited from this process
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(min(self.jobs, len(calls)), mp_context=context) as pool:
            return list(pool.map(fn, *args))


def _ray() -> Any:
    try:
        import ray
    except ImportError as exc:
        raise MissingDependencyError(
            f"--executor ray needs the Python package 'ray' ({exc}). "
            f"Install the extra with: {RAY_INSTALL}"
        ) from exc
    return ray


def _check_reachable(address: str) -> None:
    """Fail fast on a ``HOST:PORT`` (or ``ray://HOST:PORT``) nobody listens on: Ray
    itself keeps retrying such an address for minutes. ``auto`` is Ray's to resolve."""
    if address in ("auto", "local"):
        return
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        raise ConfigError(f"Ray address {address!r} is not auto, HOST:PORT or ray://HOST:PORT")
    try:
        socket.create_connection((host.strip("[]"), int(port)), CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        raise ConfigError(
            f"nothing answers at the Ray address {address!r} within {CONNECT_TIMEOUT_S:g} s "
            f"({exc}); start a cluster there with `ray start --head`, or leave "
            "--ray-address out for a local instance"
        ) from exc


def _ray_map(
    fn: Callable[..., Any], calls: list[tuple[Any, ...]], jobs: int, address: str | None
) -> list[Any]:
    ray = _ray()
    started = False
    if not ray.is_initialized():
        options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address is None:
            options["num_cpus"] = jobs
        else:
            _check_reachable(address)
            options["address"] = address
        try:
            ray.init(**options)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            where = f"the Ray cluster at {address!r}" if address else "a local Ray instance"
            raise ConfigError(
                f"could not start or join {where}: {str(exc).rstrip('.')}. Start one with "
                "`ray start --head` and pass its address, or leave --ray-address out for a "
                "local instance"
            ) from exc
        started = True
    try:
        # one CPU per run, as a local worker process; no retries: a run is deterministic,
        # so a run that raised would raise again
        remote = ray.remote(num_cpus=1, max_retries=0)(fn)
        return ray.get([remote.remote(*call) for call in calls])
    finally:
        if started:
            ray.shutdown()


__all__ = ["EXECUTORS", "Executor", "RAY_INSTALL"]
