"""Issue 30's load rule: a number comes from replayed arrays, whatever the sidecar records, and an
unsealed sidecar is refused outside the migration that replays and seals it (``ditree-gym seal``).

A content checksum guards against accidental edits; anyone can recompute one, so each forged file
below records a valid one (``_forge``) where the case allows it: only the replay refuses those.
Each test fails on commit 81c6f11 (its docstring says what happened there; the migration's own
tests, of a command that did not exist, fail there on its import)."""

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import SMALL_MAP

from ditree_gym._io import SIDECAR_SHA256, content_sha256, sha256_file
from ditree_gym.agents import Baseline
from ditree_gym.cli import main
from ditree_gym.envs.scenarios import make_scenario
from ditree_gym.planners import PlanResult, ResultLoadError

TINY = make_scenario(SMALL_MAP, (1, 1), (1, 2), name="Tiny")
RESULTS = Path(__file__).resolve().parent.parent / "results"
_FULL = ("snapshots", "actions", "tree_xy", "tree_parent", "tree_edge_xy", "tree_edge_offsets")


@pytest.fixture(scope="module")
def solved():
    res = Baseline(proposer="uniform", seed=1).plan(TINY, iterations=40)
    assert res.success and res.steps > 4
    return res


def _forge(stem, arrays: dict | None = None, *, seal: bool = True, **changes) -> None:
    """Rewrite a saved result with other ``arrays`` and sidecar entries, its npz checksum and shapes
    recorded anew; ``seal``: with a recomputed content checksum (a forger's), else with none."""
    npz, js = Path(f"{stem}.npz"), Path(f"{stem}.json")
    meta = json.loads(js.read_text())
    if arrays is not None:
        np.savez_compressed(npz, **arrays)
        meta["arrays"].update(sha256=sha256_file(npz), shapes={k: list(np.shape(v)) for k, v in arrays.items()})
    meta.update(changes)
    meta.pop(SIDECAR_SHA256, None)
    if seal:
        meta[SIDECAR_SHA256] = content_sha256(meta)
    js.write_text(json.dumps(meta, indent=2))


def _zeroed(res) -> dict:
    """The full arrays of ``res`` with every action zeroed: its states no longer what its actions make."""
    arrays = {k: np.array(getattr(res, k)) for k in _FULL}
    arrays["actions"] = np.zeros_like(arrays["actions"])
    return arrays


# ----- W3: a full file's states are believed only when its actions replay to them ----------------------

def test_w3_a_full_success_whose_actions_do_not_replay_to_its_states_is_refused(tmp_path, solved):
    """Before: every action zeroed (checksums recorded anew) loaded as a success of the saved length."""
    solved.save(tmp_path / "c")
    _forge(tmp_path / "c", _zeroed(solved))
    with pytest.raises(ResultLoadError, match=r"c\.json: its actions replay to status 'running'.*not a valid result"):
        PlanResult.load(tmp_path / "c", scenario=TINY)


def test_w3_a_full_file_with_states_of_other_actions_is_refused_even_when_both_reach_the_goal(tmp_path, solved):
    """Before: loaded. The states are compared with the replay bit for bit, not only its end."""
    solved.save(tmp_path / "c")
    arrays = {k: np.array(getattr(solved, k)) for k in _FULL}
    arrays["snapshots"][1:-1, 0] += 1e-9  # the same start and end, other states between
    _forge(tmp_path / "c", arrays)
    with pytest.raises(ResultLoadError, match=r"c\.json: its actions replay to"):
        PlanResult.load(tmp_path / "c", scenario=TINY)


def test_w3_resume_does_not_reuse_a_forged_full_file_whose_checksum_was_removed(tmp_path):
    """Before: the agent reused it as a success and returned it (played, it never leaves the start).
    Now it is named as unsealed before anything is planned, and left as it was (it may be someone's
    older result: `ditree-gym seal` replays it, and refuses this one)."""
    agent = Baseline(proposer="uniform", seed=1)
    res = agent.plan(TINY, iterations=40, out=tmp_path)
    assert res.success
    stem = tmp_path / "Tiny" / res.label
    _forge(stem, _zeroed(PlanResult.load(stem, scenario=TINY)), seal=False)
    files = {p: p.read_bytes() for p in (tmp_path / "Tiny").iterdir()}
    with pytest.raises(ValueError, match=rf"{res.label}\.json: an unsealed result.*ditree-gym seal"):  # store.Unsealed
        Baseline(proposer="uniform", seed=1).plan(TINY, iterations=40, out=tmp_path)
    assert {p: p.read_bytes() for p in (tmp_path / "Tiny").iterdir()} == files


def test_a_result_of_another_format_is_refused_on_resume_not_planned_over(tmp_path):
    """Before: the advice said "replan it into a new folder" while the resume planned it again in place."""
    res = Baseline(proposer="uniform", seed=1).plan(TINY, iterations=40, out=tmp_path)
    stem = tmp_path / "Tiny" / res.label
    _forge(stem, format_version=1)
    before = Path(f"{stem}.json").read_bytes()
    with pytest.raises(ResultLoadError, match=r"format_version 1, this code reads 2.*plan into another folder"):
        Baseline(proposer="uniform", seed=1).plan(TINY, iterations=40, out=tmp_path)
    assert Path(f"{stem}.json").read_bytes() == before


# ----- W1 / W2: an unsealed sidecar is refused outside the migration ------------------------------------

def test_w1_a_failure_edited_into_a_success_with_its_checksum_removed_is_refused(tmp_path):
    """Before: `plan` reported `solved: yes` for a failed run whose sidecar said success (its checksum removed)."""
    res = Baseline(proposer="uniform", seed=1).plan(TINY, iterations=1)
    assert not res.success
    res.save(tmp_path / "f")
    _forge(tmp_path / "f", seal=False, success=True, status="goal")
    with pytest.raises(ResultLoadError, match=r"f\.json: an unsealed result.*ditree-gym seal"):
        PlanResult.load(tmp_path / "f", scenario=TINY, replay=False)


@pytest.mark.parametrize("field", ["wall_time", "time_to_solution"])
def test_w2_timing_never_comes_from_an_unsealed_sidecar(tmp_path, field):
    """Before: study timing and `plan` read an edited wall_time / time_to_solution once the checksum was removed."""
    shutil.copytree(RESULTS / "study" / "factorial" / "Narrow", tmp_path / "Narrow",
                    ignore=shutil.ignore_patterns("hgraph*"))
    stem = tmp_path / "Narrow" / "seed42-dgb0.85-rs1"
    meta = json.loads(Path(f"{stem}.json").read_text())
    _forge(stem, seal=False, **{field: 100000.0})
    with pytest.raises(ResultLoadError, match=r"an unsealed result"):
        PlanResult.load(stem, replay=False)
    # Its content, the checksum put back, is the committed one: only the seal was missing.
    _forge(stem, seal=True, **{field: meta[field]})
    assert PlanResult.load(stem, replay=False).wall_time == meta["wall_time"]


def test_w2_study_timing_sums_sealed_sidecars_only(tmp_path):
    """Before: `study --from` printed factorial_timing summed from edited sidecars (100,165 s for 175.8 s)."""
    from ditree_gym.envs.scenarios import get_scenario
    from ditree_gym.study.analysis import study_timing

    (tmp_path / "factorial").mkdir()
    shutil.copy(RESULTS / "study" / "factorial" / "study.json", tmp_path / "factorial" / "study.json")
    shutil.copytree(RESULTS / "study" / "factorial" / "Narrow", tmp_path / "factorial" / "Narrow",
                    ignore=shutil.ignore_patterns("hgraph*"))
    narrow = [get_scenario("Narrow")]
    honest = study_timing(tmp_path, "factorial", narrow)
    assert honest["planned"] == honest["of"] == 15
    stem = tmp_path / "factorial" / "Narrow" / "seed42-dgb0.85-rs1"
    _forge(stem, seal=False, wall_time=100000.0, stats=dict(json.loads(Path(f"{stem}.json").read_text())["stats"],
                                                            cpu_time=100000.0))
    edited = study_timing(tmp_path, "factorial", narrow)
    assert edited["planned"] == 14 and edited["sum_wall_s"] < honest["sum_wall_s"] < 100000.0
    assert edited["sum_cpu_s"] < honest["sum_cpu_s"]


@pytest.mark.parametrize("edit", ["unsealed", "edited"])
def test_a_study_manifest_is_sealed_and_an_edit_of_its_budget_is_refused(tmp_path, capsys, edit):
    """Before: study.json, which pins the budget every candidate is checked against, could be edited unseen."""
    (tmp_path / "factorial").mkdir()
    path = tmp_path / "factorial" / "study.json"
    meta = json.loads((RESULTS / "study" / "factorial" / "study.json").read_text())
    meta["budget"] = dict(meta["budget"], seconds=500.0)
    if edit == "unsealed":
        meta.pop(SIDECAR_SHA256)
    path.write_text(json.dumps(meta))
    assert main(["study", "factorial", "--from", str(tmp_path), "--out", str(tmp_path / "x"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    why = "an unsealed study manifest" if edit == "unsealed" else "edited after it was saved"
    assert "study.json" in err and why in err


def test_every_committed_result_is_sealed():
    """Before: 300 of the 360 study sidecars and 165 of the 345 peers sidecars recorded no content checksum.

    Every product under results/ (a pair, or a benchmark's JSON-only row) records one that holds:
    the seal migration replayed each of them (``ditree-gym seal results``) before it wrote it."""
    from ditree_gym import store
    from ditree_gym.cli.seal import _kind, _sidecars

    unsealed = []
    for path in _sidecars([RESULTS]):
        meta = json.loads(path.read_text())
        product = path.name == "study.json" or _kind(meta) is not None  # a study manifest, or a product
        if isinstance(meta, dict) and product and store.read(path, bare=True, unsealed=True).content is not True:
            unsealed.append(str(path.relative_to(RESULTS)))
    assert unsealed == []


# ----- the migration: `ditree-gym seal` ---------------------------------------------------------------------

def _unseal(stem) -> None:
    js = Path(f"{stem}.json")
    meta = json.loads(js.read_text())
    meta.pop(SIDECAR_SHA256)
    js.write_text(json.dumps(meta, indent=2))


def test_seal_replays_and_seals_an_older_result_and_leaves_its_content_unchanged(tmp_path, solved, capsys):
    solved.save(tmp_path / "ok", compact=True)
    before = json.loads((tmp_path / "ok.json").read_text())
    npz = (tmp_path / "ok.npz").read_bytes()
    _unseal(tmp_path / "ok")
    with pytest.raises(ResultLoadError, match="unsealed"):
        PlanResult.load(tmp_path / "ok", scenario=TINY)
    # A registered scenario is needed to replay it; a custom maze's result names the problem instead.
    assert main(["seal", str(tmp_path), "--no-progress"]) == 1
    assert "planned in 'Tiny', which is neither registered" in capsys.readouterr().err
    from ditree_gym.cli import seal as seal_cli

    report = seal_cli.seal_results([tmp_path], progress=False, scenarios={"Tiny": TINY})
    assert report["sealed"] == {"replayed": 1} and report["refused"] == []
    assert json.loads((tmp_path / "ok.json").read_text()) == before and (tmp_path / "ok.npz").read_bytes() == npz
    assert PlanResult.load(tmp_path / "ok", scenario=TINY).length == solved.length
    assert seal_cli.seal_results([tmp_path], progress=False, scenarios={"Tiny": TINY})["already"] == 1


def test_seal_refuses_a_result_whose_replay_contradicts_it_and_one_edited_after_sealing(tmp_path, solved):
    from ditree_gym.cli.seal import seal_results

    solved.save(tmp_path / "forged")
    _forge(tmp_path / "forged", _zeroed(solved), seal=False)
    solved.save(tmp_path / "edited", compact=True)
    meta = json.loads((tmp_path / "edited.json").read_text())
    (tmp_path / "edited.json").write_text(json.dumps(dict(meta, length=1.0), indent=2))  # its checksum kept
    report = seal_results([tmp_path], progress=False, scenarios={"Tiny": TINY})
    assert report["sealed"] == {}
    why = dict(report["refused"])
    assert "its actions replay to status 'running'" in why[str(tmp_path / "forged.json")]
    assert "edited after it was saved" in why[str(tmp_path / "edited.json")]
    assert SIDECAR_SHA256 not in json.loads((tmp_path / "forged.json").read_text())


def test_seal_seals_a_failure_without_its_trajectory_as_it_is_and_a_dry_run_writes_nothing(tmp_path):
    from ditree_gym.cli.seal import seal_results

    res = Baseline(proposer="uniform", seed=1).plan(TINY, iterations=1)
    res.save(tmp_path / "f", compact=True)
    _unseal(tmp_path / "f")
    text = (tmp_path / "f.json").read_text()
    assert seal_results([tmp_path], dry_run=True, progress=False,
                        scenarios={"Tiny": TINY})["sealed"] == {"failure-without-trajectory": 1}
    assert (tmp_path / "f.json").read_text() == text
    seal_results([tmp_path], progress=False, scenarios={"Tiny": TINY})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert not PlanResult.load(tmp_path / "f", scenario=TINY).success
