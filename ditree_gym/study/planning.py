"""Planning a study's candidates: every (scenario, seed, DGB, RS) run, resumable, on the one runner.

A study folder (``<out>/<study>/``, a planned study of :mod:`~ditree_gym.study.catalogue`) holds
``study.json`` (what the study is: its agent preset, candidates, budget, proposer identity; a rerun
with other settings is refused before anything is planned) and one sub-folder per scenario with each candidate's compact result
(``<label>.npz`` + ``<label>.json``: actions and the summary, no state snapshots;
:meth:`~ditree_gym.planners.results.PlanResult.product`). A candidate is done when its files load
and are the same run (identity: problem fingerprint, proposer and checkpoint hash, seed, DGB, RS,
budget and its clock; :func:`~ditree_gym.agents.registry.reuse_plan`); a damaged one is named in a
warning and planned again; nothing finished is planned twice.

Each candidate is a job of :mod:`ditree_gym.runner` (key ``<scenario>/<label>``, the job function
:func:`~ditree_gym.agents.registry.plan_job`): a worker plans it and returns its arrays and sidecar,
and the driver alone writes the study folder, so a Ray cluster needs no shared storage and every
backend (``local`` processes or ``ray``; see :mod:`ditree_gym.runner`) writes the same bytes. A
study killed at any moment (Ctrl-C, SIGTERM, SIGKILL, a machine change) loses at most the
candidates in flight. The learned sampler's checkpoint is the installed package's (its hash is part
of every run's identity), so every node needs the same package installed.

A study plans one robot (``robot=``, ``ditree-gym study --robot``: the Ant by default, whose
manifest records none, as the committed study's; the car's records its identity): a folder of one
robot is refused to a study of another, so one folder never mixes the two.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from ditree_gym import runner, store
from ditree_gym._io import check_out_folder, json_safe, read_json_object
from ditree_gym.agents import Agent, make_agent
from ditree_gym.agents.registry import plan_job_of, reuse_plan
from ditree_gym.budget import DEFAULT_CLOCK, Budget, resolve_budget
from ditree_gym.envs.scenarios import Scenario, get_scenario, load_scenarios
from ditree_gym.runner import BACKENDS, Job  # noqa: F401  (BACKENDS: what --backend accepts)
from ditree_gym.store import Stem
from ditree_gym.study.catalogue import MANIFEST, PLANNED_STUDIES


class StudyError(runner.RunnerError):
    """A study that cannot run as asked (bad settings, a folder of another study, an unreachable cluster)."""


def study_agent(study: str, robot=None) -> Agent:
    """The agent whose preset defines ``study``'s candidates (a planned study of the catalogue,
    :data:`~ditree_gym.study.catalogue.PLANNED_STUDIES`; its budget: the preset's), planning ``robot``
    (a :class:`~ditree_gym.robots.base.RobotSpec`, a name or a manifest's ``robot``; None: the Ant)."""
    if study not in PLANNED_STUDIES:
        raise StudyError(f"unknown planned study {study!r}; known: {', '.join(PLANNED_STUDIES)}")
    try:
        return make_agent(PLANNED_STUDIES[study], progress=False, robot=robot)
    except (KeyError, TypeError, ValueError) as err:
        raise StudyError(f"study {study!r}: {err.args[0] if err.args else err}") from None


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
    """What makes a study folder this study: the preset's candidates, budget, proposer identity, edges,
    and the robot (its identity; the Ant's records none: the committed manifests are its own)."""
    from ditree_gym.planners.proposer import ProposerUnavailable

    from ditree_gym.robots.base import robot_spec

    try:
        probe = agent.run_params(next(iter(load_scenarios().values())), agent.candidates()[0], budget)
    except ProposerUnavailable as err:  # another robot's learned sampler not installed: named as the study's
        if agent.robot == robot_spec():
            raise  # the Ant's, as it always was
        raise StudyError(f"study {study!r} plans the {agent.robot.name} with its preset's proposer "
                         f"{agent.proposer_name!r}, which cannot be built here: {err.args[0] if err.args else err}") from None
    return json_safe({"study": study, "agent": agent.name, "candidates": [c.label for c in agent.candidates()],
                      "budget": budget.as_dict(), "proposer": agent.proposer_name,
                      "proposer_identity": {k: v for k, v in probe["proposer_identity"].items() if k != "rs"},
                      "edge_steps": agent.edge_steps, "batch": agent.batch,
                      "env_revision": probe.get("env_revision"),  # the Ant's environment's (a car run records none)
                      **({"robot": probe["robot"]} if "robot" in probe else {})})


def open_study_folder(out, study: str, agent: Agent, budget: Budget) -> Path:
    """``<out>/<study>`` checked and claimed: a folder of another study, robot, budget or sampler is refused."""
    from ditree_gym.study.analysis import check_robot

    wanted = manifest(study, agent, budget)  # before the folder is made: a study that cannot plan leaves none
    folder = check_out_folder(check_out_folder(out) / study)
    path = folder / MANIFEST
    if path.is_file():
        try:
            saved = store.sealed(read_json_object(path, "study manifest"), path, "study manifest")
        except ValueError as err:
            raise StudyError(f"{err}; restore it or remove it to adopt the folder") from None
        try:
            check_robot(saved, path, agent.robot)
        except ValueError as err:
            raise StudyError(str(err)) from None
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
        store.write(Stem.of(path), None, wanted)  # sealed: its checksum shows an edit of the budget it pins
    return folder


def study_jobs(agent: Agent, budget: Budget, scenarios: list[Scenario]) -> list[Job]:
    """Every candidate of the study on ``scenarios`` as a plan job (key ``<scenario>/<label>``), scenario-major."""
    return [plan_job_of(agent, sc, c, budget, f"{sc.name}/{c.label}") for sc in scenarios for c in agent.candidates()]


def progress_line(job: Job, sidecar: dict) -> dict:
    """The fields of a candidate's ``progress.jsonl`` line (and of the bar) beside the runner's own."""
    scenario, label = job.key.split("/", 1)
    return {"scenario": scenario, "label": label, "status": sidecar["status"], "length": sidecar["length"],
            "wall_time": round(sidecar["wall_time"], 2)}


def plan_study(study: str, out, *, scenarios: Iterable[str] | None = None, budget: float | None = None,
               iterations: int | None = None, clock: str = DEFAULT_CLOCK, workers: int = 1, backend: str = "local",
               address: str | None = None, progress: bool | None = None, log=None, robot=None) -> dict:
    """Plan every missing candidate of ``study`` (``"factorial"`` or ``"rs"``) for ``robot`` (a name or
    a :class:`~ditree_gym.robots.base.RobotSpec`; None: the Ant) into ``<out>/<study>``.

    ``budget`` (seconds) / ``iterations`` per candidate (default: the preset's, 120 s factorial,
    500 s RS, as the paper), the seconds counted on ``clock`` (``"cpu"``, default: the planning
    process's CPU time, so that candidates planned side by side, or beside other work, each get the
    compute of an idle core; ``"wall"``: elapsed time); ``workers`` processes (or Ray CPUs);
    ``backend`` ``"local"`` or ``"ray"`` (``address``: an existing cluster). Everything is checked
    before the first candidate starts. Returns ``{"folder", "planned", "reused", "total",
    "interrupted"}``; each finished candidate is also appended to ``<out>/<study>/progress.jsonl``
    (the runner's time, key, wall seconds, worker, host, and scenario, label, status, length, wall
    time) and passed to ``log``.
    """
    try:
        runner.check_settings([], workers, backend, address)
    except runner.RunnerError as err:
        raise StudyError(str(err)) from None
    sc = resolve_scenarios(scenarios)
    agent = study_agent(study, robot)
    try:  # the one budget of its candidates, by the rule of `plan` (budget.resolve_budget)
        plan_budget = resolve_budget(budget, iterations, clock, preset=agent.budget, who=f"study {study!r}")
    except ValueError as err:
        raise StudyError(str(err)) from None
    folder = open_study_folder(out, study, agent, plan_budget)
    jobs = study_jobs(agent, plan_budget, sc)

    def describe(job, sidecar):
        line = progress_line(job, sidecar)
        if log is not None:
            log(line)
        return line

    res = runner.run_all(jobs, folder, workers=workers, backend=backend, address=address, reuse=reuse_plan,
                         progress=progress, desc=f"study {study}", describe=describe)
    return {"folder": str(folder), "planned": res["made"], "reused": res["reused"], "total": res["total"],
            "interrupted": res["interrupted"]}
