"""``ditree-gym study``: plan the paper's study (:mod:`ditree_gym.study.planning`), fuse it and write
its tables (:mod:`ditree_gym.study.analysis`), or with ``--from`` only the tables; which studies
there are is :mod:`ditree_gym.study.catalogue`'s.

``--from DIR`` alone writes the tables into ``DIR/tables`` (and a pool fused again beside its
candidates), for the whole scenario set only: the tables of a ``--scenarios`` subset would replace
those of all 15, so it needs ``--out X``. With ``--out X``, ``DIR`` is only read: the tables go into
``X/tables``, a pool fused again into ``X/fused/<study>/<Scenario>/``; an ``X`` that is a study folder
of its own (the committed ``results/study``, say) is refused. Planning a ``--scenarios`` subset
likewise needs ``--out``: the default is the committed study, whose tables are of all 15.

``--robot`` (the Ant by default) is the robot the studies plan (``robot=`` of their agents), and the
one the folders read must have been planned for; the default folders are that robot's
(:data:`~ditree_gym.study.catalogue.STUDY_ROOTS`, :data:`~ditree_gym.study.catalogue.VERIFY_OUTS`), so
that a car study never lands in the Ant's committed one."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def cmd_study(args) -> int:
    from ditree_gym._io import FolderLock, check_out_folder
    from ditree_gym.envs.scenarios import load_scenarios
    from ditree_gym.study.analysis import read_manifest
    from ditree_gym.study.catalogue import MANIFEST, STUDY_ROOTS, VERIFY, expand
    from ditree_gym.study.planning import resolve_scenarios

    verify_only = [flag for flag, value in (("--sample", args.sample), ("--pools", args.pools),
                                            ("--sample-seed", args.sample_seed), ("--max-cpu", args.max_cpu),
                                            ("--studies", args.studies)) if value is not None]
    if args.study == VERIFY:
        return cmd_verify(args)
    if verify_only:
        raise ValueError(f"{', '.join(verify_only)} only go with `ditree-gym study {VERIFY}`")
    # What the studies asked for plan, first (the catalogue's: the ablation's candidates are the
    # factorial's, homotopy plans nothing), and the tables they write.
    chosen = expand(args.study)
    plans = list(dict.fromkeys(p for s in chosen for p in s.plans))
    tables = [s.name for s in chosen]
    default_root = STUDY_ROOTS[args.robot]
    root = args.from_ if args.from_ is not None else (args.out or default_root)
    tables_out = fused = None  # the study folder's own: root/tables, and beside the candidates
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
    if args.from_ is not None:
        for study in dict.fromkeys(st for s in chosen for st in s.reads):  # a folder that is no study: named first
            read_manifest(root, study, args.robot)  # ... and one of another robot
        tables_out, fused = _from_destination(root, args.out, args.scenarios, scenarios)
    elif args.out is None and args.scenarios is not None and set(scenarios) != set(load_scenarios()):
        # Planning a subset into the committed study would replace its tables of all 15 by these.
        raise ValueError(f"--scenarios {' '.join(scenarios)} without --out plans into the "
                         f"{'committed study' if default_root == STUDY_ROOTS['ant'] else 'default study'} "
                         f"{default_root} and would replace its tables (of every scenario) by those of "
                         f"{len(scenarios)}: pass --out FOLDER")
    # One writer per folder: held from before study.json is written to the last table (the runner's
    # own lock, on each study's sub-folder, is taken inside this one by the same process).
    with FolderLock(check_out_folder(args.out or root, "study folder")):
        return _plan_and_tabulate(args, root, plans, tables, scenarios, tables_out, fused)


def cmd_verify(args) -> int:
    """``ditree-gym study verify``: :func:`~ditree_gym.study.verify.verify_study` on ``--from`` (default the
    committed study; another ``--robot``'s: its own), its replans into ``--out`` (default runs/verify;
    the car's runs/verify-car); exit 1 when anything differs."""
    from ditree_gym.study.catalogue import STUDY_ROOTS, VERIFY_OUTS, VERIFY_POOLS, VERIFY_SAMPLE
    from ditree_gym.study.verify import summary_lines, verify_study

    planning = [flag for flag, value in (("--budget", args.budget), ("--iterations", args.iterations),
                                         ("--clock", args.clock), ("--address", args.address)) if value is not None]
    if planning or args.backend != "local":
        raise ValueError(f"study verify plans each candidate to the cut its file records, on the local backend: "
                         f"{', '.join(planning or ['--backend'])} would change that; leave it out")

    def count(value, default):
        return default if value is None else (None if value == "all" else value)

    report = verify_study(args.from_ or STUDY_ROOTS[args.robot], args.out or VERIFY_OUTS[args.robot],
                          studies=args.studies,
                          scenarios=args.scenarios, sample=count(args.sample, VERIFY_SAMPLE), pools=count(args.pools, VERIFY_POOLS),
                          seed=0 if args.sample_seed is None else args.sample_seed, max_cpu=args.max_cpu,
                          workers=args.workers, progress=not args.no_progress, robot=args.robot)
    print(json.dumps(report, indent=1))
    for line in summary_lines(report):
        print(line, file=sys.stderr)
    return 0 if report["identical"] else 1


def _plan_and_tabulate(args, root, plans, tables, scenarios, tables_out, fused) -> int:
    from ditree_gym.budget import DEFAULT_CLOCK
    from ditree_gym.study import plan_study, write_tables

    for study in plans:  # its budget: --budget / --iterations, else the preset's (budget.resolve_budget, as `plan`'s)
        res = plan_study(study, root, scenarios=scenarios, budget=args.budget, iterations=args.iterations,
                         clock=args.clock or DEFAULT_CLOCK, workers=args.workers, backend=args.backend,
                         address=args.address, progress=not args.no_progress, robot=args.robot)
        print(json.dumps(dict(res, study=study)), file=sys.stderr)
        if res["interrupted"]:
            print(f"ditree-gym: interrupted; finished candidates are kept in {res['folder']} (rerun to resume)",
                  file=sys.stderr)
            return 130
    try:
        report = write_tables(root, scenarios, out=tables_out, studies=tables, fused=fused, robot=args.robot)
    except OSError as err:  # checked before anything is written; what is left: a disk that fills up meanwhile
        raise ValueError(f"cannot write the study's tables or fused results under {args.out or root} "
                         f"({err.strerror or err}{': ' + str(err.filename) if err.filename else ''})") from None
    made = report["fused"]["written"]
    print(f"ditree-gym: tables written to {tables_out or Path(root) / 'tables'}; "
          + (f"{len(made)} pool(s) fused again, saved under {report['fused']['folder']}" if made
             else "every fused result reused, none written"), file=sys.stderr)
    print(json.dumps(report["digest"], indent=2))
    return 0


def _from_destination(root, out, asked, scenarios) -> tuple[Path | None, Path | None]:
    """Where ``--from root`` writes its tables and the pools it fuses again: (None, None) for ``root``'s
    own (``root/tables``, beside the candidates), else ``(out/tables, out/fused)``; a ValueError when
    that would replace tables of another scenario set, or another study folder's, by these."""
    from ditree_gym.envs.scenarios import load_scenarios
    from ditree_gym.study.catalogue import MANIFEST, PLANNED_STUDIES

    if out is not None and Path(out).resolve() != Path(root).resolve():
        # Another study folder (the committed results/study, say) keeps the tables of its own results.
        own = [Path(out) / st / MANIFEST for st in PLANNED_STUDIES if (Path(out) / st / MANIFEST).is_file()]
        if own:
            raise ValueError(f"--out {out} is a study folder of its own ({own[0]}), whose tables are those of its "
                             f"results; --from {root} writes {root}'s tables: name another --out")
        return Path(out) / "tables", Path(out) / "fused"
    if asked is not None and set(scenarios) != set(load_scenarios()):
        raise ValueError(f"--scenarios {' '.join(scenarios)} with --from {root} would replace {Path(root) / 'tables'} "
                         f"(the tables of every scenario) by those of {len(scenarios)}: pass --out FOLDER to write "
                         f"them to FOLDER/tables (and any pool fused again to FOLDER/fused); {root} is then only read")
    return None, None
