"""``ditree-gym seal``: the one migration that reads unsealed results, replays them, and seals them.

A sidecar written before sidecars recorded their content checksum is *unsealed*: every other reader
refuses it (:func:`ditree_gym.store.read`), because nothing would show an edit of its numbers.
:func:`seal_results` vouches for such a file the only way that holds against a forged number, by
recomputing what it records, and then writes its checksum (:func:`ditree_gym.store.seal`), leaving
its content and its npz as they were:

* a plan result (:class:`~ditree_gym.planners.results.PlanResult`) is replayed from the start of its
  scenario in a fresh environment: a success must reach the goal with exactly the saved steps,
  length and states; a failure saved without its trajectory has nothing to replay and is sealed as
  it is (the report counts those apart);
* a fused or shortcut result (:class:`~ditree_gym.hybrid.HybridResult`) is replayed by its own load;
* a benchmark's row (a JSON-only runner product holding a ``row`` or ``result`` object, as every
  benchmark of :mod:`ditree_gym.bench` writes them) holds numbers derived from other products,
  whose inputs its identity names; it is sealed as it is;
* a study's manifest (``study.json``: the candidates, budget and sampler every candidate is checked
  against when the tables are made) is sealed as it is.

A file that fails its replay, was edited after it was sealed, or is of no known kind is never
sealed: it is reported, and the command exits with status 1. Files that are sealed already are
counted and left alone; summaries, manifests and tables (no product) are not touched.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ditree_gym import store
from ditree_gym._io import is_temp_file
from ditree_gym.study.catalogue import MANIFEST

#: The keys under which the benchmarks' JSON-only products (runner products without arrays) hold their numbers.
ROW_KEYS = ("row", "result")


def _sidecars(paths) -> list[Path]:
    """Every ``.json`` named by ``paths`` (files, or folders searched recursively), sorted, each once."""
    found: set[Path] = set()
    for p in map(Path, paths):
        if p.is_dir():
            found.update(j for j in p.rglob("*.json") if j.is_file() and not is_temp_file(j))
        elif p.suffix == ".json" and p.is_file():
            found.add(p)
        elif p.with_suffix(".json").is_file():
            found.add(p.with_suffix(".json"))
        else:
            raise ValueError(f"{p}: no such result file or folder")
    return sorted(found)


def _kind(sidecar: dict) -> str | None:
    """What product an unsealed sidecar is (``plan``, ``hybrid``, ``row``), or None (not a product)."""
    from ditree_gym.hybrid.result import FORMAT as HYBRID_FORMAT

    if sidecar.get("format") == HYBRID_FORMAT:
        return "hybrid"
    if "arrays" in sidecar:
        return "plan" if {"params", "steps", "success", "length"} <= set(sidecar) else "unknown"
    return "row" if any(isinstance(sidecar.get(k), dict) for k in ROW_KEYS) else None


def _verify(saved: store.Saved, kind: str, scenarios: dict) -> str:
    """Replay what ``saved`` records (a ValueError naming the file when it does not hold); how it was checked.
    A plan is replayed in ``scenarios[name]`` where given, else the registered scenario or generated
    maze of the benchmarks its name stands for."""
    from ditree_gym.bench.postprocess import problem_scenario
    from ditree_gym.hybrid.result import HybridResult
    from ditree_gym.planners.results import PlanResult, ResultLoadError

    if kind in ("row", "manifest"):
        return kind
    if kind == "hybrid":
        HybridResult.from_saved(saved)
        return "replayed"
    name = (saved.sidecar.get("params") or {}).get("scenario")
    try:
        scenario = scenarios[name] if name in scenarios else problem_scenario(name) if isinstance(name, str) else None
    except KeyError as err:
        raise ResultLoadError(f"{saved.stem.json}: planned in {name!r}, which is neither registered nor a generated "
                              f"maze of the benchmarks ({err.args[0]}): seal it from Python with its scenario, "
                              f"ditree_gym.cli.seal.seal_results([path], scenarios={{{name!r}: scenario}})") from None
    res = PlanResult.from_saved(saved, scenario=scenario, replay=True)
    return "replayed" if res.steps or res.success else "failure-without-trajectory"


def seal_results(paths, *, dry_run: bool = False, progress: bool | None = True, scenarios: dict | None = None) -> dict:
    """Replay and seal every unsealed product under ``paths`` (see the module's docstring); ``scenarios``:
    name -> :class:`~ditree_gym.envs.scenarios.Scenario` of unregistered problems (a custom maze's).

    Returns ``{"sealed": {how: count}, "already": count, "refused": [(file, reason)], "files": [sealed]}``;
    ``how`` is ``replayed``, ``failure-without-trajectory`` or ``row``. ``dry_run``: replay and report,
    write nothing."""
    from tqdm.auto import tqdm

    from ditree_gym.planners.results import ResultLoadError

    report: dict = {"sealed": {}, "already": 0, "refused": [], "files": []}
    for path in tqdm(_sidecars(paths), desc="seal", unit="file", disable=None if progress is None else not progress):
        try:
            sidecar = store.read_json(path, "sidecar")
        except store.StoreError as err:
            report["refused"].append((str(path), str(err)))
            continue
        kind = "manifest" if path.name == MANIFEST else _kind(sidecar)
        if kind is None:
            continue  # a summary, a manifest, a table: no product
        try:
            saved = store.read(path, "result", ResultLoadError, unsealed=True)
            if saved.content is True:
                report["already"] += 1
                continue
            if saved.content is False:
                saved.check_content(ResultLoadError)  # edited after it was saved: named, never sealed
            if kind == "unknown":
                raise ResultLoadError(f"{path}: a product of no kind this command knows how to replay; not sealed")
            how = _verify(saved, kind, scenarios or {})
        except (ValueError, KeyError) as err:
            report["refused"].append((str(path), str(err.args[0] if err.args else err)))
            continue
        if not dry_run:
            store.seal(saved)
        report["sealed"][how] = report["sealed"].get(how, 0) + 1
        report["files"].append(str(path))
    return report


def cmd_seal(args) -> int:
    report = seal_results(args.paths, dry_run=args.dry_run, progress=not args.no_progress)
    verb = "would seal" if args.dry_run else "sealed"
    counts = ", ".join(f"{n} {how}" for how, n in sorted(report["sealed"].items())) or "none"
    print(json.dumps({verb: report["sealed"], "already_sealed": report["already"], "refused": len(report["refused"])}))
    print(f"ditree-gym seal: {verb} {sum(report['sealed'].values())} file(s) ({counts}); {report['already']} were "
          f"sealed already", file=sys.stderr)
    for path, why in report["refused"]:
        print(f"ditree-gym seal: not sealed: {why}", file=sys.stderr)
    return 1 if report["refused"] else 0
