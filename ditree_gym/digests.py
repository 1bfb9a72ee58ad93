"""Digests of short plans and fusions: the committed table that tells whether this machine finds what others found.

A seed fixes a plan bit for bit on one machine; whether it does on *another* depends on every float
operation the search makes. :data:`PLANS` (one short DiTree plan per scenario: seed 42, DGB 0.85, a
fixed iteration budget), the car's plans (``car-plan:<scenario>``: the same on DiTree's car with its
own shipped sampler, :mod:`ditree_gym.robots.car`) and :data:`FUSIONS` (H-Graph on three committed factorial pools) are
re-made and their actions hashed; ``results/digests/digests.json`` holds the hashes made when the
table was last written, with the machine that made them. ``tests/test_digests.py`` re-makes them
on whatever machine runs the suite, so CI anywhere catches a divergence.

Both use portable numerics (:mod:`ditree_gym.numerics`): the sampler as the ``flow`` proposer, the
H-Graph tracker's expert as shipped (post-processing revision 3).
``python -m ditree_gym.digests --write`` rewrites the table (do so only when a planner, numerics or post-processing revision changes, and say so);
``python -m ditree_gym.digests`` checks this machine against it.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ditree_gym import store
from ditree_gym._io import check_out_folder, read_json_object, write_json
from ditree_gym.numerics import platform_record
from ditree_gym.study.catalogue import DEFAULT_ROOT, MANIFEST, POOLS

TABLE = Path(__file__).resolve().parent.parent / "results" / "digests" / "digests.json"
FORMAT = "ditree-gym-digests-v1"

#: Short plans: every scenario, the paper's baseline candidate, a budget of edges (not seconds, so
#: that the run is the same on a slow machine). 24 edges is one and a half rounds of the 16-edge
#: batch: every code path of the search (refill, collision, completion) runs, in 2-3 CPU-seconds.
PLAN_SEED, PLAN_DGB, PLAN_ITERATIONS = 42, 0.85, 24

#: Fusions: H-Graph, as ``study --from`` runs it, on three committed factorial pools (each
#: successful candidate replayed from its compact file): a corridor, free-standing shapes and boxes,
#: each fused in 15-25 CPU-seconds.
FUSIONS = ("Narrow", "Shapes2", "Boxes2")
POOL_ROOT = Path(__file__).resolve().parent.parent / DEFAULT_ROOT / POOLS["factorial"].study


def actions_digest(actions: np.ndarray) -> str:
    """sha256 of actions (T, 8) as little-endian float64, C order: the exact bits of a trajectory."""
    a = np.ascontiguousarray(np.asarray(actions, dtype="<f8"))
    return hashlib.sha256(a.tobytes()).hexdigest()


@dataclass(frozen=True)
class Entry:
    """One digest: ``kind`` ("plan" or "fusion"), scenario, sha256 (a fusion: of its actions; a plan:
    of its path's actions and its whole tree's edges), the path's steps and executed length."""

    kind: str
    scenario: str
    sha256: str
    steps: int
    length: float

    @property
    def key(self) -> str:
        return f"{self.kind}:{self.scenario}"


#: The kind of a plan entry per robot: the Ant's keep their key (``plan:<scenario>``).
PLAN_KINDS = {"ant": "plan", "car": "car-plan"}


def make_plan(scenario: str, robot: str = "ant") -> Entry:
    """The short plan of ``scenario`` for ``robot`` (its portable flow sampler, seed 42, DGB 0.85, 24
    edges), digested."""
    from ditree_gym.budget import Budget
    from ditree_gym.planners.proposer import build_proposer, proposer_factory
    from ditree_gym.planners.rrt import KinodynamicRRT

    spec = None if robot == "ant" else robot
    proposer = build_proposer(proposer_factory("flow")[1], 1.0, spec)
    res = KinodynamicRRT(scenario, proposer, dgb=PLAN_DGB, seed=PLAN_SEED, robot=spec).plan(
        Budget(iterations=PLAN_ITERATIONS, clock="cpu"))
    # The whole tree, not only the returned path: a short plan that found nothing still grew edges
    # (kept ones are in the tree's xy; collided ones decided what was kept), and every one of them
    # must come out the same.
    h = hashlib.sha256(bytes.fromhex(actions_digest(res.actions)))
    h.update(np.ascontiguousarray(res.tree_edge_xy, dtype="<f4").tobytes())
    h.update(np.ascontiguousarray(res.tree_parent, dtype="<i4").tobytes())
    return Entry(PLAN_KINDS[robot], scenario, h.hexdigest(), len(res.actions), round(float(res.length), 9))


def make_fusion(scenario: str, root: Path = POOL_ROOT) -> Entry:
    """H-Graph on the committed factorial pool of ``scenario``, digested: the default configuration and
    tracker (the shipped expert in portable numerics), i.e. exactly what ``study --from`` fuses, so
    the digest is also that of the committed ``hgraph.npz``."""
    from ditree_gym.hybrid import hybridize
    from ditree_gym.planners.results import PlanResult

    folder = Path(root) / scenario
    path = Path(root) / MANIFEST
    manifest = store.sealed(read_json_object(path, "study manifest"), path, "study manifest")
    cands = [PlanResult.load(folder / label, scenario=scenario) for label in manifest["candidates"]]
    res = hybridize([c for c in cands if c.success], scenario)
    return Entry("fusion", scenario, actions_digest(res.actions), len(res.actions), round(float(res.length), 9))


def scenarios() -> list[str]:
    from ditree_gym.envs.scenarios import load_scenarios

    return list(load_scenarios())


def make_all(plans=None, fusions=FUSIONS, progress: bool = False, car_plans=None) -> list[Entry]:
    """The entries of ``plans`` (the Ant's; None: every scenario), ``car_plans`` (None: every scenario)
    and ``fusions``."""
    out = []
    jobs = [("plan", s) for s in (scenarios() if plans is None else plans)] \
        + [("car-plan", s) for s in (scenarios() if car_plans is None else car_plans)] + [("fusion", s) for s in fusions]
    for kind, scen in jobs:
        t0 = time.process_time()
        out.append(make_plan(scen) if kind == "plan" else make_plan(scen, "car") if kind == "car-plan"
                   else make_fusion(scen))
        if progress:
            print(f"{kind:6s} {scen:16s} {out[-1].sha256[:16]}  {out[-1].steps:5d} steps  "
                  f"{time.process_time() - t0:6.1f} CPU-s", file=sys.stderr, flush=True)
    return out


def write_table(entries: list[Entry], path: Path = TABLE) -> Path:
    write_json(path, {"format": FORMAT, "plan": {"seed": PLAN_SEED, "dgb": PLAN_DGB, "iterations": PLAN_ITERATIONS,
                                                 "proposer": "flow", "car_plans": "the car's own flow sampler"},
                      "fusion": {"pools": "results/study/factorial", "tracker_numerics": "portable"},
                      "made_on": platform_record(), "entries": [e.__dict__ for e in entries]})
    return path


def read_table(path: Path = TABLE) -> dict[str, Entry]:
    """The table at ``path`` by entry key; a ValueError naming the file when it is missing or not one."""
    meta = read_json_object(Path(path), "digest table")
    if meta.get("format") != FORMAT:
        raise ValueError(f"{path}: not a {FORMAT} table (format {meta.get('format')!r})")
    entries = meta.get("entries")
    fields = set(Entry.__dataclass_fields__)
    if not isinstance(entries, list) or not all(isinstance(d, dict) and set(d) == fields for d in entries):
        raise ValueError(f"{path}: damaged digest table (each of its entries must hold {', '.join(sorted(fields))}); "
                         f"restore it from the repository")
    return {e.key: e for e in (Entry(**d) for d in entries)}


def check_request(plans: list[str], fusions: list[str], table: dict[str, Entry] | None, path: Path = TABLE,
                  car_plans: list[str] = ()) -> None:
    """A ValueError naming what is wrong with a request of ``plans``, ``car_plans`` and ``fusions`` (scenario names), before
    any is made: an unknown scenario, one without a committed factorial pool to fuse, a name given twice,
    nothing at all, or, checking against ``table`` (None: writing one), an entry the table does not hold."""
    car_plans = list(car_plans)
    if not plans and not fusions and not car_plans:
        raise ValueError("nothing to check: --plans, --car-plans and --fusions are all empty (leave --plans and "
                         "--car-plans out for every scenario, --fusions for the default pools)")
    known = scenarios()
    for flag, names in (("--plans", plans), ("--car-plans", car_plans), ("--fusions", fusions)):
        unknown = [n for n in names if n not in known]
        if unknown:
            raise ValueError(f"{flag}: unknown scenario(s) {', '.join(unknown)}; known: {', '.join(known)}")
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise ValueError(f"{flag} names {', '.join(twice)} more than once")
    pools = [n for n in fusions if not (POOL_ROOT / n).is_dir()]
    if pools:
        raise ValueError(f"--fusions: no committed factorial pool of {', '.join(pools)} under {POOL_ROOT}")
    if table is not None:
        absent = [f"{kind}:{n}" for kind, names in (("plan", plans), ("car-plan", car_plans), ("fusion", fusions))
                  for n in names
                  if f"{kind}:{n}" not in table]
        if absent:
            raise ValueError(f"{path} holds no digest of {', '.join(absent)}: nothing to compare with (it holds "
                             f"{', '.join(table)})")


def compare(made: list[Entry], table: dict[str, Entry]) -> list[str]:
    """One line per entry whose digest differs from the table's (empty: this machine agrees)."""
    bad = []
    for e in made:
        want = table.get(e.key)
        if want is None:
            bad.append(f"{e.key}: not in the table")
        elif e.sha256 != want.sha256:
            bad.append(f"{e.key}: actions {e.sha256[:16]} ({e.steps} steps, length {e.length:.6f}), "
                       f"table {want.sha256[:16]} ({want.steps} steps, length {want.length:.6f})")
    return bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ditree_gym.digests", description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help=f"rewrite the committed table ({TABLE})")
    ap.add_argument("--plans", nargs="*", default=None, help="scenarios the Ant plans (default: all 15)")
    ap.add_argument("--car-plans", nargs="*", default=None, help="scenarios the car plans (default: all 15)")
    ap.add_argument("--fusions", nargs="*", default=list(FUSIONS), help="pools to fuse (default: %(default)s)")
    ap.add_argument("--table", type=Path, default=TABLE, help="the digest table to check or write (default: %(default)s)")
    args = ap.parse_args(argv)
    plans = scenarios() if args.plans is None else args.plans
    car_plans = scenarios() if args.car_plans is None else args.car_plans
    # Everything is checked before the first plan is made (the whole table takes minutes).
    try:
        table = None if args.write else read_table(args.table)
        check_request(plans, args.fusions, table, args.table, car_plans)
        if args.write:
            subset = set(plans) != set(scenarios()) or set(car_plans) != set(scenarios()) or set(args.fusions) != set(FUSIONS)
            if subset and Path(args.table).resolve() == TABLE:
                raise ValueError(f"--write with a subset of --plans or --fusions would replace {TABLE} (every "
                                 f"scenario's plan and the fusions of {', '.join(FUSIONS)}) by fewer entries; write it "
                                 f"whole, or give --table another file")
            if Path(args.table).is_dir():
                raise ValueError(f"--table {args.table} is a folder; name the table's file")
            check_out_folder(Path(args.table).parent, "--table's folder")
    except ValueError as err:
        print(f"{ap.prog}: error: {err}", file=sys.stderr)
        return 2
    made = make_all(plans, args.fusions, progress=True, car_plans=car_plans)
    if args.write:
        print(write_table(made, args.table))
        return 0
    bad = compare(made, table)
    print(json.dumps({"machine": platform_record(), "checked": len(made), "differ": bad}, indent=1))
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
