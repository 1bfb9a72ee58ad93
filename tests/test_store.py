"""One store for saved runs (ditree_gym.store): one stem, one sidecar schema, one reuse rule that returns
the verified pair, and the load rule of "no number without its arrays".

The tests of the load rule (a null content checksum, NaN or inf in a full result, a full success that
ends off its goal) use only what the code before the store had (PlanResult, HybridResult, the
runner), so each can be run against that code: each fails there."""

import builtins
import io
import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import SMALL_MAP

from ditree_gym import runner
from ditree_gym._io import SIDECAR_SHA256, content_sha256, sha256_file
from ditree_gym.agents import Baseline
from ditree_gym.envs.scenarios import make_scenario
from ditree_gym.hybrid.result import HybridResult, HybridResultError
from ditree_gym.metrics import path_length
from ditree_gym.planners import PlanResult, ResultLoadError
from ditree_gym.runner import Job

TINY = make_scenario(SMALL_MAP, (1, 1), (1, 2), name="Tiny")
RESULTS = Path(__file__).resolve().parent.parent / "results"


@pytest.fixture(scope="module")
def solved():
    res = Baseline(proposer="uniform", seed=1).plan(TINY, iterations=40)
    assert res.success
    return res


def _sidecar(stem) -> dict:
    return json.loads(Path(f"{stem}.json").read_text())


def _rewrite(stem, arrays: dict | None = None, **changes) -> None:
    """Replace a saved result's arrays and sidecar entries, re-recording its npz's checksum and shapes and
    its content checksum: the file a writer would have made, but for what it says."""
    npz, js = Path(f"{stem}.npz"), Path(f"{stem}.json")
    meta = _sidecar(stem)
    if arrays is not None:
        np.savez_compressed(npz, **arrays)
        meta["arrays"].update(sha256=sha256_file(npz), shapes={k: list(np.shape(v)) for k, v in arrays.items()})
    meta.update(changes)
    meta[SIDECAR_SHA256] = content_sha256(meta)
    js.write_text(json.dumps(meta))


def _full_arrays(res: PlanResult) -> dict:
    return {k: np.array(getattr(res, k)) for k in ("snapshots", "actions", "tree_xy", "tree_parent", "tree_edge_xy",
                                                   "tree_edge_offsets")}


# ----- the load rule (each fails on the code before the store) ------------------------------------------

def _null_checksum(path: Path, **edits) -> None:
    """Edit a sidecar and set its content checksum to null, as a hand edit that "switches the check off" would."""
    path.write_text(json.dumps(dict(json.loads(path.read_text()), **edits, **{SIDECAR_SHA256: None})))


def test_a_null_content_checksum_is_an_edit_of_a_plan(tmp_path, solved):
    """Before: ``"sidecar_sha256": null`` read as "written before sidecars had one": an edited wall time
    under it loaded."""
    stem = tmp_path / "c"
    solved.save(stem, compact=True)
    _null_checksum(Path(f"{stem}.json"), wall_time=0.001)
    with pytest.raises(ResultLoadError, match="edited after it was saved"):
        PlanResult.load(stem, scenario=TINY)
    with pytest.raises(ResultLoadError, match="edited after it was saved"):
        PlanResult.load(stem, replay=False)


def test_a_null_content_checksum_is_an_edit_of_a_fused_result(tmp_path, solved):
    """Before: a fused result's bridge count edited under a null checksum loaded."""
    fused = HybridResult(actions=solved.actions, snapshots=solved.snapshots, length=solved.length, status="goal",
                         fallback=False, fallback_reason="", source="hgraph", scenario="Tiny", candidate_bridges=5)
    side = fused.save(tmp_path / "hg", compact=True)
    _null_checksum(side, candidate_bridges=99999)
    with pytest.raises(HybridResultError, match="edited after it was saved"):
        HybridResult.load(side, scenario=TINY)


def test_a_null_content_checksum_is_an_edit_of_a_runner_product(tmp_path):
    """Before: a runner product edited under a null checksum was reused."""
    jobs = [Job(f"s{s}", "ditree_gym._testing:product", {"seed": s}, {"seed": s}) for s in range(2)]
    runner.run_all(jobs, tmp_path, progress=False)
    _null_checksum(tmp_path / "s0.json", sum=1.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        again = runner.run_all(jobs, tmp_path, progress=False)
    assert again["made"] == 1 and again["reused"] == 1
    assert any("edited after it was saved" in str(w.message) for w in caught)
    assert json.loads((tmp_path / "s0.json").read_text())["sum"] != 1.0  # made again


@pytest.mark.parametrize("name, bad", [("actions", np.inf), ("tree_edge_xy", np.nan), ("tree_xy", -np.inf)])
def test_a_full_result_with_nan_or_inf_is_refused(tmp_path, solved, name, bad):
    """Before: a full file's actions and tree were loaded as they were, NaN and inf included (only the
    states' length was recomputed)."""
    stem = tmp_path / "full"
    solved.save(stem)
    arrays = _full_arrays(solved)
    arrays[name] = arrays[name].astype(np.float64)
    arrays[name].flat[len(arrays[name].flat) // 2] = bad
    _rewrite(stem, arrays)
    with pytest.raises(ResultLoadError, match=rf"{name} hold NaN or inf"):
        PlanResult.load(stem, scenario=TINY)


def test_a_full_success_that_ends_off_its_goal_is_refused(tmp_path, solved):
    """Before: a full file saying success, its states one action from the start (4 units from the goal),
    its length their length, loaded as a success."""
    stem = tmp_path / "full"
    solved.save(stem)
    arrays = _full_arrays(solved)
    arrays["snapshots"], arrays["actions"] = arrays["snapshots"][:2], arrays["actions"][:1]
    _rewrite(stem, arrays, steps=1, length=path_length(solved.xy[:2]))
    with pytest.raises(ResultLoadError, match="units from the goal"):
        PlanResult.load(stem, scenario=TINY)
    solved.save(stem)  # the run as planned: a success at its goal
    assert PlanResult.load(stem, scenario=TINY).success


def test_a_reused_result_is_read_and_hashed_once(tmp_path, solved, monkeypatch):
    """Before: the reuse rule read and hashed the npz, then PlanResult.load read and hashed it again."""
    from ditree_gym.agents.base import saved_result

    stem = tmp_path / "Tiny" / solved.label
    solved.save(stem, compact=True)
    opened: list[str] = []
    real = builtins.open

    def counting(file, *args, **kwargs):
        opened.append(Path(file).name if isinstance(file, (str, Path)) else repr(file))
        return real(file, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", counting)
    monkeypatch.setattr(io, "open", counting)  # what pathlib reads with
    done = saved_result(stem, solved.params, scenario=TINY)
    monkeypatch.undo()
    assert done is not None and done.length == solved.length
    assert opened.count(f"{solved.label}.npz") == 1 and opened.count(f"{solved.label}.json") == 1, opened


# ----- one stem, one schema, old layouts ------------------------------------------------------------------

def test_a_stem_keeps_the_dots_of_its_name_and_drops_only_the_pair_suffixes():
    from ditree_gym.store import Stem

    s = Stem.of("runs/x/seed42-dgb0.85-rs1")
    assert s.name == "seed42-dgb0.85-rs1" and s.npz.name == "seed42-dgb0.85-rs1.npz" and s.file(".png").suffix == ".png"
    assert Stem.of("runs/x/seed42-dgb0.85-rs1.json") == s == Stem.of(s.npz) == Stem.of(s)
    assert Path(s) == Path("runs/x/seed42-dgb0.85-rs1") and str(s) == "runs/x/seed42-dgb0.85-rs1"


def test_every_writer_records_one_arrays_schema(tmp_path, solved):
    from ditree_gym.hybrid.pool import PoolTrajectory

    solved.save(tmp_path / "plan")
    solved.save(tmp_path / "compact", compact=True)
    PoolTrajectory(solved.actions, solved.snapshots, label="c").save(tmp_path / "cand")
    HybridResult(actions=solved.actions, snapshots=solved.snapshots, length=solved.length, status="goal",
                 fallback=False, fallback_reason="", source="hgraph", scenario="Tiny").save(tmp_path / "fused", compact=True)
    runner.run_all([Job("prod", "ditree_gym._testing:product", {"seed": 1}, {"seed": 1})], tmp_path, progress=False)
    owners = {"plan": {"compact": False}, "compact": {"compact": True}, "cand": {}, "fused": {"compact": True}, "prod": {}}
    for name, own in owners.items():
        record = _sidecar(tmp_path / name)["arrays"]
        with np.load(tmp_path / f"{name}.npz") as data:
            shapes = {k: list(data[k].shape) for k in data.files}
        assert record == {**own, "file": f"{name}.npz", "sha256": sha256_file(tmp_path / f"{name}.npz"),
                          "shapes": shapes}, name


def test_the_older_layouts_are_read_and_verified(tmp_path, solved):
    from ditree_gym import store
    from ditree_gym.hybrid.pool import PoolError, PoolTrajectory

    fused = store.read(RESULTS / "study" / "factorial" / "Shapes2" / "hgraph")  # "arrays": "hgraph.npz" + arrays_sha256
    assert fused.record["file"] == "hgraph.npz" and fused.record["sha256"] == fused.sha256 and fused.record["compact"]
    assert HybridResult.from_saved(fused).success
    # A pool trajectory of before the store: {"file", "sha256"}, no shapes (sealed, as `ditree-gym seal` leaves it).
    side = PoolTrajectory(solved.actions, solved.snapshots, label="c").save(tmp_path / "cand")
    meta = json.loads(side.read_text())
    meta["arrays"] = {"file": "cand.npz", "sha256": meta["arrays"]["sha256"]}
    side.write_text(json.dumps(dict(meta, **{SIDECAR_SHA256: content_sha256(meta)})))
    assert np.array_equal(PoolTrajectory.load(tmp_path / "cand").actions, solved.actions)
    meta["arrays"]["sha256"] = "0" * 64
    side.write_text(json.dumps(dict(meta, **{SIDECAR_SHA256: content_sha256(meta)})))
    with pytest.raises(PoolError, match="checksum differs"):  # verified, as every product is
        PoolTrajectory.load(tmp_path / "cand")
    side.write_text(json.dumps({k: v for k, v in meta.items() if k != SIDECAR_SHA256}))
    with pytest.raises(PoolError, match="an unsealed candidate"):  # no content checksum: refused outside the migration
        PoolTrajectory.load(tmp_path / "cand")


def test_the_identity_of_a_run_is_matched_whole_under_params():
    from ditree_gym import store

    saved = {"params": {"seed": 1, "proposer_identity": {"name": "flow", "euler_steps": 2}}, "length": 3.0}
    wanted = {"params": {"seed": 1, "proposer_identity": {"name": "flow"}}}
    assert store.mismatch(wanted, saved) == {}  # the nested subset match
    assert store.mismatch(wanted, saved, exact=2) == {
        "params.proposer_identity": ({"name": "flow", "euler_steps": 2}, {"name": "flow"})}


def test_committed_results_of_every_layout_load_and_are_reused_unchanged():
    from ditree_gym import store
    from ditree_gym.agents.base import reusable

    plan = RESULTS / "study" / "factorial" / "Shapes2" / "seed42-dgb0.85-rs1"  # sealed by the migration
    peer = RESULTS / "peers" / "runs" / "ditree" / "Unseen2-corridors" / "seed242-dgb0.85-rs1"  # sealed when saved
    before = {p: p.read_bytes() for stem in (plan, peer) for p in (store.Stem(stem).npz, store.Stem(stem).json)}
    for stem, content in ((plan, True), (peer, True)):
        saved = reusable(stem, _sidecar(stem)["params"])
        assert saved is not None and saved.content is content and saved.sha256 == saved.record["sha256"]
        assert PlanResult.from_saved(saved, replay=False).success
    assert {p: p.read_bytes() for p in before} == before  # never rewritten
