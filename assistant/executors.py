"""Where a command's independent items run: in this process, in a local process pool, or as Ray tasks.

    with open_executor(ExecutorSettings("ray", address="auto")) as executor:   # or ExecutorSettings() (local)
        for position, result in executor.map(make_scene, jobs, setup=None):
            bar.update(1)                                                     # completion order

`dataset generate`, `cache teacher`, `eval placement`, `eval chains`, `study replay` and
`reproduce weights` hand their items (a scene, an image's teacher fields, a task, a chain, a
trial) to one `Executor`; `--executor local|ray` and `--ray-address ADDR` choose which
(`assistant.cli.executor_options`). Ray is an optional extra (`pip install -e '.[ray]'`),
imported only when asked for.

The contract every caller relies on:
- `fn(state, item)` is a module-level function of one item; it draws its randomness from the
  item (its seed, its index), never from the order or the process it runs in, so the results are
  the same bytes whatever executor and however many workers run them;
- `setup()` (a picklable zero-argument callable, or None) builds what every item of a job shares
  (a loaded network, a parser): once per process and job, not once per item;
- items whose output is a file write it atomically themselves (temporary file, then rename), so
  a retried item replaces, never appends; items whose output the driver writes (a trial log)
  come back as values.

On Ray, each item is one task with `max_retries` (a worker killed mid-task is run again on
another; exceptions the item raises itself are not retried, they stop the job as they would
locally). At most `window` tasks are in flight, so a million-item job holds a bounded driver and
a dead driver loses at most those; the same command resumes from the files written. A missing
Ray or a cluster that does not answer is an `ExecutorUnavailableError` (exit 6, as for a missing
device), raised before anything is written.
"""

from __future__ import annotations

import logging
import os
import socket
import sys
import uuid
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any

from assistant.errors import AssistantError, UsageError

EXECUTORS = ("local", "ray")
DEFAULT_MAX_RETRIES = 3
"""Ray retries of an item whose worker died (the paper-scale caches run for days on preemptible nodes)."""
LOCAL_RAY_OBJECT_STORE = 200 * 1024 ** 2
"""Bytes of object store for a Ray instance started here: items pass paths and small values, not images."""


class ExecutorUnavailableError(AssistantError):
    """Ray is not installed, or no Ray cluster answers at `--ray-address` (exit 6, as for a missing device)."""

    exit_code = 6


class ItemLostError(AssistantError):
    """An item's worker died more often than Ray retries it; the files of the finished items stay."""


@dataclass(frozen=True)
class ExecutorSettings:
    """Which executor runs a job's items.

    `kind` "local": `workers` processes (1: in this process, as the commands have always run);
    "ray": Ray tasks on the cluster at `address` ("auto": the one `ray start` made on this
    machine or $RAY_ADDRESS; "HOST:PORT" a head's GCS port, 6379 by default; "ray://HOST:10001"
    Ray Client), or, with no address, a Ray instance started for this command on this machine
    with `num_cpus` CPUs (default: all of them).
    """

    kind: str = "local"
    address: str | None = None
    workers: int = 1
    max_retries: int = DEFAULT_MAX_RETRIES
    num_cpus: int | None = None

    def __post_init__(self) -> None:
        if self.kind not in EXECUTORS:
            raise UsageError(f"--executor {self.kind!r}: choose one of {', '.join(EXECUTORS)}")
        if self.address is not None and self.kind != "ray":
            raise UsageError("--ray-address is for --executor ray; add --executor ray or leave the address out")
        if self.workers < 1:
            raise UsageError(f"--workers {self.workers}: give at least 1")
        if self.max_retries < 0:
            raise UsageError(f"max_retries {self.max_retries}: give 0 or more")


class Executor:
    """Runs `fn(state, item)` for every item and yields `(position, result)` as items finish."""

    name = "local"

    def map(self, fn: Callable[[Any, Any], Any], items: Iterable[Any], setup: Callable[[], Any] | None = None,
            cpus: int = 1) -> Iterator[tuple[int, Any]]:
        """`(position, fn(state, item))` for every item, in completion order; `cpus`: the cores one item uses
        (its torch threads), which Ray reserves for it."""
        raise NotImplementedError

    def describe(self) -> str:
        return self.name

    def close(self) -> None:
        pass

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class LocalExecutor(Executor):
    """Items in this process (`workers` 1) or in a pool of `workers` processes on this machine."""

    def __init__(self, workers: int = 1) -> None:
        self.workers = max(1, workers)
        self.name = "local" if self.workers == 1 else f"local pool of {self.workers} processes"

    def map(self, fn, items, setup=None, cpus=1):
        items = list(items)
        if self.workers == 1 or len(items) <= 1:
            state = setup() if setup is not None else None
            for position, item in enumerate(items):
                yield position, fn(state, item)
            return
        with ProcessPoolExecutor(max_workers=min(self.workers, len(items)), initializer=_set_pool_state,
                                 initargs=(setup,)) as pool:
            futures = {pool.submit(_call_with_pool_state, fn, item): position for position, item in enumerate(items)}
            pending = set(futures)
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in sorted(done, key=futures.__getitem__):
                    yield futures[future], future.result()


_POOL_STATE: Any = None
"""In a local pool's worker process: what the job's `setup()` built."""


def _set_pool_state(setup: Callable[[], Any] | None) -> None:
    global _POOL_STATE
    _POOL_STATE = setup() if setup is not None else None


def _call_with_pool_state(fn: Callable[[Any, Any], Any], item: Any) -> Any:
    return fn(_POOL_STATE, item)


_RAY_STATE: dict[str, Any] = {}
"""In a Ray worker process: the state of the job (by token) whose items it last ran; one job at a time."""


def _ray_item(token: str, setup: Callable[[], Any] | None, fn: Callable[[Any, Any], Any], item: Any) -> Any:
    """One Ray task: build the job's state once per worker process, then run the item."""
    if token not in _RAY_STATE:
        _RAY_STATE.clear()
        _RAY_STATE[token] = setup() if setup is not None else None
    return fn(_RAY_STATE[token], item)


class RayExecutor(Executor):
    """Each item a Ray task (`max_retries` on a dead worker), at most `window` in flight."""

    name = "ray"

    def __init__(self, settings: ExecutorSettings, window: int | None = None) -> None:
        self.ray = import_ray()
        self.settings = settings
        self._started = False
        if not self.ray.is_initialized():
            check_ray_address(settings.address)
            _quiet_ray_logging()
            options: dict[str, Any] = dict(include_dashboard=False, log_to_driver=False,
                                           logging_level=logging.ERROR)
            if settings.address is None:  # a Ray instance of this command's own, on this machine
                options.update(num_cpus=settings.num_cpus, object_store_memory=LOCAL_RAY_OBJECT_STORE)
            try:
                self.ray.init(address=settings.address, **options)
            except (ConnectionError, RuntimeError, ValueError, TimeoutError) as error:
                raise ExecutorUnavailableError(_unreachable(settings.address, error)) from None
            self._started = True
        cpus = int(self.ray.cluster_resources().get("CPU", 1))
        self.cpus = cpus
        self.window = window or max(4, 2 * cpus)
        self._remote = self.ray.remote(_ray_item)

    def describe(self) -> str:
        where = self.settings.address or "a local Ray instance"
        return f"ray ({self.cpus} CPUs, {where})"

    def map(self, fn, items, setup=None, cpus=1):
        ray = self.ray
        remote = self._remote.options(num_cpus=min(max(1, cpus), self.cpus), max_retries=self.settings.max_retries,
                                      retry_exceptions=False)
        token = uuid.uuid4().hex
        setup_ref, fn_ref = ray.put(setup), ray.put(fn)
        queue = iter(enumerate(items))
        pending: dict[Any, int] = {}

        def submit() -> None:
            for position, item in queue:
                pending[remote.remote(token, setup_ref, fn_ref, item)] = position
                if len(pending) >= self.window:
                    return

        submit()
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                position = pending.pop(ref)
                yield position, self._result(ref, position)
            submit()

    def _result(self, ref, position: int) -> Any:
        exceptions = self.ray.exceptions
        try:
            return self.ray.get(ref)
        except exceptions.RayTaskError as error:  # the item raised: as a local run would
            cause = error.cause if isinstance(getattr(error, "cause", None), BaseException) else None
            if cause is not None:
                raise cause from None
            raise
        except (exceptions.WorkerCrashedError, exceptions.NodeDiedError, exceptions.ObjectLostError) as error:
            raise ItemLostError(f"item {position} was lost {self.settings.max_retries + 1} times on Ray "
                                f"({type(error).__name__}); the finished items are kept: rerun the same command to "
                                "resume") from None

    def close(self) -> None:
        if self._started:
            self.ray.shutdown()
            self._started = False


def open_executor(settings: ExecutorSettings = ExecutorSettings()) -> Executor:
    """The executor `settings` ask for, ready to run (Ray connected or started); close it after the job."""
    if settings.kind == "ray":
        return RayExecutor(settings)
    return LocalExecutor(settings.workers)


def import_ray():
    """The `ray` module, or an ExecutorUnavailableError that says how to install it."""
    try:
        import ray
    except ImportError as error:
        raise ExecutorUnavailableError(f"--executor ray needs Ray, which is not installed here ({error}); install "
                                       "the extra with `pip install -e '.[ray]'` (or `pip install ray==2.61.0`), "
                                       "or run with --executor local") from None
    return ray


def check_ray_address(address: str | None, timeout: float = 5.0) -> None:
    """An ExecutorUnavailableError in seconds when nothing listens at a HOST:PORT or ray://HOST:PORT address.

    Ray itself would retry a dead address for a minute before failing; "auto" and None are left to Ray.
    """
    if address in (None, "auto", "local"):
        return
    target = address.split("://", 1)[1] if "://" in address else address
    host, _, port = target.rpartition(":")
    if not host or not port.isdigit():
        raise ExecutorUnavailableError(f"--ray-address {address!r}: give HOST:PORT (a head's GCS port, e.g. "
                                       "10.0.0.5:6379), ray://HOST:10001 (Ray Client) or auto")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as error:
        raise ExecutorUnavailableError(_unreachable(address, error)) from None


def _unreachable(address: str | None, error: BaseException) -> str:
    where = f"--ray-address {address}" if address else "a local Ray instance"
    return (f"{where}: no Ray cluster answers ({type(error).__name__}: {error}); start one with `ray start --head` "
            "(and `ray start --address HEAD:6379` on each worker), check the address and port, or run with "
            "--executor local")


def _quiet_ray_logging() -> None:
    """Ray's driver-side messages at warning and above only, and out of the way of the progress bar."""
    os.environ.setdefault("RAY_DEDUP_LOGS", "1")
    logger = logging.getLogger("ray")
    logger.setLevel(logging.WARNING)
    if not any(isinstance(h, _TqdmHandler) for h in logger.handlers):
        logger.addHandler(_TqdmHandler())
        logger.propagate = False


class _TqdmHandler(logging.Handler):
    """Log records written above the progress bar (tqdm.write), not through it."""

    def emit(self, record: logging.LogRecord) -> None:
        from tqdm import tqdm

        try:
            tqdm.write(f"ray: {record.getMessage()}", file=sys.stderr)
        except Exception:  # a log line must never stop the job
            pass


def in_order(results: Iterable[tuple[int, Any]], start: int = 0) -> Iterator[tuple[int, Any]]:
    """`(position, result)` pairs in position order, from pairs in completion order (held until their turn)."""
    held: dict[int, Any] = {}
    following = start
    for position, result in results:
        held[position] = result
        while following in held:
            yield following, held.pop(following)
            following += 1
    for position in sorted(held):  # positions with gaps (never in a full map): as they are
        yield position, held[position]
