"""Planning a study's candidates: every (scenario, seed, DGB, RS) run, resumable, on a process pool or Ray.

A study folder (``<out>/<study>/``) holds ``study.json`` (what the study is: its agent preset,
candidates, budget, proposer identity; a rerun with other settings is refused before anything is
planned) and one sub-folder per scenario with each candidate's compact result
(``<label>.npz`` + ``<label>.json``: actions, executed xy and the summary, no state snapshots;
:meth:`~ditree_gym.planners.results.PlanResult.save`). A candidate is done when its files load
and are the same run (identity: problem fingerprint, proposer and checkpoint hash, seed, DGB, RS,
budget); a damaged one is named in a warning and planned again; nothing finished is planned twice.

Backends run the same unit of work, :func:`run_task` (one candidate, planned by
:func:`~ditree_gym.planners.agents.plan_candidate` and saved before it returns), so a study killed
at any moment (Ctrl-C, SIGTERM, SIGKILL, a machine change) loses at most the candidates in flight:

* ``local``: a ``spawn`` process pool (at most one worker per CPU), one torch thread per worker,
  SIGINT ignored in the workers so that the parent alone decides to stop (and terminates them);
  the candidates of a worker that died (SIGKILL, out of memory) are planned again in a fresh pool,
  at most :data:`POOL_RESTARTS` times, then named in a :class:`StudyError`;
* ``ray``: Ray tasks on a local instance or an existing cluster (``address``), the optional
  ``distributed`` extra; every worker writes into the same ``out`` folder, which must be shared.
  An ``address`` must answer a gRPC handshake (:func:`check_ray`) before anything is written.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import threading
import time
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from ditree_gym._io import check_out_folder, json_safe, read_json_object, remove_temp_files, write_json
from ditree_gym.envs.scenarios import Scenario, get_scenario, load_scenarios
from ditree_gym.planners.agents import Agent, Candidate, make_agent, plan_candidate, saved_result
from ditree_gym.planners.rrt import Budget

#: The studies that plan, each from the agent preset that defines its candidates (planners/*.toml):
#: Table I's factorial pool (its seed-only / DGB-only subsets are the ablation) and Table II's RS sweep.
PLANNED_STUDIES = {"factorial": "factorial", "rs": "rs-sweep"}
BACKENDS = ("local", "ray")
MANIFEST = "study.json"


class StudyError(ValueError):
    """A study that cannot run as asked (bad settings, a folder of another study, an unreachable cluster)."""


@dataclass(frozen=True)
class Task:
    """One candidate of a study: plain values, so that it pickles to any worker."""

    scenario: str
    seed: int
    dgb: float
    rs: float | None
    budget_seconds: float | None
    budget_iterations: int | None
    budget_clock: str
    agent: str
    proposer: str
    edge_steps: int
    batch: int
    stem: str

    @property
    def label(self) -> str:
        return Path(self.stem).name


def study_agent(study: str, budget: float | None = None, iterations: int | None = None) -> Agent:
    """The agent whose preset defines ``study``'s candidates, with the study's budget (default: the preset's)."""
    if study not in PLANNED_STUDIES:
        raise StudyError(f"unknown planned study {study!r}; known: {', '.join(PLANNED_STUDIES)}")
    overrides = {"progress": False}
    if budget is not None or iterations is not None:
        overrides.update(budget=budget, iterations=iterations)
    try:
        return make_agent(PLANNED_STUDIES[study], **overrides)
    except ValueError as err:
        raise StudyError(f"study {study!r}: {err}") from None


def resolve_scenarios(names: Iterable[str] | None) -> list[Scenario]:
    """Benchmark scenarios by name (all 15 in table order when None); unknown or repeated names refused."""
    if names is None:
        return list(load_scenarios().values())
    names = list(names)
    if not names:
        raise StudyError("no scenarios given")
    seen = [n for i, n in enumerate(names) if n in names[:i]]
    if seen:
        raise StudyError(f"scenario {seen[0]!r} given more than once")
    try:
        return [get_scenario(n) for n in names]
    except KeyError as err:
        raise StudyError(err.args[0]) from None


def manifest(study: str, agent: Agent, budget: Budget) -> dict:
    """What makes a study folder this study: the preset's candidates, budget, proposer identity, edges."""
    probe = agent.run_params(next(iter(load_scenarios().values())), agent.candidates()[0], budget)
    return json_safe({"study": study, "agent": agent.name, "candidates": [c.label for c in agent.candidates()],
                      "budget": budget.as_dict(), "proposer": agent.proposer_name,
                      "proposer_identity": {k: v for k, v in probe["proposer_identity"].items() if k != "rs"},
                      "edge_steps": agent.edge_steps, "batch": agent.batch, "env_revision": probe["env_revision"]})


def open_study_folder(out, study: str, agent: Agent, budget: Budget) -> Path:
    """``<out>/<study>`` checked and claimed: a folder of another study, budget or sampler is refused."""
    folder = check_out_folder(check_out_folder(out) / study)
    wanted = manifest(study, agent, budget)
    path = folder / MANIFEST
    if path.is_file():
        try:
            saved = read_json_object(path, "study manifest")
        except ValueError as err:
            raise StudyError(f"{err}; restore it or remove it to adopt the folder") from None
        differ = {k: (saved.get(k), v) for k, v in wanted.items() if saved.get(k) != v}
        if differ:
            detail = "; ".join(f"{k}: folder has {a!r}, asked {b!r}" for k, (a, b) in differ.items())
            why = ""
            ident = differ.get("proposer_identity")
            if ident and isinstance(ident[0], dict) and "numerics" not in ident[0] and "numerics" in ident[1]:
                why = (" The folder was planned with the float32 torch sampler (proposer 'flow-torch'), whose "
                       "trajectories follow the CPU; this code plans with portable numerics by default, so its runs "
                       "are other runs. The folder's results stay valid as they are: read them with --from.")
            raise StudyError(f"{folder} holds another study's results ({detail}); use another --out, or the folder's "
                             f"settings (e.g. its --budget).{why}")
    else:
        write_json(path, wanted)
    return folder


def study_tasks(study: str, agent: Agent, budget: Budget, scenarios: list[Scenario], folder: Path) -> list[Task]:
    """Every candidate of the study on ``scenarios``, scenario-major (rows complete one after another)."""
    return [Task(sc.name, c.seed, c.dgb, c.rs, budget.seconds, budget.iterations, budget.clock, agent.name, agent.proposer_name,
                 agent.edge_steps, agent.batch, str(folder / sc.name / c.label))
            for sc in scenarios for c in agent.candidates()]


def task_state(task: Task, agent: Agent) -> str:
    """``"done"`` (same run saved, checksum good), ``"todo"`` (absent or damaged: warned), or raises ResultClash."""
    wanted = agent.run_params(get_scenario(task.scenario), Candidate(task.seed, task.dgb, task.rs),
                              Budget(task.budget_seconds, task.budget_iterations, task.budget_clock))
    # Whether it is saved, not its numbers (the tables verify those): no replay of older sidecars here.
    return "todo" if saved_result(task.stem, wanted, replay=False, verify=False) is None else "done"


def run_task(task: Task) -> dict:
    """Plan one candidate (or load it when it is already saved) and save it compact; its summary row."""
    from ditree_gym.planners.proposer import proposer_factory

    _, factory = proposer_factory(task.proposer)
    result = plan_candidate(get_scenario(task.scenario), Candidate(task.seed, task.dgb, task.rs),
                            Budget(task.budget_seconds, task.budget_iterations, task.budget_clock), factory, agent=task.agent,
                            proposer_name=task.proposer, edge_steps=task.edge_steps, batch=task.batch,
                            stem=task.stem, compact=True)
    return dict(result.summary(), label=task.label, scenario=task.scenario, worker=os.getpid())


def _worker_init() -> None:
    # One torch thread per worker (the workers are the parallelism); the parent alone handles Ctrl-C.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    torch.set_num_threads(1)


#: How many times a local pool whose worker died (SIGKILL, the out-of-memory killer) is replaced by a
#: fresh one that plans the candidates it lost. A candidate that kills its worker every time is
#: then named in a StudyError instead of being tried without end.
POOL_RESTARTS = 2


def max_workers() -> int:
    """The most ``workers`` a study runs on this machine: one per CPU (``os.cpu_count()``).

    More would not plan faster: each candidate's budget is its own process's CPU time by default,
    so planning side by side beyond one per core only stretches every candidate's wall time (and
    on the wall clock changes its result)."""
    return os.cpu_count() or 1


def _stop_workers(pool) -> None:
    """Terminate a ProcessPoolExecutor's worker processes now (``shutdown`` alone waits for the running tasks)."""
    terminate = getattr(pool, "terminate_workers", None)  # Python 3.14+
    if terminate is not None:
        terminate()
        return
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        if proc.is_alive():
            proc.terminate()


def run_local(tasks: list[Task], workers: int):
    """Yield each task's summary as it finishes, on ``workers`` processes (in this process when 1).

    No pool is started when there is nothing to plan. A worker that dies (killed, out of memory)
    breaks its pool and loses the candidates in flight; they are planned again in a fresh pool, at
    most :data:`POOL_RESTARTS` times, and then named in a :class:`StudyError` (every finished
    candidate is saved by then: a rerun resumes).
    """
    if not tasks:
        return
    if workers == 1:
        import torch

        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # as a worker would; the caller's setting comes back afterwards
        try:
            for t in tasks:
                yield run_task(t)
        finally:
            torch.set_num_threads(threads)
        return
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    # A ProcessPoolExecutor, not multiprocessing.Pool: Pool replaces a worker killed mid-task but
    # never reports its task, so the study waited for it forever; the executor fails the lost tasks.
    left, deaths = list(tasks), 0
    while left:
        pool = ProcessPoolExecutor(min(workers, len(left)), mp_context=mp.get_context("spawn"),
                                   initializer=_worker_init)
        lost = set()
        try:
            futures = {pool.submit(run_task, t): t for t in left}
            pending = set(futures)
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    err = fut.exception()
                    if isinstance(err, BrokenProcessPool):
                        lost.add(futures[fut])
                    elif err is not None:
                        raise err
                    else:
                        yield fut.result()
        except BaseException:
            _stop_workers(pool)  # candidates in flight are lost; every finished one is already saved
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        left = [t for t in left if t in lost]
        if left:
            deaths += 1
            names = ", ".join(f"{t.scenario}/{t.label}" for t in left)
            if deaths > POOL_RESTARTS:
                raise StudyError(f"a planning worker died (killed, or out of memory?) {deaths} times; {len(left)} "
                                 f"candidate(s) not planned: {names}. Every finished candidate is saved: rerun to "
                                 f"plan the rest (with fewer --workers if memory ran out)")
            warnings.warn(f"a planning worker died (killed, or out of memory?), which stops its pool; planning the "
                          f"{len(left)} candidate(s) not finished in a fresh pool: {names}", RuntimeWarning,
                          stacklevel=2)


#: The client preface of HTTP/2 (RFC 9113 3.4), then an empty SETTINGS frame: what a gRPC client
#: (Ray's driver, talking to the cluster's GCS or Ray Client server) sends first on a connection.
_HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])
_HTTP2_SETTINGS = 4


def _grpc_answer(host: str, port: int, timeout: float) -> str | None:
    """None when ``host:port`` answers an HTTP/2 (gRPC) handshake as a gRPC server does; else what it did.

    A Ray cluster's GCS (and Ray Client server) is a gRPC server: its first frame is SETTINGS. Any
    other service (an HTTP/1 server, a database, a socket that reads and says nothing) is told
    apart within ``timeout`` s; ``ray.init`` would keep retrying it for many minutes.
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


def check_ray(address: str | None, timeout: float = 5.0) -> None:
    """Ray importable and, with ``address``, a gRPC server there (as a Ray cluster is); else a StudyError.

    Checked before anything is planned or written, within a few times ``timeout`` s: ``ray.init``
    keeps retrying an address where nothing answers for many minutes (20 tries of ~40 s each in
    Ray 2.x) before it fails, and retries one where another service listens without end (a
    socket that accepts but speaks no gRPC). With ``RAY_USE_TLS`` set the cluster expects a TLS
    handshake first: only that something listens is checked then.
    """
    try:
        import ray.util
    except ImportError:
        raise StudyError("the ray backend needs Ray: pip install 'ditree-gym[distributed]'") from None
    if not address or address in ("auto", "local"):
        return
    host, sep, port = address.split("://", 1)[-1].rpartition(":")
    host = host.strip("[]")
    if not (sep and host and port.isdigit()):
        raise StudyError(f"bad Ray address {address!r}: expected host:port (or ray://host:port, auto)")
    hosts = [host]
    if host in ("localhost", "127.0.0.1", "::1"):  # Ray itself connects to this node's address instead
        hosts.append(ray.util.get_node_ip_address())
    tls = os.environ.get("RAY_USE_TLS", "0").lower() in ("1", "true")
    other = None  # (host, what it did) of a service there that is no gRPC server
    for h in hosts:
        try:
            socket.create_connection((h, int(port)), timeout=timeout).close()
        except OSError as err:
            reason = err.strerror or type(err).__name__
            continue
        why = None if tls else _grpc_answer(h, int(port), timeout)
        if why is None:
            return
        other = other or (h, why)
    if other is not None:
        raise StudyError(f"no Ray cluster at {address!r}: something listens at {other[0]} port {port}, but {other[1]}; "
                         f"a Ray cluster's address is its head node's GCS port (6379 unless `ray start --head --port` "
                         f"set another; `ray status` prints it), or ray://host:port of its Ray Client server: fix "
                         f"--address")
    raise StudyError(f"cannot reach the Ray cluster at {address!r}: nothing answers at {' or '.join(hosts)} "
                     f"port {port} ({reason}); start it (ray start --head) or fix --address")


def run_ray(tasks: list[Task], workers: int, address: str | None):
    """Yield each task's summary as it finishes, as Ray tasks (``address``: a running cluster, else a local instance)."""
    try:
        import ray
    except ImportError:
        raise StudyError("the ray backend needs Ray: pip install 'ditree-gym[distributed]'") from None
    if not tasks:
        return  # nothing to plan: no Ray instance started or joined
    started_here = not ray.is_initialized()
    if started_here:
        on_term = signal.getsignal(signal.SIGTERM)
        try:
            if address:
                ray.init(address=address, log_to_driver=False)
            else:
                ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        except Exception as err:  # Ray raises ConnectionError, RuntimeError, ... for an unreachable address
            raise StudyError(f"cannot reach the Ray cluster at {address!r}: {type(err).__name__}: {err}") from None
        finally:
            # ray.init makes SIGTERM sys.exit(15); keep the caller's handler (the CLI's: stop like Ctrl-C).
            if on_term is not None and threading.current_thread() is threading.main_thread():
                signal.signal(signal.SIGTERM, on_term)
    remote = ray.remote(num_cpus=1)(_ray_task)
    pending = [remote.remote(t) for t in tasks]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    except BaseException:
        # A session started here is shut down below, which ends its tasks (a local instance whole; on
        # a cluster, this job's workers); cancelling a dying local instance's tasks first can crash
        # Ray's task manager. A caller's session stays up: stop this study's tasks in it.
        if not started_here:
            for ref in pending:
                ray.cancel(ref, force=True)
        raise
    finally:
        if started_here:
            ray.shutdown()


def _ray_task(task: Task) -> dict:
    import torch

    torch.set_num_threads(1)
    return run_task(task)


def plan_study(study: str, out, *, scenarios: Iterable[str] | None = None, budget: float | None = None,
               iterations: int | None = None, clock: str = "cpu", workers: int = 1, backend: str = "local",
               address: str | None = None, progress: bool | None = None, log=None) -> dict:
    """Plan every missing candidate of ``study`` (``"factorial"`` or ``"rs"``) into ``<out>/<study>``.

    ``budget`` (seconds) / ``iterations`` per candidate (default: the preset's, 120 s factorial,
    500 s RS, as the paper), the seconds counted on ``clock`` (``"cpu"``, default: the planning
    process's CPU time, so that candidates planned side by side, or beside other work, each get the
    compute of an idle core; ``"wall"``: elapsed time); ``workers`` processes (or Ray CPUs); ``backend`` ``"local"`` or
    ``"ray"`` (``address``: an existing cluster). Everything is checked before the first candidate
    starts. Returns ``{"folder", "planned", "reused", "interrupted"}``; each finished candidate is
    also appended to ``<out>/<study>/progress.jsonl`` (time, label, status, length, wall time).
    """
    from tqdm.auto import tqdm

    if backend not in BACKENDS:
        raise StudyError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise StudyError(f"workers must be a positive integer, got {workers!r}")
    if workers > max_workers() and not (backend == "ray" and address):  # a cluster's CPUs are its own
        raise StudyError(f"workers={workers} is more than this machine's {max_workers()} CPUs (os.cpu_count()); "
                         f"planning side by side beyond one per core only slows every candidate: use at most "
                         f"{max_workers()}")
    if backend == "local" and address:
        raise StudyError("a Ray address is only used with --backend ray")
    if backend == "ray":
        check_ray(address)
    sc = resolve_scenarios(scenarios)
    agent = study_agent(study, budget, iterations)
    preset = agent._budget(None, None)
    try:
        plan_budget = Budget(preset.seconds, preset.iterations, clock)
    except ValueError as err:
        raise StudyError(str(err)) from None
    folder = open_study_folder(out, study, agent, plan_budget)
    tasks = study_tasks(study, agent, plan_budget, sc, folder)
    for s in sc:
        check_out_folder(folder / s.name)
        remove_temp_files(folder / s.name)
    todo = [t for t in tasks if task_state(t, agent) == "todo"]
    show = progress
    reused, planned, interrupted = len(tasks) - len(todo), 0, False
    stream = run_ray(todo, workers, address) if backend == "ray" else run_local(todo, workers)
    bar = tqdm(total=len(tasks), initial=reused, desc=f"study {study}", unit="cand",
               disable=(None if show is None else not show), smoothing=0.05)
    log_path = folder / "progress.jsonl"
    try:
        for row in stream:
            planned += 1
            bar.update(1)
            bar.set_postfix_str(f"{row['scenario']} {row['label']} {row['status']}")
            line = {"time": time.strftime("%Y-%m-%dT%H:%M:%S"), "scenario": row["scenario"], "label": row["label"],
                    "status": row["status"], "length": row["length"], "wall_time": round(row["wall_time"], 2)}
            with open(log_path, "a") as fh:  # a log of progress, not a result: appended, not atomic
                fh.write(json.dumps(json_safe(line)) + "\n")
            if log is not None:
                log(line)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        stream.close()  # now, not at garbage collection: stops the pool / cancels the Ray tasks in flight
        bar.close()
    return {"folder": str(folder), "planned": planned, "reused": reused, "total": len(tasks), "interrupted": interrupted}
