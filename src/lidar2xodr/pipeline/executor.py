"""The executors: segments as independent units of work, one code path for all of them.

In-process (``jobs=1``), a local process pool (``jobs=N``) or Dask distributed (an existing
scheduler or a local cluster). A unit of work is a top-level function
``task(workspace location, segment id) -> SegmentOutcome``: picklable, and workers on other
machines open the workspace through its URL. Only the parent process writes the manifest
(:func:`run_segments`), once per outcome as it arrives, so a run killed at any time resumes
where it stopped. Outcomes arrive in completion order, which depends on the machine: nothing
that decides the map may depend on it (STYLE.md 13); :func:`run_segments` returns them keyed
by segment id. A pool also takes single segments while the caller still works
(:meth:`Executor.start`): the segmentation hands each segment over as it is written, so the
first pass runs beside the LiDAR stream (issue 18 item 1).
"""

from __future__ import annotations

import importlib
import logging
import os
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass, field, replace
from multiprocessing import get_all_start_methods, get_context
from multiprocessing.context import BaseContext
from typing import Any, Protocol

from lidar2xodr.errors import InputError, SegmentError, WorkspaceError
from lidar2xodr.model import SegmentStatus
from lidar2xodr.segmentation.workspace import SegmentRecord, Workspace

log = logging.getLogger(__name__)

#: ``progress(stage, done, total)``: called as work advances (the CLI draws a bar).
Progress = Callable[[str, float, float], None]

#: imported last by the fork server: freezes the server's imports out of the garbage collector
FREEZE_MODULE = "lidar2xodr.pipeline.freeze"
#: Statuses a resumed run does not redo (``force`` redoes them).
FINISHED = frozenset({SegmentStatus.DONE, SegmentStatus.FLAGGED, SegmentStatus.MANUAL})
#: the manifest is written at most this often while outcomes arrive (s): once per outcome,
#: its rewrite (10 ms for 469 segments) took a core's share from two workers on two cores
MANIFEST_EVERY_S = 0.5
#: segments per Dask task, and the least number of tasks per worker: one task per segment
#: cost the scheduler, which shares the build machine's cores, 2-5 ms each
DASK_CHUNK = 8
DASK_CHUNKS_PER_WORKER = 16


@dataclass(frozen=True, slots=True)
class SegmentOutcome:
    """What one unit of work reports back to the parent (goes into the manifest)."""

    status: SegmentStatus
    reason: str = ""
    time_s: float = 0.0
    quality: Mapping[str, float | int | str] = field(default_factory=dict)
    flags: tuple[str, ...] = ()
    #: peak resident memory of the process that ran it, when it ended (KB, ``ru_maxrss``):
    #: the workers of a fork server or of Dask are not this process's children
    peak_memory_kb: int = 0


#: A unit of work: (workspace folder or fsspec URL, segment id) -> outcome; top-level and
#: picklable (workers on other machines open the workspace through the URL).
SegmentTask = Callable[[str, str], SegmentOutcome]


class Executor(Protocol):
    """Runs a task on segments; yields each outcome as it arrives."""

    def run(
        self, task: SegmentTask, workspace: str, segment_ids: Sequence[str]
    ) -> Iterator[tuple[str, SegmentOutcome | Exception]]:
        """(segment id, outcome or the exception it raised), in completion order; a segment
        :meth:`start` began with the same task and workspace is not run again."""
        ...

    def start(self, task: SegmentTask, workspace: str, segment_id: str) -> None:
        """Begin ``task`` on one segment now, beside the caller, if this executor can (a
        pool inside its session); its outcome comes out of the next :meth:`run` of the same
        task that includes the segment. Started and not run, it is cancelled when the
        session ends. The others do nothing here: the segment waits for :meth:`run`."""
        ...

    def session(self, warm: Sequence[str] = ()) -> AbstractContextManager[None]:
        """Keep the workers for every run inside (started at once, ``warm`` imported)."""
        ...


class _Inline:
    """jobs=1: in this process, one segment after the other."""

    @contextmanager
    def session(self, warm: Sequence[str] = ()) -> Iterator[None]:
        """Nothing to start: the modules are imported on first use."""
        del warm
        yield

    def run(
        self, task: SegmentTask, workspace: str, segment_ids: Sequence[str]
    ) -> Iterator[tuple[str, SegmentOutcome | Exception]]:
        for segment_id in segment_ids:
            try:
                yield segment_id, task(workspace, segment_id)
            except Exception as err:  # recorded as the segment's failure
                yield segment_id, err

    def start(self, task: SegmentTask, workspace: str, segment_id: str) -> None:
        """In this process the caller would wait for it: the segment waits for run."""
        del task, workspace, segment_id


#: a started unit of work: (task, workspace, segment id)
_Started = tuple[SegmentTask, str, str]


class _Pool:
    """jobs=N: a local process pool (workers from a fork server: safe next to threads)."""

    def __init__(self, jobs: int) -> None:
        self._jobs = jobs
        self._pool: ProcessPoolExecutor | None = None
        self._started: dict[_Started, Future[SegmentOutcome]] = {}

    @contextmanager
    def session(self, warm: Sequence[str] = ()) -> Iterator[None]:
        """One pool for every run inside: its workers start now and import ``warm``
        while this process goes on (segmenting), and the second pass reuses them."""
        with ProcessPoolExecutor(self._jobs, mp_context=_workers_context(warm)) as pool:
            # the first submit waits for the workers to be started (the fork server's
            # imports): a thread waits for it, not this process's segmentation
            starting = threading.Thread(
                target=_warm_workers, args=(pool, self._jobs, tuple(warm)), daemon=True
            )
            starting.start()
            self._pool = pool
            try:
                yield
            finally:
                starting.join()
                self._pool = None
                for future in self._started.values():  # a run that stopped early
                    future.cancel()
                self._started.clear()

    def start(self, task: SegmentTask, workspace: str, segment_id: str) -> None:
        """Submit now: the workers extract while the caller segments the rest of the
        drive. A unit's outcome depends on its own inputs alone, so it is the same
        whenever it runs (STYLE.md 13)."""
        key = (task, workspace, segment_id)
        if self._pool is None or key in self._started:
            return
        try:
            self._started[key] = self._pool.submit(task, workspace, segment_id)
        except (BrokenProcessPool, RuntimeError):  # run submits it again and reports why
            return

    def run(
        self, task: SegmentTask, workspace: str, segment_ids: Sequence[str]
    ) -> Iterator[tuple[str, SegmentOutcome | Exception]]:
        if self._pool is not None:
            keys = [(task, workspace, s) for s in segment_ids]
            started = {k[2]: self._started.pop(k) for k in keys if k in self._started}
            yield from _on_pool(self._pool, task, workspace, segment_ids, started)
            return
        with ProcessPoolExecutor(self._jobs, mp_context=_workers_context(())) as pool:
            yield from _on_pool(pool, task, workspace, segment_ids)


def _workers_context(warm: Sequence[str]) -> BaseContext:
    """How a pool starts its workers: forked from a fresh server process that imported
    ``warm`` once ("forkserver": no fork of this process and its threads; the import of
    the extraction, about 1 s of CPU with scipy, is not paid again by every worker);
    spawned where the platform has no fork."""
    if "forkserver" not in get_all_start_methods():
        return get_context("spawn")
    context = get_context("forkserver")
    # never empty: only then does the server get this process's sys.path; no effect once
    # the server runs (it serves every pool of this process)
    context.set_forkserver_preload([__name__, *warm, FREEZE_MODULE])
    return context


def _on_pool(
    pool: ProcessPoolExecutor,
    task: SegmentTask,
    workspace: str,
    segment_ids: Sequence[str],
    started: Mapping[str, Future[SegmentOutcome]] | None = None,
) -> Iterator[tuple[str, SegmentOutcome | Exception]]:
    """The outcomes of ``task`` on the segments; those in ``started`` are already under way."""
    started = started or {}
    futures: dict[Future[SegmentOutcome], str] = {
        started.get(s) or pool.submit(task, workspace, s): s for s in segment_ids
    }
    try:
        for future in as_completed(futures):
            yield futures[future], _outcome_of(future)
    finally:
        for future in futures:
            future.cancel()


def _warm_workers(pool: ProcessPoolExecutor, jobs: int, modules: tuple[str, ...]) -> None:
    """One :func:`warm_up` per worker (a pool that cannot start its workers is left to the
    runs, which record why for every segment)."""
    try:
        for _ in range(jobs):
            pool.submit(warm_up, modules)
    except (BrokenProcessPool, RuntimeError):
        return


def warm_up(modules: Sequence[str]) -> None:
    """Import ``modules`` in a worker (a pool's first task: the imports are done before
    the first segment arrives)."""
    for name in modules:
        importlib.import_module(name)


class _Dask:
    """A Dask distributed client: an existing scheduler or a local cluster started here."""

    def __init__(self, scheduler: str | None, workers: int | None) -> None:
        self._scheduler = scheduler
        self._workers = workers
        self._client: Any = None

    @contextmanager
    def session(self, warm: Sequence[str] = ()) -> Iterator[None]:
        """One client (and local cluster) for every run inside; ``warm`` imported on every
        worker while this process goes on."""
        from distributed import Client, LocalCluster

        with _dask_client(Client, LocalCluster, self._scheduler, self._workers) as client:
            # one task per worker, held until the session ends (a released future is cancelled)
            warming = [
                client.submit(warm_up, tuple(warm), workers=[address], pure=False)
                for address in client.scheduler_info().get("workers", {})
            ]
            self._client = client
            try:
                yield
            finally:
                self._client = None
                del warming

    def run(
        self, task: SegmentTask, workspace: str, segment_ids: Sequence[str]
    ) -> Iterator[tuple[str, SegmentOutcome | Exception]]:
        if self._client is not None:
            yield from self._run_on(self._client, task, workspace, segment_ids)
            return
        from distributed import Client, LocalCluster

        with _dask_client(Client, LocalCluster, self._scheduler, self._workers) as client:
            yield from self._run_on(client, task, workspace, segment_ids)

    def start(self, task: SegmentTask, workspace: str, segment_id: str) -> None:
        """Dask runs segments in chunks (:func:`_chunks`: a task per segment costs the
        scheduler 2-5 ms): the segment waits for run."""
        del task, workspace, segment_id

    @staticmethod
    def _run_on(
        client: Any, task: SegmentTask, workspace: str, segment_ids: Sequence[str]
    ) -> Iterator[tuple[str, SegmentOutcome | Exception]]:
        from distributed import as_completed as dask_completed

        run = uuid.uuid4().hex[:12]
        workers = max(len(client.scheduler_info().get("workers", {})), 1)
        futures = {
            client.submit(
                run_chunk, task, workspace, chunk, pure=False, key=f"segments-{chunk[0]}-{run}"
            ): chunk
            for chunk in _chunks(segment_ids, workers)
        }
        for future in dask_completed(list(futures)):  # type: ignore[no-untyped-call]
            try:
                done: list[tuple[str, SegmentOutcome | Exception]] = future.result()
            except Exception as err:  # a lost worker: every segment of the chunk failed
                done = [(s, err) for s in futures[future]]
            yield from done


def _chunks(segment_ids: Sequence[str], workers: int) -> list[tuple[str, ...]]:
    """The segments in runs of up to :data:`DASK_CHUNK` consecutive ones, at least
    :data:`DASK_CHUNKS_PER_WORKER` runs per worker (so the load still balances)."""
    size = max(1, min(DASK_CHUNK, len(segment_ids) // (DASK_CHUNKS_PER_WORKER * workers)))
    return [tuple(segment_ids[i : i + size]) for i in range(0, len(segment_ids), size)]


def run_chunk(
    task: SegmentTask, workspace: str, segment_ids: Sequence[str]
) -> list[tuple[str, SegmentOutcome | Exception]]:
    """One Dask task: ``task`` on each segment in turn, a raise recorded as its outcome."""
    return list(_Inline().run(task, workspace, segment_ids))


@contextmanager
def _dask_client(
    client_cls: Any, cluster_cls: Any, scheduler: str | None, workers: int | None
) -> Iterator[Any]:
    if scheduler is not None:
        with client_cls(scheduler) as client:
            yield client
        return
    import dask

    # Dask's nanny sets MALLOC_TRIM_THRESHOLD_=65536 in its workers: glibc then gives freed
    # memory back to the system after every large temporary array, and the extraction's
    # numpy code ran 65 % slower in a worker than in this process (benchmarks/results/dask.md)
    trim = "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_"
    with (
        dask.config.set({trim: None}),
        cluster_cls(
            n_workers=workers or 1,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=":0",  # any free port: two runs side by side never collide
        ) as cluster,
        client_cls(cluster) as client,
    ):
        yield client


def _outcome_of(future: Future[SegmentOutcome]) -> SegmentOutcome | Exception:
    try:
        return future.result()
    except Exception as err:  # recorded as the segment's failure
        return err


@contextmanager
def executor_session(
    *,
    jobs: int | None = None,
    scheduler: str | None = None,
    dask_workers: int | None = None,
    warm: Sequence[str] = (),
) -> Iterator[Executor]:
    """The executor of :func:`make_executor`, its workers started at once and kept for
    every :func:`run_segments` inside (``executor=``): they import ``warm`` while the
    caller goes on, and a second pass does not start them again."""
    executor = make_executor(jobs=jobs, scheduler=scheduler, dask_workers=dask_workers)
    with executor.session(warm):
        yield executor


def make_executor(
    *, jobs: int | None = None, scheduler: str | None = None, dask_workers: int | None = None
) -> Executor:
    """The executor for the options: Dask if a scheduler or Dask workers are given, else a
    process pool of ``jobs`` workers (default: all cores), in-process for ``jobs=1``."""
    if scheduler is not None or dask_workers is not None:
        if dask_workers is not None and dask_workers < 1:
            raise InputError(f"--dask-workers must be at least 1, got {dask_workers}")
        return _Dask(scheduler, dask_workers)
    count = jobs if jobs is not None else (os.cpu_count() or 1)
    if count < 1:
        raise InputError(f"--jobs must be at least 1, got {count}")
    return _Inline() if count == 1 else _Pool(count)


def run_segments(
    workspace: Workspace,
    task: SegmentTask,
    segment_ids: Sequence[str] | None = None,
    *,
    jobs: int | None = None,
    scheduler: str | None = None,
    dask_workers: int | None = None,
    force: bool = False,
    second_pass: bool = False,
    progress: Progress | None = None,
    executor: Executor | None = None,
) -> dict[str, SegmentOutcome]:
    """Run ``task`` on segments (default: all) and record every outcome in the manifest.

    Segments already done, flagged or manual are skipped unless ``force`` (resume). A task
    that raises is recorded as failed with the exception text as reason; the run goes on.
    Only this (parent) process writes the manifest: the outcomes that arrived, at most
    :data:`MANIFEST_EVERY_S` apart and when the run ends or is interrupted, so a run killed
    at any time resumes where it stopped (a hard kill redoes at most that much work).
    Returns the outcomes of the segments run (skipped ones are not included). The workspace
    may live behind an fsspec URL; the tasks get :attr:`Workspace.location` (the folder or
    the URL) to open it. In the ``second_pass`` a failure deletes only the segment's
    second-pass result: the first-pass results stay untouched while the pass runs (other
    tasks read them). ``executor`` (from :func:`executor_session`) replaces the one of
    ``jobs`` / ``scheduler`` / ``dask_workers``.
    """
    manifest = workspace.manifest()
    wanted = list(manifest) if segment_ids is None else list(segment_ids)
    unknown = [s for s in wanted if s not in manifest]
    if unknown:
        raise WorkspaceError(f"{workspace.location}: unknown segments: {', '.join(unknown)}")
    todo = [s for s in wanted if force or manifest[s].status not in FINISHED]
    log.info(
        "%s: %d segments to run, %d skipped",
        workspace.location,
        len(todo),
        len(wanted) - len(todo),
    )
    outcomes: dict[str, SegmentOutcome] = {}
    if not todo:
        return outcomes
    if executor is None:
        executor = make_executor(jobs=jobs, scheduler=scheduler, dask_workers=dask_workers)
    pending: list[SegmentRecord] = []
    written_s = time.monotonic()
    try:
        for segment_id, result in executor.run(task, workspace.location, todo):
            outcome = result if isinstance(result, SegmentOutcome) else _failure(segment_id, result)
            if outcome.status is SegmentStatus.FAILED:
                workspace.delete_result(segment_id, second_pass_only=second_pass)
            pending.append(with_outcome(manifest[segment_id], outcome))
            outcomes[segment_id] = outcome
            if time.monotonic() - written_s >= MANIFEST_EVERY_S:
                workspace.update_manifest(pending)
                pending, written_s = [], time.monotonic()
            if progress is not None:
                progress("segments", len(outcomes), len(todo))
    finally:  # also when interrupted: what arrived is recorded
        if pending:
            workspace.update_manifest(pending)
    return outcomes


def _failure(segment_id: str, err: BaseException) -> SegmentOutcome:
    reason = str(err) if isinstance(err, SegmentError) else f"{type(err).__name__}: {err}"
    log.warning("segment %s failed: %s", segment_id, reason)
    return SegmentOutcome(SegmentStatus.FAILED, reason)


def with_outcome(record: SegmentRecord, outcome: SegmentOutcome) -> SegmentRecord:
    """The manifest record after a run with ``outcome``."""
    stripes = outcome.quality.get("stripes", 0)
    return replace(
        record,
        status=outcome.status,
        reason=outcome.reason,
        flags=outcome.flags,
        stripes=stripes if isinstance(stripes, int) else 0,
        time_s=float(outcome.time_s),
    )
