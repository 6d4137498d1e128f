"""Seeded units of work over worker processes (the protocol runner, the dataset).

Each unit of work is a pure function of its item, so results do not depend on how many
workers compute them, nor on the executor: they are yielded in item order for the driver
to write. Two executors run them: ``local`` (spawned processes on this machine) and
``ray`` (actors on a Ray cluster, or on a Ray instance started here).
"""

from __future__ import annotations

import io
import multiprocessing
import os
import signal
import socket
import tempfile
import threading
import zipfile
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from graspbench.determinism import pinned_environment
from graspbench.errors import GraspbenchError

EXECUTORS = ("local", "ray")
RAY_INSTALL = "pip install 'graspbench[ray]'"
"""How to get the optional Ray dependency."""
RAY_TASK_RETRIES = 3
"""A task whose Ray actor died (a lost node or process) is retried this many times."""
RAY_ACTOR_RESTARTS = 3
"""A Ray actor that died is restarted (its state rebuilt) this many times."""
RAY_CONNECT_TIMEOUT_S = 5.0
"""How long a cluster address may take to accept a connection before the run is refused."""
RAY_IN_FLIGHT = 2
"""Tasks queued per Ray actor, so that an actor never waits for the driver."""


SHIPPED_OBJECTS = "objects"
"""Where shipped object sets are put in a Ray job's working directory."""
SHIPPED_MODELS = "models"
"""Where the default checkpoints are put in a Ray job's working directory."""
SHIPPED_FILES = "files"
"""Where other files named by options (a user's checkpoint) are put."""


class ExecutorError(GraspbenchError, RuntimeError):
    """An executor that cannot run (Ray missing, a cluster that cannot be reached)."""


@dataclass(frozen=True)
class Executor:
    """Where units of work run.

    Attributes:
        kind: ``local`` (spawned processes here; 1 worker runs in this process) or ``ray``.
        workers: Worker processes (local) or Ray actors, one CPU each.
        ray_address: Ray only: ``auto`` or ``HOST:PORT`` of an existing cluster; None
            starts a local Ray instance with ``workers`` CPUs (and stops it afterwards).
    """

    kind: str = "local"
    workers: int = 1
    ray_address: str | None = None

    def require(self) -> None:
        """Fail now, before any file is written, if this executor cannot run here.

        Raises:
            ExecutorError: ``ray`` without Ray installed, no cluster found for ``auto``,
                or a ``HOST:PORT`` address that does not accept a connection within
                RAY_CONNECT_TIMEOUT_S (Ray itself would keep retrying).
        """
        if self.kind != "ray":
            return
        ray = _import_ray()
        address = self.ray_address
        if address is None or ray.is_initialized():
            return
        if address != "auto":
            host, _, port = address.removeprefix("ray://").rpartition(":")
            if not host or not port.isdigit():
                raise ExecutorError(f"--ray-address '{address}' is not 'auto' or HOST:PORT")
            try:
                socket.create_connection((host, int(port)), timeout=RAY_CONNECT_TIMEOUT_S).close()
            except OSError as exc:
                raise ExecutorError(f"cannot reach the Ray cluster at {address}: {exc}") from None
        # Join the cluster now; the run then uses this connection.
        try:
            ray.init(address=address, logging_level="ERROR")
        except ConnectionError as exc:
            raise ExecutorError(f"cannot reach the Ray cluster: {exc}") from None

    def __post_init__(self) -> None:
        if self.kind not in EXECUTORS:
            raise ExecutorError(f"unknown executor '{self.kind}': valid are {', '.join(EXECUTORS)}")
        if self.workers < 1:
            raise ExecutorError("workers must be at least 1")
        if self.ray_address is not None and self.kind != "ray":
            raise ExecutorError("--ray-address needs --executor ray")


@dataclass(frozen=True)
class Shipment:
    """What workers need besides the installed package, and how they find it.

    Attributes:
        objects: The object set argument to hand to the workers.
        options: Options (e.g. a planner's) with file paths rewritten for the workers.
        files: Ray only: name -> local file or folder to upload.
        env_vars: Ray only: environment of the workers.
    """

    objects: str
    options: dict
    files: dict
    env_vars: dict


def shipment(executor: Executor, objects: str, options: Mapping[str, Any] | None) -> Shipment:
    """Prepare an object set and file-valued options for the executor's workers.

    A local executor's workers read this machine's files, so nothing changes. For Ray, the
    object set (a shipped set, or a folder), the default checkpoints and every option that
    names an existing file (a ``--model`` checkpoint) are uploaded with the job through
    Ray's object store (one zip archive), and the workers are pointed at their copies, so a
    cluster node needs graspbench installed but no shared filesystem.

    Args:
        executor: Where the work runs.
        objects: Object set name or folder.
        options: Keyword options of a worker-side object (the planner), may be None.
    """
    options = dict(options or {})
    if executor.kind == "local":
        return Shipment(objects=objects, options=options, files={}, env_vars={})
    from graspbench.planners.learned import MODELS_ENV, models_root
    from graspbench.sim.objectsets import OBJECTS_ENV, SHIPPED_SETS, objects_root

    files: dict[str, Path] = {}
    env_vars = {OBJECTS_ENV: SHIPPED_OBJECTS, MODELS_ENV: SHIPPED_MODELS}
    if objects in SHIPPED_SETS:
        files[f"{SHIPPED_OBJECTS}/{objects}"] = objects_root() / objects
    elif Path(objects).is_dir():
        name = f"{SHIPPED_FILES}/objects/{Path(objects).resolve().name}"
        files[name] = Path(objects)
        objects = name
    if models_root().is_dir():
        files[SHIPPED_MODELS] = models_root()
    for key, value in options.items():
        if isinstance(value, str | Path) and Path(value).is_file():
            name = f"{SHIPPED_FILES}/{key}/{Path(value).name}"
            files[name] = Path(value)
            options[key] = name
    return Shipment(objects=objects, options=options, files=files, env_vars=env_vars)


def map_shipped(
    worker_class: type[Worker],
    fields: Mapping[str, Any],
    items: Iterable[Any],
    executor: Executor,
    *args: Any,
) -> Iterator[Any]:
    """:func:`map_workers` for a job whose first argument is a dict with an ``objects`` set.

    The object set is shipped to the executor's workers (:func:`shipment`) and the job's
    ``fields`` point at their copy; ``args`` follow ``fields`` in the worker's constructor.
    """
    ship = shipment(executor, str(fields["objects"]), None)
    return map_workers(
        worker_class,
        ({**fields, "objects": ship.objects}, *args),
        items,
        executor,
        files=ship.files,
        env_vars=ship.env_vars,
    )


def unit_seed(seed: int, index: int) -> int:
    """The seed of work unit ``index``: independent streams from one base seed."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


class Worker:
    """The state of a parallel job in one worker process: built once, called per item.

    A subclass builds what its items need (a simulator, a planner) in ``__init__`` from
    picklable arguments, does one unit of work in ``__call__`` and releases what it holds in
    :meth:`close`. :func:`map_workers` runs one per worker process (or one in this process
    for a single local worker, or one per Ray actor).
    """

    def __call__(self, item: Any) -> Any:
        """Do the work of one item and return its result."""
        raise NotImplementedError

    def close(self) -> None:
        """Release what the worker holds (nothing by default)."""


_PROCESS_WORKERS: list[Worker] = []
"""The :class:`Worker` of each job running in this process, innermost last (a job run in
this process may run another one inside, as an experiment runs a protocol)."""


def _start_worker(worker_class: type[Worker], args: tuple) -> None:
    _PROCESS_WORKERS.append(worker_class(*args))


def _run_item(item: Any) -> Any:
    return _PROCESS_WORKERS[-1](item)


def _stop_worker() -> None:
    if _PROCESS_WORKERS:
        _PROCESS_WORKERS.pop().close()


def map_workers(
    worker_class: type[Worker],
    args: tuple,
    items: Iterable[Any],
    workers: int | Executor,
    files: Mapping[str, Path] | None = None,
    env_vars: Mapping[str, str] | None = None,
) -> Iterator[Any]:
    """Yield ``worker(item)`` for every item, in order, one ``worker_class(*args)`` a process.

    Args:
        worker_class: The job's :class:`Worker`.
        args: Its constructor's arguments (picklable; for Ray, paths in them must be those
            of a :func:`shipment`).
        items: Work items, in the order their results are wanted.
        workers: An :class:`Executor`, or a number of local worker processes.
        files: Ray only: name -> local file or folder to upload for the workers.
        env_vars: Ray only: environment variables of the workers.
    """
    return ordered_map(
        _start_worker,
        (worker_class, args),
        _run_item,
        items,
        workers,
        finalizer=_stop_worker,
        files=files,
        env_vars=env_vars,
    )


def _pool_init(initializer: Callable[..., None], initargs: tuple) -> None:
    # Ctrl-C is the driver's to handle: it stops the pool with what was written intact.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    initializer(*initargs)


class _HeldSignals:
    """Holds Ctrl-C and SIGTERM while worker processes start; :meth:`release` raises then.

    Interrupted while it writes a spawned worker's start-up data, the driver would leave
    that worker to die on a truncated pickle, printing a traceback, and the workers already
    started orphaned, since ``Pool`` cleans up only after an ``Exception``. Outside the main
    thread, where signals cannot be caught, nothing is held.
    """

    HELD = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.received: list[int] = []
        self.previous: dict[int, Any] = {}

    def __enter__(self) -> _HeldSignals:
        if threading.current_thread() is threading.main_thread():
            self.previous = {s: signal.signal(s, self._hold) for s in self.HELD}
        return self

    def _hold(self, signum: int, frame: Any) -> None:
        self.received.append(signum)

    def __exit__(self, *exc: object) -> None:
        for signum, handler in self.previous.items():
            signal.signal(signum, handler)

    def release(self) -> None:
        """Raise KeyboardInterrupt if a signal arrived while held."""
        if self.received:
            raise KeyboardInterrupt


def ordered_map(
    initializer: Callable[..., None],
    initargs: tuple,
    function: Callable[[Any], Any],
    items: Iterable[Any],
    workers: int | Executor,
    finalizer: Callable[[], None] | None = None,
    files: Mapping[str, Path] | None = None,
    env_vars: Mapping[str, str] | None = None,
) -> Iterator[Any]:
    """Yield ``function(item)`` for every item, in order, from the executor's workers.

    Args:
        initializer: Builds the per-process state (a simulator, a planner) once per worker.
        initargs: Its arguments (picklable); for Ray, paths in them must be those of a
            :func:`shipment`, whose files and environment are passed below.
        function: The unit of work; it reads the state ``initializer`` built.
        items: Work items, in the order their results are wanted.
        workers: An :class:`Executor`, or a number of local worker processes; one local
            worker runs everything in this process.
        finalizer: With one local worker, called at the end to release the state.
        files: Ray only: name -> local file or folder to upload for the workers.
        env_vars: Ray only: environment variables of the workers.

    Raises:
        ExecutorError: Ray is not installed or its cluster cannot be reached.
    """
    executor = workers if isinstance(workers, Executor) else Executor(workers=workers)
    if executor.kind == "ray":
        yield from _ray_ordered_map(
            initializer, initargs, function, items, executor, files or {}, env_vars or {}
        )
        return
    workers = executor.workers
    if workers == 1:
        initializer(*initargs)
        try:
            for item in items:
                yield function(item)
        finally:
            if finalizer is not None:
                finalizer()
        return
    context = multiprocessing.get_context("spawn")
    with _HeldSignals() as held:
        pool = context.Pool(workers, _pool_init, (initializer, initargs))
    with pool:
        try:
            held.release()
            yield from pool.imap(function, items)
        except BaseException:
            pool.terminate()
            raise


# --- Ray ----------------------------------------------------------------------------------


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ExecutorError(
            f"--executor ray needs Ray, which is not installed: {RAY_INSTALL}"
        ) from None
    return ray


class _RayWorker:
    """A Ray actor holding one worker's state, built by the initializer before its first task.

    The setup (initializer, its arguments, the shipped files as one zip archive and the
    environment) arrives through the object store with each task and is used once: a
    restarted actor (after a lost process or node) builds its state again from it. The
    archive is unpacked into a private folder that becomes the actor's working directory,
    so the relative paths of a :class:`Shipment` resolve.
    """

    def __init__(self) -> None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        self.ready = False

    def run(self, setup: list, function: Callable[[Any], Any], item: Any) -> Any:
        if not self.ready:
            import ray

            initializer, initargs, archive, env_vars = ray.get(setup[0])
            if archive is not None:
                folder = Path(tempfile.mkdtemp(prefix="graspbench-worker-"))
                extract_archive(archive, folder)
                os.chdir(folder)
            os.environ.update(env_vars)
            initializer(*initargs)
            self.ready = True
        return function(item)


def _archive(files: Mapping[str, Path]) -> bytes | None:
    """One zip archive (bytes) holding each file or folder under its name (None: nothing)."""
    if not files:
        return None
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as bundle:
        for name, path in files.items():
            path = Path(path)
            members = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
            for member in members:
                inner = Path(name) / member.relative_to(path) if path.is_dir() else Path(name)
                bundle.write(member, inner.as_posix())
    return buffer.getvalue()


def _ray_result(ray, ref) -> Any:
    """A task's result; a task that raised raises its own exception here."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as exc:
        cause = exc.cause if isinstance(exc.cause, BaseException) else None
        if cause is not None:
            raise cause from None
        raise


def _ray_as_completed(ray, actors: list, setup: list, function, items) -> Iterator[tuple]:
    """``(index, result)`` as tasks finish; the actor that finished takes the next item."""
    pending = enumerate(items)
    running: dict = {}  # ObjectRef -> (index, actor)

    def submit(actor) -> None:
        for index, item in pending:
            running[actor.run.remote(setup, function, item)] = (index, actor)
            return

    for actor in actors:
        submit(actor)
    while running:
        (ref,), _ = ray.wait(list(running), num_returns=1)
        index, actor = running.pop(ref)
        result = _ray_result(ray, ref)
        submit(actor)
        yield index, result


def folder_archive(folder: Path) -> bytes:
    """Every file under ``folder`` as one zip archive (bytes), by its relative path."""
    return _archive({".": Path(folder)}) or b""


def extract_archive(archive: bytes, folder: Path) -> None:
    """Unpack an archive of :func:`folder_archive` (or a job's shipment) into ``folder``."""
    Path(folder).mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(io.BytesIO(archive)) as bundle:
        bundle.extractall(folder)


def completed_map(
    initializer: Callable[..., None],
    initargs: tuple,
    function: Callable[[Any], Any],
    items: Iterable[Any],
    workers: int | Executor,
    files: Mapping[str, Path] | None = None,
    env_vars: Mapping[str, str] | None = None,
) -> Iterator[tuple[int, Any]]:
    """Yield ``(index, function(item))`` for every item as it finishes, for long items.

    On Ray each actor holds one item at a time and gets the next one as soon as it is
    free, so one long item delays no other; the caller writes each result as it comes. A
    local executor yields in item order (see :func:`ordered_map` for the arguments).
    """
    executor = workers if isinstance(workers, Executor) else Executor(workers=workers)
    if executor.kind == "ray":
        yield from _ray_ordered_map(
            initializer,
            initargs,
            function,
            items,
            executor,
            files or {},
            env_vars or {},
            in_order=False,
        )
        return
    yield from enumerate(
        ordered_map(initializer, initargs, function, items, executor, None, files, env_vars)
    )


def _ray_ordered_map(
    initializer: Callable[..., None],
    initargs: tuple,
    function: Callable[[Any], Any],
    items: Iterable[Any],
    executor: Executor,
    files: Mapping[str, Path],
    env_vars: Mapping[str, str],
    in_order: bool = True,
) -> Iterator[Any]:
    """Ray's map: results in item order, or ``(index, result)`` pairs as they finish.

    With ``in_order`` False each actor holds one item at a time and a free actor takes the
    next item.
    """
    ray = _import_ray()
    started_here = False
    actors: list = []
    try:
        if not ray.is_initialized():
            try:
                if executor.ray_address is None:
                    ray.init(
                        num_cpus=executor.workers, include_dashboard=False, logging_level="ERROR"
                    )
                else:
                    ray.init(address=executor.ray_address, logging_level="ERROR")
            except ConnectionError as exc:
                raise ExecutorError(f"cannot reach the Ray cluster: {exc}") from None
            started_here = True
        # Wrapped in a list so that Ray hands the reference itself to the actor, which
        # fetches the setup once.
        setup = [ray.put((initializer, initargs, _archive(files), dict(env_vars)))]
        # The dispatch pins are read when a library loads, so they must be in the worker's
        # environment from its start (a runtime_env), not set once it runs.
        pins = pinned_environment()
        actor_class = ray.remote(
            num_cpus=1,
            max_restarts=RAY_ACTOR_RESTARTS,
            max_task_retries=RAY_TASK_RETRIES,
            **({"runtime_env": {"env_vars": pins}} if pins else {}),
        )(_RayWorker)
        actors = [actor_class.remote() for _ in range(executor.workers)]
        if not in_order:
            yield from _ray_as_completed(ray, actors, setup, function, items)
            return
        pending = iter(items)
        queue: list = []  # (ObjectRef) in item order
        next_actor = 0

        def submit(count: int) -> None:
            nonlocal next_actor
            for _ in range(count):
                try:
                    item = next(pending)
                except StopIteration:
                    return
                actor = actors[next_actor % len(actors)]
                next_actor += 1
                queue.append(actor.run.remote(setup, function, item))

        submit(len(actors) * RAY_IN_FLIGHT)
        while queue:
            result = _ray_result(ray, queue.pop(0))
            submit(1)
            yield result
    finally:
        if started_here:
            ray.shutdown()  # stops the actors with the instance, without retry messages
        else:
            for actor in actors:
                ray.kill(actor, no_restart=True)
