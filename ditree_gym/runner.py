"""One runner for the study and every benchmark: jobs, resume, progress, interrupts, local processes or Ray.

A :class:`Job` is a picklable description of one product: ``key`` (its stem under the output folder,
``"Shapes2/seed42-dgb0.85-rs1"``), ``fn`` (``"module:function"``, importable on every worker) with its
``kwargs``, and ``identity`` (what its saved sidecar must record for the product to be reused). The
function returns a :class:`Product`: the arrays of its ``.npz`` (``None``: a JSON-only product, such
as a benchmark row) and its JSON sidecar.

:func:`run` yields a :class:`Done` for every job: first those already saved and reusable (read from
disk, nothing started for them), then each new one as it finishes. The **driver alone writes the
output folder**: a worker encodes its product (the npz bytes and the sidecar,
:func:`ditree_gym.store.encode`) and sends it back, and the driver writes ``<out>/<key>.npz`` and
``<out>/<key>.json`` atomically as a pair (:func:`ditree_gym.store.write_encoded`) before it
yields. A worker never needs to see the output folder, so a Ray cluster needs no shared storage,
and every backend writes the same bytes: the npz is encoded deterministically (fixed zip
timestamps), so equal arrays give equal files and equal checksums, whatever the backend, the number
of workers or the hour. A run stopped at any moment (Ctrl-C,
SIGTERM, a killed worker or node) loses at most the jobs in flight; a rerun resumes. A SIGTERM that
nothing else handles stops a run as Ctrl-C does (the command line's handler does the same).

One writer per output folder: :func:`run` locks it (:class:`~ditree_gym._io.FolderLock`, a lock
the system releases when the process ends, however it ends) until its stream ends; a second
driver on the folder (another study, benchmark or ``plan``) is refused, naming the process that
holds it. One process may run several runs on one folder (the lock is re-entrant).

Backends:

* ``local``: in this process when ``workers == 1``; else a ``spawn`` process pool of ``workers``
  processes (at most :func:`max_workers`), SIGINT ignored in the workers so that the driver alone
  decides to stop (and terminates them), one torch / OpenMP thread per worker; a worker whose
  driver died (SIGKILL: nothing stopped it) exits within :data:`DRIVER_POLL_S` s. The jobs of a
  worker that died (SIGKILL, out of memory) are run again in a fresh pool, at most
  :data:`POOL_RESTARTS` times, then named in a :class:`RunnerError`.
* ``ray``: Ray tasks (one CPU each) on a local instance of ``workers`` CPUs, or on the cluster at
  ``address`` (checked by :func:`check_ray` first: an address where no Ray answers fails within
  seconds, not after many minutes; ``"auto"`` is resolved to the address Ray would join and
  checked alike). A task whose worker or node died is retried by Ray, at most
  :data:`RAY_RETRIES` times; a job still not done then is named in a :class:`RunnerError` after the
  others finished. Every node needs this package installed (the code travels as an installed
  package, the products as task results); nothing else is shared.

Shared blobs (``shared={"sampler": path_or_bytes}``): large read-only inputs that every job needs,
e.g. a sampler checkpoint. They are read once by the driver and put once in Ray's object store (a
node fetches each once), or handed once to each local worker process; a job reads them with
:func:`shared`, which caches per process by SHA-256 (and by loader), so each worker process loads
a blob once however many jobs it runs.

Resume: the store's one reuse rule (:func:`ditree_gym.store.reuse`) decides every job before anything
runs. A job is done when its product is saved intact (the sidecar strict JSON with its content
checksum, the npz it records there with that SHA-256 and those shapes) and its sidecar matches the
job's ``identity`` (a nested subset: every key the identity names has that value in the sidecar; a
``None`` also matches an absent key; ``exact``: see :func:`~ditree_gym.store.mismatch`). A damaged
product is named in a warning and made again; a product of another identity is refused
(:class:`~ditree_gym.store.ProductClash`, before anything runs) with ``stale="refuse"`` (results:
never overwrite another run's), or made again with ``stale="redo"`` (derived rows whose identity
records their inputs). A caller with a stricter rule passes ``reuse=``. Before anything runs, every
job's state is decided, the output folder is locked and checked writable (the folder of every job
to run, the progress log) and the temporaries of killed writes are removed (those alone: a user's
own dot-files stay). The runner schedules; what a saved product is, and how it is written and read,
is the store's (:mod:`ditree_gym.store`).

Progress: a tqdm bar (``progress``: True, False, or None for "only on a terminal") and one line per
finished job appended to ``<out>/progress.jsonl`` (time, key, wall seconds, worker, and what
``describe(job, sidecar)`` adds).

This module imports only the standard library, ``ditree_gym._io`` and ``ditree_gym.store`` (tqdm, ray
and torch lazily), so every floor of the package can use it; it knows nothing of agents or planners.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import json
import os
import pickle
import signal
import socket
import sys
import threading
import time
import warnings
import weakref
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import NamedTuple

from ditree_gym import store
from ditree_gym._io import SIDECAR_SHA256, FolderLock, check_out_folder, content_sha256, json_safe, remove_temp_files
from ditree_gym.store import Encoded, ProductClash  # noqa: F401  (ProductClash: runner.ProductClash, as before the store)

BACKENDS = ("local", "ray")
#: How many times a local pool whose worker died (SIGKILL, the out-of-memory killer) is replaced by a
#: fresh one that runs the jobs it lost. A job that kills its worker every time is then named in a
#: RunnerError instead of being tried without end.
POOL_RESTARTS = 2
#: How many times Ray retries a task whose worker process or node died (``max_retries``); an
#: exception raised by the job itself is never retried.
RAY_RETRIES = 2
#: The progress log in the output folder, one JSON line per finished job.
PROGRESS_LOG = "progress.jsonl"
#: How often (seconds) a local worker checks that its driver is alive; it exits when it is not.
DRIVER_POLL_S = 0.5


class RunnerError(ValueError):
    """Jobs that cannot run as asked (bad settings, an unreachable cluster) or that could not be finished."""


@dataclass(frozen=True)
class Job:
    """One product to make: plain values, so that it pickles to any worker.

    ``key``: the product's stem relative to the output folder (POSIX, no ``..``, no part starting
    with a dot, which marks temporaries); ``fn``: ``"module:function"`` called as ``fn(**kwargs)``
    in a worker, returning a :class:`Product`; ``identity``: what the saved sidecar must hold for
    the product to be reused (:func:`ditree_gym.store.reuse`), and what the new product's sidecar must hold too.
    """

    key: str
    fn: str
    kwargs: dict = field(default_factory=dict)
    identity: dict = field(default_factory=dict)


class Product(NamedTuple):
    """What a job makes: ``arrays`` (the npz's content; None for a JSON-only product) and ``sidecar``.

    The sidecar's ``"arrays"`` entry belongs to the writer (:func:`ditree_gym.store.encode`): it
    records the npz's ``file``, ``sha256`` and ``shapes`` (a product may put its own keys there too,
    e.g. ``compact``), and the content checksum (:data:`~ditree_gym._io.SIDECAR_SHA256`) is added on writing.
    """

    arrays: dict | None
    sidecar: dict


@dataclass(frozen=True)
class Done:
    """A finished job: its ``sidecar`` as saved, whether it was ``reused`` (already saved), and
    ``info`` on where a new one was made (``pid``, ``host``, ``node`` (Ray's node id), ``cwd``,
    ``wall_s``, ``fetched``: the shared blobs this job had to fetch), empty for a reused one."""

    job: Job
    sidecar: dict
    reused: bool
    info: dict = field(default_factory=dict)


# ----- encoding a product -----------------------------------------------------------------------------

def _encode(product, stem_name: str) -> Encoded:
    """A job's product checked and encoded for the driver to write (:func:`ditree_gym.store.encode`)."""
    if not (isinstance(product, tuple) and len(product) == 2 and isinstance(product[1], dict)
            and (product[0] is None or isinstance(product[0], dict))):
        raise TypeError(f"a job must return a Product(arrays: dict | None, sidecar: dict), got {type(product).__name__}")
    return store.encode(product[0], product[1], stem_name)


# ----- shared blobs and the worker side ---------------------------------------------------------------

#: This process's shared blobs for the jobs it runs: name -> (sha256, bytes or a Ray ObjectRef).
_SOURCES: dict = {}
#: Per process: sha256 -> bytes, (sha256, loader) -> loaded object.
_CACHE: dict = {}
#: Names of the shared blobs fetched (not found in the cache) during the current job.
_FETCHED: list = []


def shared(name: str, load: Callable[[bytes], object] | None = None):
    """The shared blob ``name`` given to :func:`run` (its bytes), or ``load(bytes)``, cached in this process.

    Called by a job function. The bytes are fetched once per process (from Ray's object store, which
    moves them once per node) and ``load`` runs once per process and loader (cached by the blob's
    SHA-256 and the loader's qualified name): a checkpoint is deserialised once per worker, not per job.
    """
    if name not in _SOURCES:
        raise RunnerError(f"no shared blob {name!r} in this job (run(shared=...) gave "
                          f"{sorted(_SOURCES) or 'none'})")
    sha, source = _SOURCES[name]
    if sha not in _CACHE:
        if isinstance(source, (bytes, bytearray, memoryview)):
            data = bytes(source)
        else:
            import ray

            data = bytes(ray.get(source))
        _CACHE[sha] = data
        _FETCHED.append(name)
    if load is None:
        return _CACHE[sha]
    key = (sha, f"{getattr(load, '__module__', '')}:{getattr(load, '__qualname__', repr(load))}")
    if key not in _CACHE:
        _CACHE[key] = load(_CACHE[sha])
    return _CACHE[key]


def _read_shared(blobs: dict | None) -> dict:
    """name -> (sha256, bytes) of the blobs given to :func:`run` (bytes, or the path of a file to read)."""
    out = {}
    for name, value in (blobs or {}).items():
        if isinstance(value, (bytes, bytearray, memoryview)):
            data = bytes(value)
        elif isinstance(value, (str, os.PathLike)):
            try:
                data = Path(value).read_bytes()
            except OSError as err:
                raise RunnerError(f"shared blob {name!r}: cannot read {value} ({err.strerror or err})") from None
        else:
            raise RunnerError(f"shared blob {name!r} must be bytes or a file path, got {type(value).__name__}")
        out[name] = (hashlib.sha256(data).hexdigest(), data)
    return out


def resolve(fn: str) -> Callable:
    """The function named ``"module:qualified.name"`` (importing the module), or a RunnerError naming it."""
    module, sep, name = fn.partition(":")
    if not (sep and module and name):
        raise RunnerError(f"a job's fn must be 'module:function', got {fn!r}")
    try:
        obj = importlib.import_module(module)
    except ImportError as err:
        raise RunnerError(f"job function {fn!r}: cannot import {module!r} ({err})") from None
    for part in name.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            raise RunnerError(f"job function {fn!r}: {module!r} has no {name!r}")
    if not callable(obj):
        raise RunnerError(f"job function {fn!r} is not callable")
    return obj


def _one_thread_env() -> None:
    # Before torch (or any OpenMP/BLAS user) is first imported in this process: one thread each.
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def _execute(job: Job, sources: dict | None = None) -> tuple[Encoded, dict]:
    """Run one job in this process: its encoded product and where it ran. (Workers and in-process.)"""
    if sources is not None:
        _SOURCES.clear()
        _SOURCES.update(sources)
    _FETCHED.clear()
    t0 = time.perf_counter()
    try:
        product = resolve(job.fn)(**job.kwargs)
        enc = _encode(product, PurePosixPath(job.key).name)
    except BaseException as err:
        if not isinstance(err, KeyboardInterrupt) and _caused_by_interrupt(err):
            # Ctrl-C (or SIGTERM, made one) that arrived inside compiled code: numba hands it back as
            # a SystemError ("returned a result with an exception set"); it is the interrupt all the same.
            raise KeyboardInterrupt from err
        if hasattr(err, "add_note"):
            err.add_note(f"in job {job.key!r} ({job.fn})")
        raise
    info = {"pid": os.getpid(), "host": socket.gethostname(), "node": _ray_node(), "cwd": os.getcwd(),
            "wall_s": round(time.perf_counter() - t0, 3), "fetched": list(_FETCHED)}
    return enc, info


def _caused_by_interrupt(err: BaseException) -> bool:
    """Whether a KeyboardInterrupt is among the causes or contexts ``err`` was raised from."""
    seen = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, KeyboardInterrupt):
            return True
        seen.add(id(err))
        err = err.__cause__ or err.__context__
    return False


def _ray_node() -> str | None:
    ray = sys.modules.get("ray")
    if ray is None or not ray.is_initialized():
        return None
    try:
        return ray.get_runtime_context().get_node_id()
    except Exception:  # noqa: BLE001 - outside a task / an old Ray: the node is unknown
        return None


def _worker_init(sources: dict, driver: int | None = None) -> None:
    # The driver alone handles Ctrl-C; one thread per worker (the workers are the parallelism).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _one_thread_env()
    _SOURCES.update(sources)
    if driver is not None:
        threading.Thread(target=_exit_with, args=(driver,), name="exit with the driver", daemon=True).start()


def _exit_with(driver: int) -> None:
    # A driver killed outright (SIGKILL, the out-of-memory killer) stops nobody: without this its workers
    # planned on for nobody, then idled forever holding torch and the sampler. A poll, not Linux's
    # PR_SET_PDEATHSIG, which fires when the thread that started the worker ends, not its process.
    while os.getppid() == driver:
        time.sleep(DRIVER_POLL_S)
    os._exit(1)


def _ray_execute(job: Job, sources: dict) -> tuple[Encoded, dict]:
    _one_thread_env()
    return _execute(job, sources)


# ----- local backend -------------------------------------------------------------------------------------

def max_workers() -> int:
    """The most local ``workers``: one per CPU (``os.cpu_count()``). More would not finish sooner: a job
    budgeted in its own CPU time only takes longer on the wall clock (and on the wall clock, changes)."""
    return os.cpu_count() or 1


def _stop_workers(pool) -> None:
    """Terminate a ProcessPoolExecutor's worker processes now (``shutdown`` alone waits for the running jobs)."""
    terminate = getattr(pool, "terminate_workers", None)  # Python 3.14+
    if terminate is not None:
        terminate()
        return
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        if proc.is_alive():
            proc.terminate()


def _run_local(jobs: list[Job], workers: int, sources: dict) -> Iterator[tuple[Job, Encoded, dict]]:
    if not jobs:
        return
    if workers == 1:
        # As a worker would: one torch thread, when torch is loaded (the planners also pin their own
        # threads, ditree_gym.numerics.single_threaded); the caller's setting comes back afterwards.
        torch = sys.modules.get("torch")
        threads = torch.get_num_threads() if torch is not None else None
        before = dict(_SOURCES)
        if torch is not None:
            torch.set_num_threads(1)
        try:
            for job in jobs:
                enc, info = _execute(job, sources)
                yield job, enc, info
        finally:
            if torch is not None:
                torch.set_num_threads(threads)
            _SOURCES.clear()
            _SOURCES.update(before)
        return
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    # A ProcessPoolExecutor, not multiprocessing.Pool: Pool replaces a worker killed mid-task but never
    # reports its task (the run waited for it forever); the executor fails the lost tasks.
    left, deaths = list(jobs), 0
    while left:
        pool = ProcessPoolExecutor(min(workers, len(left)), mp_context=mp.get_context("spawn"),
                                   initializer=_worker_init, initargs=(sources, os.getpid()))
        lost: list[Job] = []
        try:
            futures = {pool.submit(_execute, job): job for job in left}
            pending = set(futures)
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    err = fut.exception()
                    if isinstance(err, BrokenProcessPool):
                        lost.append(futures[fut])
                    elif err is not None:
                        raise err
                    else:
                        enc, info = fut.result()
                        yield futures[fut], enc, info
        except BaseException:
            _stop_workers(pool)  # jobs in flight are lost; every finished one is already written
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        left = [job for job in left if any(job is j for j in lost)]
        if left:
            deaths += 1
            names = ", ".join(job.key for job in left)
            if deaths > POOL_RESTARTS:
                raise RunnerError(f"a worker died (killed, or out of memory?) {deaths} times; {len(left)} job(s) not "
                                  f"done: {names}. Every finished job is saved: rerun to do the rest (with fewer "
                                  f"workers if memory ran out)")
            warnings.warn(f"a worker died (killed, or out of memory?), which stops its pool; running the {len(left)} "
                          f"job(s) not finished in a fresh pool: {names}", RuntimeWarning, stacklevel=2)


# ----- ray backend ---------------------------------------------------------------------------------------

#: The client preface of HTTP/2 (RFC 9113 3.4), then an empty SETTINGS frame: what a gRPC client
#: (Ray's driver, talking to the cluster's GCS or Ray Client server) sends first on a connection.
_HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])
_HTTP2_SETTINGS = 4


def _grpc_answer(host: str, port: int, timeout: float) -> str | None:
    """None when ``host:port`` answers an HTTP/2 (gRPC) handshake as a gRPC server does; else what it did.

    A Ray cluster's GCS (and Ray Client server) is a gRPC server: its first frame is SETTINGS. Any
    other service (an HTTP/1 server, a database, a socket that reads and says nothing) is told apart
    within ``timeout`` s; ``ray.init`` would keep retrying it for many minutes.
    """
    deadline = time.monotonic() + timeout
    head = b""
    try:
        with socket.create_connection((host, port), timeout=timeout) as sock:
            sock.sendall(_HTTP2_PREFACE)
            while len(head) < 9:  # a frame header: length (3), type (1), flags (1), stream (4)
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError
                sock.settimeout(left)
                chunk = sock.recv(9 - len(head))
                if not chunk:
                    return ("it closed the connection without a word" if not head
                            else f"it answered {head!r} and closed the connection")
                head += chunk
    except TimeoutError:
        return (f"it sent no answer within {timeout:g} s" if not head
                else f"it answered {head!r}, then nothing within {timeout:g} s")
    except OSError as err:
        return f"the connection failed ({err.strerror or type(err).__name__})"
    if head[3] == _HTTP2_SETTINGS and head[5:9] == bytes(4):
        return None
    return f"it answered {head!r}, not as a gRPC server"


def check_ray(address: str | None, timeout: float = 5.0) -> str | None:
    """Ray importable and, with ``address``, a gRPC server there (as a Ray cluster is); else a RunnerError.
    Returns the address to join (``"auto"`` resolved), or None: a local instance.

    Checked before anything runs, within a few times ``timeout`` s: ``ray.init`` keeps retrying an
    address where nothing answers for many minutes (20 tries of ~40 s each in Ray 2.x) before it
    fails, and retries one where another service listens without end (a socket that accepts but
    speaks no gRPC). With ``RAY_USE_TLS`` set the cluster expects a TLS handshake first: only that
    something listens is checked then. ``"auto"`` is resolved as Ray resolves it (the environment
    variable ``RAY_ADDRESS``, else Ray's current-cluster file, which the last ``ray start`` on this
    machine wrote, else a Ray process running here) and that address is checked; nothing found is an
    error. Without an address, a set ``RAY_ADDRESS`` is refused: Ray would join that cluster, not start
    the local instance asked for.
    """
    try:
        import ray.util
    except ImportError:
        raise RunnerError("the ray backend needs Ray: pip install 'ditree-gym[distributed]'") from None
    if not address:
        env = os.environ.get("RAY_ADDRESS")
        if env and not ray.is_initialized():
            raise RunnerError(f"the environment variable RAY_ADDRESS is set ({env!r}) but no Ray address was given: "
                              f"give the address 'auto' (--address auto) to run on that cluster, or unset RAY_ADDRESS "
                              f"to run on a local Ray instance")
        return None
    if address == "local" or (address == "auto" and ray.is_initialized()):  # the caller's session is used
        return address
    origin = ""
    if address == "auto":
        address, found_in = _auto_address()
        origin = f" (the address 'auto' found it in {found_in})"
    host, sep, port = address.split("://", 1)[-1].rpartition(":")
    host = host.strip("[]")
    if not (sep and host and port.isdigit()):
        raise RunnerError(f"bad Ray address {address!r}{origin}: expected host:port (or ray://host:port, auto)")
    hosts = [host]
    if host in ("localhost", "127.0.0.1", "::1"):  # Ray itself connects to this node's address instead
        hosts.append(ray.util.get_node_ip_address())
    tls = os.environ.get("RAY_USE_TLS", "0").lower() in ("1", "true")
    other, reason = None, "no answer"  # other: (host, what it did) of a service there that is no gRPC server
    for h in hosts:
        try:
            socket.create_connection((h, int(port)), timeout=timeout).close()
        except OSError as err:
            reason = err.strerror or type(err).__name__
            continue
        why = None if tls else _grpc_answer(h, int(port), timeout)
        if why is None:
            return address
        other = other or (h, why)
    if other is not None:
        raise RunnerError(f"no Ray cluster at {address!r}{origin}: something listens at {other[0]} port {port}, but "
                          f"{other[1]}; a Ray cluster's address is its head node's GCS port (6379 unless `ray start "
                          f"--head --port` set another; `ray status` prints it), or ray://host:port of its Ray Client "
                          f"server: fix the address")
    raise RunnerError(f"cannot reach the Ray cluster at {address!r}{origin}: nothing answers at {' or '.join(hosts)} "
                      f"port {port} ({reason}); start it (ray start --head) or fix the address")


def _auto_address() -> tuple[str, str]:
    """The cluster address ``ray.init(address="auto")`` would join, and where it was found; a RunnerError when none."""
    env = os.environ.get("RAY_ADDRESS")
    if env:
        return env, "the environment variable RAY_ADDRESS"
    try:  # where Ray keeps it (RAY_TMPDIR, TMPDIR or /tmp, then ray/ray_current_cluster)
        from ray._common.utils import get_ray_address_file

        current = Path(get_ray_address_file(None))
    except (ImportError, AttributeError):
        tmp = os.environ.get("RAY_TMPDIR") or os.environ.get("TMPDIR") or "/tmp"
        current = Path(tmp) / "ray" / "ray_current_cluster"
    try:
        text = current.read_text().strip()
    except OSError:
        text = ""
    if text:
        return text, f"Ray's current-cluster file {current}, which the last `ray start` on this machine wrote"
    try:
        from ray._private.services import find_gcs_addresses

        running = sorted(find_gcs_addresses())
    except (ImportError, AttributeError):
        running = []
    if running:
        return running[0], "a Ray process running on this machine"
    raise RunnerError(f"the Ray address 'auto' finds no cluster: RAY_ADDRESS is not set, there is no current-cluster "
                      f"file {current} and no Ray process runs on this machine; start one (ray start --head) or give "
                      f"the cluster's address")


def _run_ray(jobs: list[Job], workers: int, address: str | None,
             sources: dict) -> Iterator[tuple[Job, Encoded, dict]]:
    import ray
    from ray.exceptions import RayError, RayTaskError

    if not jobs:
        return  # nothing to do: no Ray instance started or joined
    started_here = not ray.is_initialized()
    if started_here:
        on_term = signal.getsignal(signal.SIGTERM)
        try:
            if address:
                ray.init(address=address, log_to_driver=False)
            else:  # "local": never the cluster of RAY_ADDRESS or of a `ray start` here, which None would join
                ray.init(address="local", num_cpus=workers, include_dashboard=False, log_to_driver=False)
        except Exception as err:  # Ray raises ConnectionError, RuntimeError, ... for an unreachable address
            if not address:
                raise RunnerError(f"cannot start a local Ray instance: {type(err).__name__}: {err}") from None
            raise RunnerError(f"cannot reach the Ray cluster at {address!r}: {type(err).__name__}: {err}") from None
        finally:
            # ray.init makes SIGTERM sys.exit(15); keep the caller's handler (the CLI's: stop like Ctrl-C).
            if on_term is not None and threading.current_thread() is threading.main_thread():
                signal.signal(signal.SIGTERM, on_term)
    # Each blob goes once into the object store; a task gets its reference nested in a dict, which
    # Ray does not resolve, so a worker fetches (and loads) it only when its cache lacks that SHA-256.
    refs = {name: (sha, ray.put(data)) for name, (sha, data) in sources.items()}
    remote = ray.remote(num_cpus=1, max_retries=RAY_RETRIES, retry_exceptions=False)(_ray_execute)
    pending = {remote.remote(job, refs): job for job in jobs}
    lost: list[tuple[Job, str]] = []
    try:
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            job = pending.pop(done[0])
            try:
                enc, info = ray.get(done[0])
            except RayTaskError as err:  # the job's own exception: raised as itself
                raise err.as_instanceof_cause() from None
            except RayError as err:  # its worker or node died, beyond the retries
                lost.append((job, type(err).__name__))
                continue
            yield job, enc, info
    except BaseException:
        # A session started here is shut down below, which ends its tasks; a caller's session stays up:
        # cancel this run's tasks in it.
        if not started_here:
            for ref in pending:
                ray.cancel(ref, force=True)
        raise
    finally:
        if started_here:
            ray.shutdown()
    if lost:
        names = ", ".join(f"{job.key} ({why})" for job, why in lost)
        raise RunnerError(f"{len(lost)} job(s) not done: their worker or node died, {RAY_RETRIES + 1} tries each: "
                          f"{names}. Every finished job is saved: rerun to do the rest")


# ----- the runner ----------------------------------------------------------------------------------------

def _check_key(key) -> None:
    if not isinstance(key, str) or not key:
        raise RunnerError(f"a job's key must be a non-empty relative path, got {key!r}")
    p = PurePosixPath(key)
    if p.is_absolute() or "\\" in key or any(part in ("", ".", "..") or part.startswith(".") for part in key.split("/")):
        raise RunnerError(f"a job's key must be a relative path inside the output folder, with no '..' and no part "
                          f"starting with a dot, got {key!r}")


def check_settings(jobs: list[Job], workers, backend: str, address) -> str | None:
    """Every setting of a run checked, before anything runs (a RunnerError naming the first bad one); the
    Ray address to join (:func:`check_ray`: ``"auto"`` resolved, None for a local instance)."""
    if backend not in BACKENDS:
        raise RunnerError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise RunnerError(f"workers must be a positive integer, got {workers!r}")
    if workers > max_workers() and not (backend == "ray" and address):  # a cluster's CPUs are its own
        raise RunnerError(f"workers={workers} is more than this machine's {max_workers()} CPUs (os.cpu_count()); "
                          f"running side by side beyond one per core only slows every job: use at most "
                          f"{max_workers()}")
    if backend == "local" and address:
        raise RunnerError("a Ray address is only used with the ray backend")
    seen: set[str] = set()
    for job in jobs:
        if not isinstance(job, Job):
            raise RunnerError(f"expected Job objects, got {type(job).__name__}")
        _check_key(job.key)
        if job.key in seen:
            raise RunnerError(f"two jobs have the key {job.key!r}")
        seen.add(job.key)
    for fn in {job.fn for job in jobs}:
        resolve(fn)  # a typo fails now, not in a worker after others ran
    joined = check_ray(address) if backend == "ray" else None
    if backend == "ray" or workers > 1:  # sent to workers: a job that cannot be fails now, named
        if backend == "ray":
            from ray import cloudpickle as dumper
        else:
            dumper = pickle
        for job in jobs:
            try:
                dumper.dumps(job)
            except Exception as err:  # noqa: BLE001 - pickling raises PicklingError, TypeError, AttributeError, ...
                raise RunnerError(f"job {job.key!r} ({job.fn}) cannot be sent to a worker process: its kwargs do not "
                                  f"pickle ({type(err).__name__}: {err}); give it plain values (or run with one "
                                  f"local worker, in this process)") from None
    return joined


def run(jobs: Iterable[Job], out, *, workers: int = 1, backend: str = "local", address: str | None = None,
        shared: dict | None = None, reuse: Callable[[Path, Job], dict | None] | None = None,
        stale: str = "refuse", exact: int = 0, progress: bool | None = True, desc: str = "jobs",
        log: str | None = PROGRESS_LOG, describe: Callable[[Job, dict], dict] | None = None) -> Iterator[Done]:
    """Make every job's product under ``out`` (unless it is saved and reusable); yield a :class:`Done` for each.

    Reused jobs come first (``Done.reused``), then new ones as they finish, each written to
    ``<out>/<key>.npz`` / ``.json`` by this process before it is yielded. ``workers``: processes
    (``local``) or the CPUs of a local Ray instance; ``backend``: ``"local"`` or ``"ray"``
    (``address``: a running cluster). ``shared``: name -> bytes or file path, read with
    :func:`shared` in the jobs. ``reuse(stem, job)``: the saved sidecar when reusable, else None
    (default: the store's rule, :func:`ditree_gym.store.reuse`, with ``stale`` and ``exact``). ``progress``: the tqdm bar (None: only on a terminal);
    ``log``: the progress log's name in ``out`` (None: none); ``describe(job, sidecar)``: fields
    added to its line and the bar.

    Everything is checked when ``run`` is called, before any job runs (a bad setting, a job that does
    not pickle, a clash, an unreachable cluster, a folder another process writes, an unwritable job
    folder or progress log raise then, with nothing written). ``out`` stays locked to this process
    until the iterator ends or is closed. Closing the iterator (``break``, Ctrl-C in the loop, or
    SIGTERM when nothing else handles it) stops the workers: only the jobs in flight are lost. A job's
    own exception is raised as itself (noted with the job's key) after stopping the others.
    """
    jobs = list(jobs)
    if stale not in ("refuse", "redo"):
        raise RunnerError(f"stale must be 'refuse' or 'redo', got {stale!r}")
    address = check_settings(jobs, workers, backend, address)
    try:
        folder = check_out_folder(out).resolve()
        lock = FolderLock(folder)
    except (ValueError, TypeError) as err:  # FolderBusy included: it names the other writer
        raise RunnerError(str(err)) from None
    try:
        for parent in sorted({(folder / job.key).parent for job in jobs}):
            remove_temp_files(parent)  # a killed write's leftovers (this run is the folder's one writer)
        rule = reuse if reuse is not None else (lambda stem, job: _saved_sidecar(stem, job, stale, exact))
        before, todo = [], []
        for job in jobs:
            meta = rule(folder / job.key, job)
            (todo.append(job) if meta is None else before.append(Done(job, meta, True)))
        sources = _read_shared(shared)
        _check_writable(folder, todo, log)
    except BaseException:
        lock.release()
        raise
    stream = _stream(lock, folder, before, todo, workers, backend, address, sources, progress, desc, log, describe)
    weakref.finalize(stream, lock.release)  # a stream dropped unstarted runs no finally of its own
    return stream


def _check_writable(folder: Path, todo: list[Job], log: str | None) -> None:
    """Where the new jobs' products and the progress log go, writable (else a RunnerError naming it): found now,
    not after the first job ran."""
    first = {}  # each folder, and the first job written there
    for job in todo:
        first.setdefault((folder / job.key).parent, job.key)
    for parent, key in first.items():
        try:
            check_out_folder(parent, f"folder of job {key!r}")
        except (ValueError, TypeError) as err:
            raise RunnerError(str(err)) from None
    if not (log and todo):
        return
    path = folder / log
    if path.is_dir():
        raise RunnerError(f"the progress log {str(path)!r} is a folder: the runner appends a line to that file per "
                          f"finished job; remove or rename the folder (or pass log=None)")
    if path.exists() or path.is_symlink():  # one that is not there yet is made in the folder just checked
        try:
            with open(path, "a"):
                pass
        except OSError as err:
            raise RunnerError(f"the progress log {str(path)!r} cannot be appended to ({err.strerror or err}); fix "
                              f"it, remove it, or pass log=None") from None


def _saved_sidecar(stem: Path, job: Job, stale: str, exact: int) -> dict | None:
    saved = store.reuse(stem, job.identity, stale=stale, exact=exact)
    return None if saved is None else saved.sidecar


def _stream(lock, folder, before, todo, workers, backend, address, sources, progress, desc, log, describe):
    try:
        yield from before
        if todo:
            with _sigterm_stops():
                yield from _make(folder, before, todo, workers, backend, address, sources, progress, desc, log,
                                 describe)
    finally:
        lock.release()


@contextlib.contextmanager
def _sigterm_stops():
    """SIGTERM raises KeyboardInterrupt meanwhile, as the command line makes it: it stops the workers as
    Ctrl-C does (its default ended this process at once and left them running). Only a SIGTERM nobody
    handles (the default action), and only in the main thread, where Python handles signals."""
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL):
        yield
        return

    def stop(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        if signal.getsignal(signal.SIGTERM) is stop:
            with contextlib.suppress(ValueError):  # a stream closed from another thread: it stays
                signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _make(folder, before, todo, workers, backend, address, sources, progress, desc, log, describe):
    from tqdm.auto import tqdm

    stream = (_run_ray(todo, workers, address, sources) if backend == "ray"
              else _run_local(todo, workers, sources))
    bar = tqdm(total=len(before) + len(todo), initial=len(before), desc=desc, unit="job",
               disable=(None if progress is None else not progress), smoothing=0.05)
    try:
        for job, enc, info in stream:
            differ = store.mismatch(job.identity, enc.sidecar)
            if differ:
                raise RunnerError(f"job {job.key!r} ({job.fn}) made a product that does not record its identity "
                                  f"({store.describe(differ)}): it would never be reused; fix the job function")
            store.write_encoded(folder / job.key, enc)
            extra = json_safe(describe(job, enc.sidecar)) if describe is not None else {}
            if log:
                line = {"time": time.strftime("%Y-%m-%dT%H:%M:%S"), "key": job.key, "wall_s": info["wall_s"],
                        "worker": info["pid"], "host": info["host"], **extra}
                with open(folder / log, "a") as fh:  # a log of progress, not a product: appended, not atomic
                    fh.write(json.dumps(json_safe(line)) + "\n")
            bar.update(1)
            if extra:
                bar.set_postfix_str(" ".join(str(v) for v in extra.values()))
            yield Done(job, enc.sidecar | {SIDECAR_SHA256: content_sha256(enc.sidecar)}, False, info)
    finally:
        stream.close()  # now, not at garbage collection: stops the pool / cancels the Ray tasks in flight
        bar.close()


def run_all(jobs: Iterable[Job], out, *, on_done: Callable[[Done], None] | None = None, **options) -> dict:
    """:func:`run` to the end: ``{"done": [Done...], "made", "reused", "total", "interrupted"}``.

    ``on_done(done)`` is called for each job as it is yielded (reused ones first), e.g. to rewrite a
    table. Ctrl-C (KeyboardInterrupt) stops it with ``interrupted`` True and every job finished so far saved.
    """
    jobs = list(jobs)
    done, interrupted = [], False
    stream = run(jobs, out, **options)
    try:
        for d in stream:
            done.append(d)
            if on_done is not None:
                on_done(d)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        stream.close()
    reused = sum(d.reused for d in done)
    return {"done": done, "made": len(done) - reused, "reused": reused, "total": len(jobs), "interrupted": interrupted}
