"""``ditree-gym study``: plan the paper's study (:mod:`ditree_gym.study.planning`), fuse it and write
its tables (:mod:`ditree_gym.study.analysis`), or with ``--from`` only the tables; which studies
there are is :mod:`ditree_gym.study.catalogue`'s."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def cmd_study(args) -> int:
    from ditree_gym.budget import DEFAULT_CLOCK
    from ditree_gym.study import plan_study, write_tables
    from ditree_gym.study.catalogue import MANIFEST, expand
    from ditree_gym.study.planning import resolve_scenarios

    # What the studies asked for plan, first (the catalogue's: the ablation's candidates are the
    # factorial's, homotopy plans nothing), and the tables they write.
    chosen = expand(args.study)
    plans = list(dict.fromkeys(p for s in chosen for p in s.plans))
    tables = [s.name for s in chosen]
    root = args.from_ if args.from_ is not None else args.out
    if args.from_ is not None:
        if not Path(root).is_dir():
            raise ValueError(f"--from {root!r}: no such study folder")
        # --from plans nothing: the folder's manifest fixes budget and clock, so a setting for planning is an error.
        ignored = [flag for flag, value in (("--budget", args.budget), ("--iterations", args.iterations),
                                            ("--clock", args.clock), ("--address", args.address)) if value is not None]
        if ignored:
            raise ValueError(f"--from only rebuilds the tables from the saved study (its {MANIFEST} fixes the budget "
                             f"and clock of every candidate); {', '.join(ignored)} would plan: leave "
                             f"{'it' if len(ignored) == 1 else 'them'} out, or plan with --out")
        plans = []  # tables and figures from saved results only
    scenarios = [s.name for s in resolve_scenarios(args.scenarios)]  # unknown or repeated names: refused now
    for study in plans:  # its budget: --budget / --iterations, else the preset's (budget.resolve_budget, as `plan`'s)
        res = plan_study(study, args.out, scenarios=scenarios, budget=args.budget, iterations=args.iterations,
                         clock=args.clock or DEFAULT_CLOCK, workers=args.workers, backend=args.backend,
                         address=args.address, progress=not args.no_progress)
        print(json.dumps(dict(res, study=study)), file=sys.stderr)
        if res["interrupted"]:
            print(f"ditree-gym: interrupted; finished candidates are kept in {res['folder']} (rerun to resume)",
                  file=sys.stderr)
            return 130
    try:
        report = write_tables(root, scenarios, studies=tables)
    except OSError as err:  # checked before anything is written; what is left: a disk that fills up meanwhile
        raise ValueError(f"cannot write the study's tables or fused results under {root} ({err.strerror or err}"
                         f"{': ' + str(err.filename) if err.filename else ''})") from None
    print(json.dumps(report["digest"], indent=2))
    return 0
