"""From a study's planned candidates to the paper's tables: fusion, Tables I-III, ablation, homotopy.

Everything here reads the files :mod:`ditree_gym.study.planning` wrote (``<root>/<study>/<Scenario>/``)
and plans nothing; which pools there are, and where, is :mod:`ditree_gym.study.catalogue`'s. Per scenario:

* **pools.** The successful candidates of the factorial study (Table I), of its seed-only and
  DGB-only subsets (the ablation: the *same* files, no replanning) and of the RS sweep (Table II).
* **fusion.** :func:`~ditree_gym.hybrid.hybridize` (the paper's H-Graph, delta = 0.12) on each
  pool, with the pool's reference run (seed 42, DGB 0.85; RS 0.5 in the RS study) as baseline. The
  fused result is saved compact beside the candidates (``hgraph*.npz/json``: actions, xy, every
  statistic) with the checksums of the candidate files it fused, so a rerun reuses it only while
  its inputs are unchanged; loading it replays its actions from the start in a fresh environment.
  The committed study keeps only the sidecars (the numbers) of fused results; their arrays are
  git-ignored and made again here when absent (a few minutes for the whole study).
* **rows.** Best ind., Pool mean, Baseline len, H-Graph and the three gains as the paper defines
  them, beside the paper's numbers and the geodesic lower bound, plus what the paper lacks
  (successes, H-Graph / bound, bridges found / verified / rejected, hybridization time, the raw
  fused length before the never-worse fallback).

A study folder holds one robot's runs (its ``study.json`` names it; none: the Ant, as the committed
study's): each pool is read in the scenario as that robot planned it (the car's at 1 m cells), its
geodesic bound at the robot's collision radius and its fusion with the robot at the maze's scale
(the Ant's numbers exactly as before), and a folder read as another robot's is refused.

Definitions that the paper leaves open are stated where they are computed (and in
``docs/reproduction.md``): straightness = executed length / straight-line start-to-goal-centre
distance; h-signatures over 4-connected free-standing wall components, rays in +x from one
interior cell centre, paths closed to the goal cell centre (:mod:`ditree_gym.metrics`).
"""

from __future__ import annotations

import csv
import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ditree_gym import store
from ditree_gym._io import atomic_path, check_out_folder, json_safe, read_json_object, write_csv, write_json, write_text
from ditree_gym.envs.scenarios import Scenario, get_scenario, load_scenarios
from ditree_gym.hybrid.result import gain_pct
from ditree_gym.metrics import frechet_spread, h_signature, homotopy_classes, obstacle_anchors
from ditree_gym.agents import RunSpec, make_agent
from ditree_gym.planners.results import PlanResult, ResultLoadError
from ditree_gym.robots.base import Robot, robot_spec
from ditree_gym.store import Stem
from ditree_gym.study.catalogue import MANIFEST, PLANNED_STUDIES, POOLS, STUDIES

#: The paper's tables as CSV (printed in ``docs/paper.md``), shipped with the package.
PAPER_DIR = Path(__file__).resolve().parent / "paper"

@dataclass
class PoolData:
    """One scenario's pool: every candidate's summary (loaded without states), in preset order.
    ``scenario``: as the study's robot planned it; ``robot``: that live robot (its radii, its spec)."""

    scenario: Scenario
    labels: list[str]
    reference: str | None
    folder: Path
    robot: Robot | None = None
    results: dict = field(default_factory=dict)  # label -> PlanResult (replayed) of the verified files present
    sha256: dict = field(default_factory=dict)  # label -> SHA-256 of that result's npz, as read and verified

    @property
    def complete(self) -> bool:
        return all(label in self.results for label in self.labels)

    @property
    def successes(self) -> list[PlanResult]:
        return [self.results[l] for l in self.labels if l in self.results and self.results[l].success]

    def inputs(self) -> dict:
        """label -> SHA-256 of the successful candidates' array files (what a fused result was made from)."""
        return {c.label: self.sha256[c.label] for c in self.successes}


_LOADED: dict = {}


def _load(stem: Path, scenario: Scenario) -> tuple[PlanResult, str]:
    """The candidate saved at ``stem`` (read and verified once, :func:`ditree_gym.store.read`) with its
    replay (:meth:`PlanResult.from_saved`), and its npz's SHA-256; cached per file content: the tables
    read each candidate several times, and a replay (0.3 to 3 s) is only needed once.

    Always replayed: every length a table shows is the replay's, from actions whose checksum
    matches, never a sidecar's number; a candidate whose summary disagrees with its replay is refused."""
    saved = store.read(stem, "result", ResultLoadError)
    # The sidecar as read, its checksum entry included: an edit of that entry alone is another file.
    key = (str(stem), saved.sha256, json.dumps(saved.sidecar, sort_keys=True))
    if key not in _LOADED:
        _LOADED[key] = PlanResult.from_saved(saved, scenario=scenario, replay=True)
    return _LOADED[key], saved.sha256


# ----- what the study folder says it is ---------------------------------------------------------------

class StudyFolderError(ValueError):
    """A folder that is not the study it is read as (no or a damaged ``study.json``, another study)."""



def check_robot(manifest: dict, path, robot) -> None:
    """A :class:`StudyFolderError` when the study ``manifest`` (read from ``path``) was planned for another
    robot than ``robot`` (a name or spec; None: any): its ``robot`` entry, none for the Ant."""
    if robot is None:
        return
    asked = robot_spec(robot)
    try:
        planned = robot_spec(manifest.get("robot"))
    except (KeyError, TypeError, ValueError) as err:
        raise StudyFolderError(f"{path}: planned for a robot unknown here ({err})") from None
    if planned != asked:
        raise StudyFolderError(f"{path} is a study planned for the {planned.name}, read here as the {asked.name}'s: "
                               f"a study folder holds one robot's runs (give --robot {planned.name}, or the "
                               f"{asked.name}'s own study folder)")


def study_robot(manifests: dict):
    """The :class:`~ditree_gym.robots.base.RobotSpec` the ``manifests`` (study name -> its ``study.json``,
    read from one study root) were planned for; a :class:`StudyFolderError` when they name different robots."""
    specs = {study: robot_spec(m.get("robot")) for study, m in manifests.items()}
    if len(set(specs.values())) > 1:
        raise StudyFolderError("the studies of one folder were planned for different robots ("
                               + ", ".join(f"{st}: the {spec.name}" for st, spec in specs.items())
                               + "): their tables cannot be read together")
    return next(iter(specs.values()), robot_spec())


def read_manifest(root, study: str, robot=None) -> dict:
    """The ``study.json`` of ``<root>/<study>`` (what :mod:`~ditree_gym.study.planning` planned: candidates,
    budget, proposer identity, edges, robot), checked, and with ``robot`` (a name or spec) checked to be
    the robot it was planned for (:func:`check_robot`); a :class:`StudyFolderError` naming it otherwise."""
    folder = Path(root) / study
    path = folder / MANIFEST
    if not path.is_file():
        if (Path(root) / MANIFEST).is_file():
            raise StudyFolderError(f"{root} is one study's own folder (it holds {MANIFEST}); give the folder that holds "
                                   f"{'/ and '.join(PLANNED_STUDIES)}/, here {Path(root).resolve().parent}")
        raise StudyFolderError(f"{root} is not a study folder: it has no {study}/{MANIFEST} (give the folder that "
                               f"`ditree-gym study --out` planned into, e.g. results/study)")
    try:
        m = store.sealed(read_json_object(path, "study manifest"), path, "study manifest")
    except ValueError as err:
        raise StudyFolderError(f"{err}; restore it from the study's copy") from None
    budget = m.get("budget")
    ok = (m.get("study") == study and isinstance(m.get("candidates"), list) and isinstance(budget, dict)
          and {"seconds", "iterations", "clock"} <= set(budget) and isinstance(m.get("proposer_identity"), dict)
          and all(k in m for k in ("proposer", "edge_steps", "batch", "env_revision")))
    if not ok:
        raise StudyFolderError(f"{path}: damaged study manifest, or not the {study!r} study's (study "
                               f"{m.get('study')!r}); restore it from the study's copy")
    check_robot(m, path, robot)
    return m


def manifest_mismatch(manifest: dict, result: PlanResult, scenario: Scenario, label: str) -> list[str]:
    """How a saved candidate differs from the run its study's ``study.json`` says it is (budget and its
    clock, proposer and its identity, edges, env revision, problem, label); empty when it is that run."""
    p, budget = result.params, manifest["budget"]
    wanted = {"budget_seconds": budget["seconds"], "budget_iterations": budget["iterations"],
              "budget_clock": budget["clock"], "proposer": manifest["proposer"], "edge_steps": manifest["edge_steps"],
              "batch": manifest["batch"], "env_revision": manifest["env_revision"], "scenario": scenario.name}
    differ = [f"{k} {p.get(k)!r}, study {v!r}" for k, v in wanted.items() if p.get(k) != v]
    # study.json holds the identity of its first candidate: an entry that only some RS values use (the
    # warm start's steering hash, absent at RS 1) is compared where both record it; name and checkpoint always.
    identity, study_identity = {k: v for k, v in (p.get("proposer_identity") or {}).items() if k != "rs"}, manifest["proposer_identity"]
    shared = (set(identity) & set(study_identity)) | {"name", "checkpoint"}
    if any(identity.get(k) != study_identity.get(k) for k in shared):
        differ.append(f"proposer identity {identity!r}, study {study_identity!r}")
    if (p.get("problem") or {}).get("fingerprint") != scenario.fingerprint:
        differ.append(f"planned on another problem than {scenario.name} (fingerprint differs)")
    try:
        own = result.label
    except (KeyError, TypeError, ValueError):
        own = None
    if own != label:
        differ.append(f"it is run {own!r}, saved as {label!r}")
    return differ


def pool_labels(preset: str) -> tuple[list[str], str | None]:
    agent = make_agent(preset, progress=False)
    return [c.label for c in agent.candidates()], agent.reference()


def load_study_pool(root, pool: str, scenario: Scenario, *, replay: bool = False) -> PoolData:
    """The candidates of ``pool`` (a key of :data:`~ditree_gym.study.catalogue.POOLS`) on ``scenario`` that are saved under ``root``,
    each replayed (``replay`` is kept for callers: the states are always rebuilt, so every length is the
    replay's) and checked against ``study.json`` (budget, clock, proposer, edges, problem, label).
    A damaged file, a summary its replay contradicts, a lone npz and a candidate of another run are
    each named in a warning and left out (the pool is then incomplete, its row shows no numbers)."""
    study = POOLS[pool].study
    labels, reference = pool_labels(POOLS[pool].preset)
    manifest = read_manifest(root, study)
    robot = robot_spec(manifest.get("robot")).build(scenario)  # the study's robot: its problem of the scenario
    scenario = robot.scenario
    data = PoolData(scenario, labels, reference, Path(root) / study / scenario.name, robot)
    for label in labels:
        stem = Stem(data.folder / label)
        npz, js = stem.npz, stem.json
        if not js.is_file():
            if npz.is_file():
                warnings.warn(f"{npz} has no {js.name} beside it (an interrupted save); left out of the tables "
                              f"until it is planned again", stacklevel=2)
            continue
        try:
            loaded, sha = _load(stem.path, scenario)
        except ResultLoadError as err:
            warnings.warn(f"{err}; left out of the tables (remove its two files and rerun the study to plan it "
                          f"again)", stacklevel=2)
            continue
        differ = manifest_mismatch(manifest, loaded, scenario, label)
        if differ:
            warnings.warn(f"{js} is not a candidate of the study in {Path(root) / study} ({'; '.join(differ)}); left "
                          f"out of the tables (a pool mixes runs of one budget, clock and proposer only)", stacklevel=2)
            continue
        data.results[label], data.sha256[label] = loaded, sha
    return data


# ----- fusion -----------------------------------------------------------------------------------

def fused_path(root, pool: str, scenario: Scenario) -> Path:
    return Path(root) / POOLS[pool].study / scenario.name / POOLS[pool].fused


def fuse(root, pool: str, scenario: Scenario, *, data: PoolData | None = None, force: bool = False, into=None):
    """The H-Graph result of ``pool`` on ``scenario`` (a :class:`~ditree_gym.hybrid.HybridResult`), or None
    when the pool is incomplete or has no successful candidate. Reused from disk while its inputs are unchanged.

    A result fused here is saved under ``into`` (default ``root``) at ``<study>/<Scenario>/<fused name>``;
    one saved there or beside the candidates is reused, so with ``into`` the study folder is only read."""
    from ditree_gym.hybrid import HybridConfig, hybridize
    from ditree_gym.hybrid.core import made_with
    from ditree_gym.hybrid.result import saved_hybrid

    data = data or load_study_pool(root, pool, scenario)
    if not data.complete or not data.successes:
        return None
    scenario = data.scenario  # as the study's robot planned it
    stem = fused_path(root if into is None else into, pool, scenario)
    # The defaults at the maze's scale: HybridConfig() itself at the Ant's (the same made_with, so saved results are reused).
    inputs, config = data.inputs(), HybridConfig.for_scale(scenario.maze.scale)
    key = made_with(config)
    # Made from these candidates by the same code, config and MuJoCo: reused (verified; its candidates'
    # labels and lengths must be the replayed pool's, so a saved result of more candidates is not).
    identity = {"inputs": inputs, "made_with": key}
    stems = list(dict.fromkeys([stem, fused_path(root, pool, scenario)]))
    if not force:
        for saved in stems:
            done = saved_hybrid(saved, identity, scenario=scenario,
                                candidate_lengths={c.label: c.length for c in data.successes})
            if done is not None:
                return done
    previous, side = None, Stem(stem).json
    for saved in stems:  # read for the warning below only: a sidecar that is not reused is never trusted
        if Stem(saved).json.is_file():
            side = Stem(saved).json
            try:
                previous = read_json_object(side, "fused result")
            except ValueError:
                pass
            break
    # The candidates with their states, rebuilt by replay (and so verified) from the compact files.
    ref = data.results.get(data.reference)
    baseline = ref.length if ref is not None and ref.success else None
    result = hybridize(data.successes, scenario, config, baseline_length=baseline, robot=data.robot.spec)
    result.save(stem, compact=True, extra={"inputs": inputs, "pool": pool, "made_with": key})
    if previous is not None and not store.mismatch(identity, previous) and previous.get("length") != result.length:
        # The same candidates, code, config and MuJoCo gave another result before: an edited sidecar,
        # or fusion's numerics differ on this machine (docs/reproduction.md). The new one is shown.
        warnings.warn(f"{side}: its saved length {previous.get('length')!r} is not what fusing its candidates gives "
                      f"here ({result.length!r} units, {result.candidate_bridges} bridges found against the saved "
                      f"{previous.get('candidate_bridges')!r}); the table shows the fused one", stacklevel=2)
    return result


# ----- rows ---------------------------------------------------------------------------------------

def _r(x, nd=2):
    return None if x is None or (isinstance(x, float) and not math.isfinite(x)) else round(float(x), nd)


def pool_row(root, pool: str, scenario: Scenario, *, fuse_now: bool = True, figure_dir=None, fused_into=None) -> dict:
    """One row of Table I / II / the ablation for ``scenario`` (see the module docstring); with
    ``figure_dir``, the pool's figure (candidates, fused path, bridges) is drawn there too; a pool fused
    here is saved under ``fused_into`` (default ``root``, :func:`fuse`)."""
    min_successes = POOLS[pool].min_successes
    data = load_study_pool(root, pool, scenario)
    scenario, robot = data.scenario, data.robot  # as the study's robot planned it
    ok = data.successes
    lengths = np.array([c.length for c in ok], dtype=float)
    bound = scenario.geodesic_lower_bound(robot.collision_radius)  # the Ant's: the default, to the bit
    ref = data.results.get(data.reference)
    row = {"env_name": scenario.name, "complete": data.complete, "candidates": len(data.labels),
           "planned": len(data.results), "successes": len(ok), "pool_formed": data.complete and len(ok) >= min_successes,
           "geodesic_bound": _r(bound)}
    baseline = ref.length if ref is not None and ref.success else None
    row.update(best_ind=None, pool_mean=None, baseline_len=None, hgraph=None, vs_best_pct=None,
               vs_pool_mean_pct=None, vs_baseline_pct=None)
    if row["pool_formed"]:
        best, mean = float(lengths.min()), float(lengths.mean())
        row.update(best_ind=_r(best), pool_mean=_r(mean), baseline_len=_r(baseline))
        res = fuse(root, pool, scenario, data=data, into=fused_into) if fuse_now else None
        if res is not None:
            row.update(hgraph=_r(res.length), vs_best_pct=_r(gain_pct(best, res.length)),
                       vs_pool_mean_pct=_r(gain_pct(mean, res.length)), vs_baseline_pct=_r(gain_pct(baseline, res.length)),
                       hgraph_over_bound=_r(res.length / bound, 4), best_over_bound=_r(best / bound, 4),
                       fused_length=_r(res.fused_length), fused_vs_best_pct=_r(gain_pct(best, res.fused_length)),
                       fallback=bool(res.fallback), fallback_reason=res.fallback_reason or None,
                       bridges_found=int(res.candidate_bridges), bridges_verified=int(res.bridges_verified),
                       bridges_rejected=int(res.bridges_rejected), hybrid_time_s=_r(res.time_s),
                       replay_time_s=_r(res.replay_time_s), fused_states=int(res.n_states))
            if figure_dir is not None:
                from ditree_gym.study.figures import pool_figure

                pool_figure(scenario, res, ok, f"H-Graph ({pool})", Path(figure_dir) / f"{pool}-{scenario.name}.png",
                            success_radius=robot.success_radius)
    row["reference"] = data.reference
    row["reference_success"] = None if ref is None else bool(ref.success)
    return row


def paper_table(name: str) -> dict:
    """``{env_name: row}`` of the paper's ``<name>.csv`` (values as floats, blanks as None)."""
    with open(PAPER_DIR / f"{name}.csv", newline="") as fh:
        return {r["env_name"]: {k: (float(v) if v not in ("", None) else None) for k, v in r.items() if k != "env_name"}
                for r in csv.DictReader(fh)}


def mean_or_none(values) -> float | None:
    v = [x for x in values if x is not None]
    return float(np.mean(v)) if v else None


def summarise(rows: list[dict]) -> dict:
    """The paper's Average row: gains averaged over the rows where each is defined, and pool counts."""
    formed = [r for r in rows if r["pool_formed"] and r.get("hgraph") is not None]
    gains = [r["vs_best_pct"] for r in formed]
    return {"pools_formed": len(formed), "pools_with_2": sum(r["successes"] >= 2 and r["complete"] for r in rows),
            "pools_with_1": sum(r["successes"] >= 1 and r["complete"] for r in rows), "rows": len(rows),
            "complete_rows": sum(r["complete"] for r in rows),
            "vs_best_pct": _r(mean_or_none(gains)), "vs_best_min": _r(min(gains)) if gains else None,
            "vs_best_max": _r(max(gains)) if gains else None,
            "vs_pool_mean_pct": _r(mean_or_none(r["vs_pool_mean_pct"] for r in formed)),
            "vs_baseline_pct": _r(mean_or_none(r["vs_baseline_pct"] for r in formed)),
            "baseline_rows": sum(r["vs_baseline_pct"] is not None for r in formed),
            "hgraph_over_bound": _r(mean_or_none(r.get("hgraph_over_bound") for r in formed), 4),
            "best_over_bound": _r(mean_or_none(r.get("best_over_bound") for r in formed), 4),
            "fused_vs_best_pct": _r(mean_or_none(r.get("fused_vs_best_pct") for r in formed)),
            "pool_mean_over_best": _r(mean_or_none(r["pool_mean"] / r["best_ind"] for r in formed), 4),
            "gain_vs_slack": slack_correlation(formed)}


def slack_correlation(rows: list[dict]) -> dict:
    """Pearson r (and p) of the gain vs Best over the best candidate's slack above the geodesic bound
    (Best ind. / bound - 1) across ``rows``: how much of H-Graph's gain the room its pool leaves explains."""
    from scipy.stats import pearsonr

    pts = [(r["best_over_bound"] - 1.0, r["vs_best_pct"]) for r in rows
           if r.get("best_over_bound") is not None and r.get("vs_best_pct") is not None]
    if len(pts) < 3 or np.ptp([p[0] for p in pts]) == 0 or np.ptp([p[1] for p in pts]) == 0:
        return {"pools": len(pts), "r": None, "p_value": None}
    res = pearsonr(*np.array(pts).T)
    return {"pools": len(pts), "r": _r(res.statistic, 3), "p_value": _r(res.pvalue, 6)}


# ----- Table III and homotopy -----------------------------------------------------------------------

def straightness_rows(root, scenarios: list[Scenario]) -> list[dict]:
    """Table III: executed length / straight-line distance (start to goal cell centre) of every
    successful RS candidate, per scenario and RS; whether the highest successful RS is the straightest."""
    rows = []
    for sc in scenarios:
        data = load_study_pool(root, "rs", sc)
        by_rs = {c.params["rs"]: c.length / data.scenario.straight_line_distance for c in data.successes}
        row = {"env_name": sc.name, "complete": data.complete}
        for label in data.labels:
            rs = float(label.rsplit("-rs", 1)[1])
            row[f"rs_{rs:.2f}"] = _r(by_rs.get(rs))
        if len(by_rs) >= 2:
            row["highest_rs_straightest"] = bool(min(by_rs, key=by_rs.get) == max(by_rs))
        else:
            row["highest_rs_straightest"] = None
        rows.append(row)
    return rows


def homotopy_row(root, pool: str, scenario: Scenario, gain: float | None) -> dict | None:
    """Classes and within-class Fréchet spread of one pool (None without 2 successes)."""
    data = load_study_pool(root, pool, scenario, replay=True)
    scenario = data.scenario  # as the study's robot planned it
    ok = data.successes
    if not data.complete or len(ok) < 2:
        return None
    anchors = obstacle_anchors(scenario.maze)
    paths = [c.xy for c in ok]
    classes = homotopy_classes(paths, anchors, scenario.goal_xy)
    best = min(c.length for c in ok)
    spread = frechet_spread(paths, classes, best)
    sigs = {c.label: list(h_signature(c.xy, anchors, scenario.goal_xy)) for c in ok}
    return {"pool": pool, "env_name": scenario.name, "successes": len(ok), "obstacles": len(anchors),
            "classes": len(classes), "largest_class": max(len(c) for c in classes),
            "spread": _r(spread, 4), "gain_vs_best_pct": _r(gain), "signatures": sigs}


def correlation(rows: list[dict]) -> dict:
    """Pearson r of spread vs gain over the pools that have a class of size >= 2, and the linear fit."""
    from scipy.stats import pearsonr

    pts = [(r["spread"], r["gain_vs_best_pct"]) for r in rows if r["spread"] is not None and r["gain_vs_best_pct"] is not None]
    out = {"pools": len(pts), "r": None, "p_value": None, "slope": None, "intercept": None}
    if len(pts) >= 3:
        x, y = np.array(pts).T
        if np.ptp(x) > 0 and np.ptp(y) > 0:
            res = pearsonr(x, y)
            slope, intercept = np.polyfit(x, y, 1)
            out.update(r=_r(res.statistic, 3), p_value=_r(res.pvalue, 4), slope=_r(slope, 3), intercept=_r(intercept, 3))
    return out


# ----- files ----------------------------------------------------------------------------------------

def _fmt(x, pct=False, nd=1):
    if x is None:
        return "--"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(x)
    return f"{x:+.{nd}f}%" if pct else f"{x:.{nd}f}"


def markdown_table(headers: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def pool_markdown(rows: list[dict], paper: dict | None, summary: dict, paper_avg: dict) -> str:
    """Our columns beside the paper's, one line per scenario, then the averages. ``paper`` None: no
    paper columns at all (a robot the paper did not study: its numbers are the Ant's)."""
    ours = ["scenario", "solved", "Best ind.", "Pool mean", "Baseline", "H-Graph", "vs Best", "vs Pool", "vs Base"]
    theirs = ["paper: Best", "Pool", "Base", "H-Graph", "vs Best", "vs Pool", "vs Base"] if paper is not None else []
    head = ours + theirs + ["bound", "H-Graph / bound", "bridges found / verified / rejected", "time s", "raw fused",
                            "fallback"]
    out = []
    for r in rows:
        p = (paper or {}).get(r["env_name"], {})
        solved = f"{r['successes']}/{r['candidates']}" + ("" if r["complete"] else f" ({r['planned']} planned)")
        bridges = ("--" if r.get("bridges_found") is None
                   else f"{r['bridges_found']:,} / {r['bridges_verified']} / {r['bridges_rejected']}")
        theirs_row = [_fmt(p.get("best_ind")), _fmt(p.get("pool_mean")), _fmt(p.get("baseline_len")), _fmt(p.get("hgraph")),
                      _fmt(p.get("vs_best_pct"), True), _fmt(p.get("vs_pool_mean_pct"), True),
                      _fmt(p.get("vs_baseline_pct"), True)] if paper is not None else []
        out.append([r["env_name"], solved, _fmt(r["best_ind"]), _fmt(r["pool_mean"]), _fmt(r["baseline_len"]),
                    _fmt(r["hgraph"]), _fmt(r["vs_best_pct"], True), _fmt(r["vs_pool_mean_pct"], True),
                    _fmt(r["vs_baseline_pct"], True)] + theirs_row
                   + [_fmt(r["geodesic_bound"]), _fmt(r.get("hgraph_over_bound"), nd=3), bridges,
                      _fmt(r.get("hybrid_time_s")), _fmt(r.get("fused_length")),
                      "--" if r.get("fallback") is None else ("yes" if r["fallback"] else "no")])
    theirs_avg = ["", "", "", "", _fmt(paper_avg.get("vs_best"), True), _fmt(paper_avg.get("vs_pool"), True),
                  _fmt(paper_avg.get("vs_base"), True)] if paper is not None else []
    out.append(["**Average**", f"{summary['pools_formed']} pools", "", "", "", "", _fmt(summary["vs_best_pct"], True),
                _fmt(summary["vs_pool_mean_pct"], True), _fmt(summary["vs_baseline_pct"], True)] + theirs_avg
               + ["", _fmt(summary["hgraph_over_bound"], nd=3), "", "", "", ""])
    return markdown_table(head, out)


def paper_headline() -> dict:
    with open(PAPER_DIR / "headline.csv", newline="") as fh:
        return {r["figure"]: r["value"] for r in csv.DictReader(fh)}


def _paper_avg(prefix: str) -> dict:
    h = paper_headline()
    return {"vs_best": float(h[f"{prefix}_hgraph_vs_best_ind_mean_pct"]),
            "vs_pool": float(h[f"{prefix}_hgraph_vs_pool_mean_mean_pct"]),
            "vs_base": float(h[f"{prefix}_hgraph_vs_baseline_mean_pct"])}


def scenario_list(names=None) -> list[Scenario]:
    return list(load_scenarios().values()) if names is None else [get_scenario(n) for n in names]


def pool_table(root, pool: str, scenarios: list[Scenario], out: Path, fused_into=None, with_paper: bool = True) -> dict:
    """Rows, average, CSV and markdown of one pool kind (Table I, II or one ablation arm) into ``out``;
    pools fused here are saved under ``fused_into`` (default ``root``, :func:`fuse`). ``with_paper``:
    the paper's numbers beside ours (False for a robot the paper did not study)."""
    # One figure per pool of Tables I and II (the ablation's subsets are drawn in the factorial's).
    kind = POOLS[pool]
    figures = out / "figures" if kind.headline is not None else None
    rows = [pool_row(root, pool, sc, figure_dir=figures, fused_into=fused_into) for sc in scenarios]
    summary = summarise(rows)
    paper = paper_table(kind.paper) if with_paper else {}
    stem = kind.table
    columns = list(dict.fromkeys([k for r in rows for k in r]))
    merged = [dict(r, **{f"paper_{k}": v for k, v in paper.get(r["env_name"], {}).items()}) for r in rows]
    write_csv(out / f"{stem}.csv", merged, columns + [f"paper_{k}" for k in next(iter(paper.values()), {})])
    md = pool_markdown(rows, (paper if kind.headline is not None else {}) if with_paper else None, summary,
                       _paper_avg(kind.headline) if kind.headline is not None and with_paper else {})
    with atomic_path(out / f"{stem}.md") as tmp:
        tmp.write_text(md)
    write_json(out / f"{stem}.json", {"pool": pool, "summary": summary, "rows": rows})
    return {"rows": rows, "summary": summary, "markdown": md}


def baseline_success(root, scenarios: list[Scenario]) -> dict:
    """The baseline configuration's success over 15 scenarios x 3 seeds (42, 142, 242 at DGB 0.85,
    RS 1): factorial candidates, since our planner is deterministic under a seed."""
    tried = solved = 0
    for sc in scenarios:
        data = load_study_pool(root, "factorial", sc)
        for seed in (42, 142, 242):
            c = data.results.get(RunSpec(seed, 0.85, 1.0).label)
            if c is not None:
                tried += 1
                solved += bool(c.success)
    return {"attempts": tried, "successes": solved, "rate": _r(solved / tried, 3) if tried else None}


def ablation_markdown(arms: dict, factorial: dict | None, with_paper: bool = True) -> str:
    h = paper_headline()
    paper = {"seed-only": h["seed_only_pools_formed"], "dgb-only": h["dgb_only_pools_formed"]}
    gains = {"seed-only": "9.3% (1.8 to 19.0)", "dgb-only": "8.6% (2.6 to 22.7)", "factorial": "9.7% (-2.0 to 21.7)"}
    rows = []
    for arm, s in list(arms.items()) + ([("factorial", factorial)] if factorial else []):
        rng = "--" if s["vs_best_min"] is None else f"{s['vs_best_min']:+.1f} to {s['vs_best_max']:+.1f}"
        rows.append([arm, f"{s['pools_formed']}/{s['rows']}", _fmt(s["vs_best_pct"], True), rng]
                    + ([paper.get(arm, h["factorial_pools_formed"]), gains[arm]] if with_paper else []))
    return markdown_table(["pool", "pools formed (ours)", "mean gain vs best", "range"]
                          + (["paper: pools formed", "paper: mean gain (range)"] if with_paper else []), rows)


def straightness_markdown(rows: list[dict], summary: dict, with_paper: bool = True) -> str:
    paper = paper_table("table3_straightness") if with_paper else {}
    cols = [k for k in rows[0] if k.startswith("rs_")] if rows else []
    out = []
    for r in rows:
        p = paper.get(r["env_name"], {})
        out.append([r["env_name"]] + [_fmt(r[c], nd=2) for c in cols]
                   + ([_fmt(p.get(c), nd=2) for c in cols] if with_paper else []) + [_fmt(r["highest_rs_straightest"])])
    text = markdown_table(["scenario"] + [f"RS {c[3:]}" for c in cols]
                          + ([f"paper RS {c[3:]}" for c in cols] if with_paper else []) + ["highest RS straightest"], out)
    return text + (f"\nHighest successful RS is the straightest in {summary['highest_rs_straightest']} of "
                   f"{summary['comparable']} scenarios with two or more successful RS values"
                   + (" (paper: 6 of 8)" if with_paper else "") + ".\n")


def homotopy_markdown(rows: list[dict], corr: dict, paper_r: float | None) -> str:
    out = [[r["pool"], r["env_name"], r["successes"], r["obstacles"], r["classes"], r["largest_class"],
            _fmt(r["spread"], nd=4), _fmt(r["gain_vs_best_pct"], True)] for r in rows]
    text = markdown_table(["pool", "scenario", "successes", "free obstacles", "classes", "largest class",
                           "within-class spread", "gain vs best"], out)
    r = "n/a" if corr["r"] is None else f"{corr['r']:.2f}"
    return text + (f"\nPearson r (spread vs gain) = {r} over {corr['pools']} pools with a class of size >= 2"
                   + ("" if paper_r is None else f" (paper: {paper_r:.2f} over 17 pools)") + ".\n")


def study_timing(root, study: str, scenarios: list[Scenario]) -> dict:
    """Compute spent on a study's candidates: summed wall and CPU seconds of the saved runs (their
    own records, so restarts and idle time do not count), and how many are planned."""
    labels, _ = pool_labels(PLANNED_STUDIES[study])
    wall = cpu = 0.0
    n = 0
    for sc in scenarios:
        with warnings.catch_warnings():  # the pool tables have named the candidates left out already
            warnings.simplefilter("ignore")
            data = load_study_pool(root, study, sc)  # a planned study's pool bears its name: the whole study
        for c in data.results.values():
            n += 1
            wall += c.wall_time
            cpu += float(c.stats.get("cpu_time", 0.0))
    return {"planned": n, "of": len(labels) * len(scenarios), "sum_wall_s": _r(wall, 1), "sum_cpu_s": _r(cpu, 1)}


def write_tables(root, scenarios=None, out=None, studies=tuple(STUDIES), fused=None, robot=None) -> dict:
    """Every table and figure of ``studies`` (names in :data:`~ditree_gym.study.catalogue.STUDIES`) from the
    files under ``root`` into ``out`` (default ``root/tables``).

    ``robot`` (a name or spec; None: whichever the folder's): the robot the studies read must have been
    planned for (:func:`check_robot`); the studies read must name one robot (:func:`study_robot`).

    A pool whose fused result is missing or stale is fused again and saved under ``fused`` as
    ``<study>/<Scenario>/hgraph*.{npz,json}``: by default beside its candidates in ``root`` when ``out``
    is None, else in ``out/fused``, so that with ``out`` nothing under ``root`` is written. The report's
    ``fused`` says where, and which results were fused (not reused) this time."""
    from ditree_gym.study import figures

    scs = scenario_list(scenarios)
    # What the tables need is checked before anything is written: a study folder (each study.json
    # readable and of that study) whose fused results and tables can be written.
    studies = tuple(studies)
    unknown = [t for t in studies if t not in STUDIES]
    if unknown:
        raise ValueError(f"unknown tables {unknown}; known: {', '.join(STUDIES)}")
    if fused is None:
        fused = root if out is None else Path(out) / "fused"
    planned = [st for st in PLANNED_STUDIES if any(st in STUDIES[t].reads for t in studies)]
    spec = study_robot({st: read_manifest(root, st, robot) for st in planned})  # one robot's studies only
    # The paper studied the Ant: its numbers stand beside the Ant's tables only.
    with_paper = spec == robot_spec()
    for st in planned:
        check_out_folder(Path(fused) / st, f"{st} fused results folder")
    out = check_out_folder(Path(out) if out is not None else Path(root) / "tables", "tables folder")
    # Which fused results this call writes: those whose sidecar is new or rewritten when it is done.
    sidecars = [Stem(fused_path(fused, p.name, sc)).json for t in studies for p in STUDIES[t].pools for sc in scs]
    before = {js: js.stat().st_mtime_ns if js.is_file() else None for js in sidecars}
    report: dict = {}
    if "factorial" in studies:
        report["factorial"] = pool_table(root, "factorial", scs, out, fused, with_paper)
        report["factorial_timing"] = study_timing(root, "factorial", scs)
        report["baseline_success"] = baseline_success(root, scs)
        figures.gain_overview(report["factorial"]["rows"], paper_table(POOLS["factorial"].paper) if with_paper else {},
                              "Table I: factorial pools", out / "overview_factorial.png")
    if "ablation" in studies:
        report["ablation"] = {arm.name: pool_table(root, arm.name, scs, out, fused, with_paper)["summary"]
                              for arm in STUDIES["ablation"].pools}
        write_json(out / "ablation.json", report["ablation"])
        fact = report["factorial"]["summary"] if "factorial" in report else None
        write_text(out / "ablation.md", ablation_markdown(report["ablation"], fact, with_paper))
    if "rs" in studies:
        report["rs"] = pool_table(root, "rs", scs, out, fused, with_paper)
        report["rs_timing"] = study_timing(root, "rs", scs)
        t3 = straightness_rows(root, scs)
        write_csv(out / "table3_straightness.csv", t3)
        comparable = [r for r in t3 if r["highest_rs_straightest"] is not None]
        report["table3"] = {"rows": t3, "comparable": len(comparable),
                            "highest_rs_straightest": sum(r["highest_rs_straightest"] for r in comparable)}
        write_json(out / "table3_straightness.json", report["table3"])
        write_text(out / "table3_straightness.md", straightness_markdown(t3, report["table3"], with_paper))
        figures.gain_overview(report["rs"]["rows"], paper_table(POOLS["rs"].paper) if with_paper else {},
                              "Table II: RS pools", out / "overview_rs.png")
    if "homotopy" in studies:
        hrows = []
        for pool in (p.name for p in STUDIES["homotopy"].pools):
            rows = (report[pool]["rows"] if pool in report
                    else [pool_row(root, pool, sc, fused_into=fused) for sc in scs])
            gains = {r["env_name"]: r["vs_best_pct"] for r in rows}
            for sc in scs:
                h = homotopy_row(root, pool, sc, gains.get(sc.name))
                if h is not None:
                    hrows.append(h)
        corr = correlation(hrows)
        report["homotopy"] = {"rows": hrows, "correlation": corr,
                              "paper_r": float(paper_headline()["frechet_spread_vs_gain_pearson_r"]) if with_paper else None}
        write_csv(out / "homotopy.csv", hrows)
        write_text(out / "homotopy.md", homotopy_markdown(hrows, corr, report["homotopy"]["paper_r"]))
        write_json(out / "homotopy.json", report["homotopy"])
        figures.spread_vs_gain(hrows, corr, report["homotopy"]["paper_r"], out / "frechet_spread_vs_gain.png")
    digest = {k: (v["summary"] if isinstance(v, dict) and "summary" in v else v) for k, v in report.items()
              if k not in ("table3", "homotopy")}
    if "table3" in report:
        digest["table3"] = {k: report["table3"][k] for k in ("comparable", "highest_rs_straightest")}
    if "homotopy" in report:
        digest["homotopy"] = dict(report["homotopy"]["correlation"], paper_r=report["homotopy"]["paper_r"])
    sections = [("Table I: seed x DGB factorial pools", "table1_factorial.md"), ("Ablation: seed-only and DGB-only pools", "ablation.md"),
                ("Table II: RS pools", "table2_rs.md"), ("Table III: straightness", "table3_straightness.md"),
                ("Homotopy classes and within-class Fréchet spread", "homotopy.md")]
    parts = [f"## {title}\n\n{(out / name).read_text()}" for title, name in sections if (out / name).is_file()]
    title = ("# Study tables (generated by `ditree-gym study`; ours beside the paper's)" if with_paper else
             f"# Study tables of the {spec.name} (generated by `ditree-gym study --robot {spec.name}`; the paper's "
             f"numbers are the Ant's, so none stand beside these)")
    write_text(out / "tables.md", title + "\n\n" + "\n".join(parts))
    report["digest"] = json_safe(digest)
    made = [js for js in dict.fromkeys(sidecars) if js.is_file() and js.stat().st_mtime_ns != before[js]]
    report["fused"] = {"folder": str(fused), "written": [str(js.with_suffix("")) for js in made]}
    _LOADED.clear()  # the replayed states are large; the tables are written
    write_json(out / f"report-{'-'.join(studies)}.json", digest)
    return report
