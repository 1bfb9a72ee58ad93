"""Nothing wrong is ever reported as a result: resume identity, exact labels, checks before planning,
damaged and mixed files. Each test is a regression test of a defect seen before (issue 12)."""

import json
import math
import os

import numpy as np
import pytest
from conftest import SMALL_MAP, counting_factory as counting

from ditree_gym._io import write_json
from ditree_gym.envs.planning import replay
from ditree_gym.envs.scenarios import make_scenario
from ditree_gym.agents import Baseline, DGBOnly, ResultClash, SeedOnly, make_agent
from ditree_gym.planners import PlanResult, PoolResult, ResultLoadError
from ditree_gym.planners.results import candidate_label, exact_number
from ditree_gym.store import Stem

TINY = make_scenario(SMALL_MAP, (1, 1), (1, 2), name="Tiny")


# ----- what a saved result is matched on -----------------------------------------------------------

def test_two_custom_problems_under_one_name_never_share_a_result(tmp_path):
    a = make_scenario(SMALL_MAP, (1, 1), (1, 2), name="Custom")
    b = make_scenario(SMALL_MAP, (3, 1), (1, 2), name="Custom")  # same name, another start
    assert a.fingerprint != b.fingerprint
    log = []
    first = Baseline(proposer=counting(log)).plan(a, iterations=3, out=tmp_path)
    assert np.allclose(first.xy[0], a.start_xy)
    with pytest.raises(ResultClash, match="problem"):
        Baseline(proposer=counting(log)).plan(b, iterations=3, out=tmp_path)
    assert log == [1.0]  # refused before planning
    # Unnamed custom problems are named by their content, so they do not even share a folder.
    c = make_scenario(SMALL_MAP, (1, 1), (1, 2))
    d = make_scenario(SMALL_MAP, (3, 1), (1, 2))
    assert c.name != d.name and c.name.startswith("Custom-")
    rc = Baseline(proposer=counting(log)).plan(c, iterations=3, out=tmp_path)
    rd = Baseline(proposer=counting(log)).plan(d, iterations=3, out=tmp_path)
    assert np.allclose(rc.xy[0], c.start_xy) and np.allclose(rd.xy[0], d.start_xy)


def test_a_result_records_the_problem_proposer_and_revision_it_is_matched_on(tmp_path):
    res = Baseline(proposer="uniform").plan(TINY, iterations=2, out=tmp_path)
    saved = PlanResult.load(tmp_path / "Tiny" / res.label, scenario=TINY)  # replayed: a custom maze's needs its map
    ident = saved.identity
    assert ident["problem"]["fingerprint"] == TINY.fingerprint and ident["env_revision"] == 1
    assert ident["proposer_identity"] == {"name": "uniform", "chunk": 64, "hold_steps": 8, "action_horizon": 64}
    assert ident["budget_iterations"] == 2 and ident["budget_clock"] == "cpu"  # Budget defaults to cpu, as the command lines
    assert "agent" not in ident  # a candidate is the same run whichever agent asked for it


def test_the_learned_sampler_is_identified_by_its_checkpoint_hash():
    from ditree_gym.planners.proposer import proposer_factory, proposer_identity
    from ditree_gym.sampler.sampler import ASSET_DIR
    from ditree_gym._io import sha256_file

    _, factory = proposer_factory("flow")
    full, warm = proposer_identity(factory(1.0)), proposer_identity(factory(0.5))
    assert full["checkpoint"] == sha256_file(ASSET_DIR / "flow.pt")[:16]
    assert "steering" not in full and warm["steering"] == sha256_file(ASSET_DIR / "steering.npz")[:16]


def test_another_agent_with_the_same_runs_reuses_them(tmp_path):
    log = []
    DGBOnly(proposer=counting(log), dgbs=[0.5, 0.85]).plan(TINY, iterations=2, out=tmp_path / "a")
    assert len(log) == 2
    log.clear()
    # The baseline (seed 42, DGB 0.85, RS 1) is one of those runs: loaded, not planned.
    Baseline(proposer=counting(log)).plan(TINY, iterations=2, out=tmp_path / "a")
    assert log == []


# ----- labels ----------------------------------------------------------------------------------------

def test_labels_are_exact_so_close_values_never_share_a_file(tmp_path):
    assert exact_number(0.85) == "0.85" and exact_number(1.0) == "1" and exact_number(0.5000001) == "0.5000001"
    assert candidate_label({"seed": 42, "dgb": 0.5, "rs": 1.0}) != candidate_label({"seed": 42, "dgb": 0.5000001, "rs": 1.0})
    pool = DGBOnly(proposer="uniform", dgbs=[0.5, 0.5000001]).plan(TINY, iterations=2, out=tmp_path)
    assert [c.label for c in pool.candidates] == ["seed42-dgb0.5-rs1", "seed42-dgb0.5000001-rs1"]
    assert json.loads((tmp_path / "Tiny" / "summary.json").read_text())["candidates"] == 2


def test_a_candidate_given_twice_is_refused_before_planning():
    with pytest.raises(ValueError, match=r"more than once: \['seed42-dgb0.85-rs1'\]"):
        SeedOnly(proposer="uniform", seeds=[42, 42])


# ----- checks before any planning --------------------------------------------------------------------

@pytest.mark.parametrize("out", ["", "   "])
def test_an_empty_out_is_refused(out):
    log = []
    with pytest.raises(ValueError, match="must be a folder path"):
        Baseline(proposer=counting(log)).plan(TINY, iterations=2, out=out)
    assert log == []


def test_an_out_that_is_a_file_is_refused_before_planning(tmp_path):
    log = []
    (tmp_path / "f").write_text("x")
    for out in (tmp_path / "f", tmp_path / "f" / "below"):
        with pytest.raises(ValueError, match="(is not a folder|cannot be written)"):
            SeedOnly(proposer=counting(log), seeds=[1, 2]).plan(TINY, iterations=2, out=out)
    assert log == []


@pytest.mark.parametrize("bad", [{"delta": "big"}, {"delta": -1}, {"delta": math.nan}, {"max_rounds": 1.5},
                                 {"verify_replay": "no"}, {"strategy": "nearest"}])
def test_bad_hgraph_settings_fail_when_the_agent_is_made(bad):
    with pytest.raises(ValueError, match="H-Graph"):
        make_agent("hgraph-rs", proposer="uniform", hgraph=bad)


@pytest.mark.parametrize("kw", [{"edge_steps": 0}, {"batch": 0}, {"edge_steps": 2.5}, {"batch": True}])
def test_bad_edge_settings_fail_when_the_agent_is_made(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        SeedOnly(proposer="uniform", **kw)


def test_make_agent_with_a_non_string_name_is_a_type_error():
    with pytest.raises(TypeError, match="agent name must be a string"):
        make_agent(None)


# ----- damaged and mixed files ---------------------------------------------------------------------

def _planned(tmp_path, seed=1, iterations=3):
    res = Baseline(proposer="uniform", seed=seed).plan(TINY, iterations=iterations, out=tmp_path)
    return res, tmp_path / "Tiny" / res.label


def test_a_pair_mixed_by_an_interrupted_save_is_refused(tmp_path):
    a, stem = _planned(tmp_path, seed=1)
    b, _ = _planned(tmp_path / "other", seed=2)
    # A kill between the two swaps of save(): b's arrays are in place, a's sidecar is still there.
    b.save(tmp_path / "b")
    os.replace(Stem.of(tmp_path / "b").npz, Stem.of(stem).npz)
    with pytest.raises(ResultLoadError, match="not the array file"):
        PlanResult.load(stem)


def test_arrays_cut_short_are_refused(tmp_path):
    res, stem = _planned(tmp_path, iterations=40)
    assert res.steps > 3
    npz = Stem.of(stem).npz
    with np.load(npz) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["actions"] = arrays["actions"][:3]
    np.savez_compressed(npz, **arrays)
    with pytest.raises(ResultLoadError, match=str(npz.name)):
        PlanResult.load(stem)


@pytest.mark.parametrize("damage", ["empty_npz", "truncated_npz", "missing_key", "params_null", "json_list",
                                    "truncated_json"])
def test_damaged_files_are_named_and_a_pool_replans_only_them(tmp_path, damage):
    log = []
    agent = SeedOnly(proposer=counting(log), seeds=[1, 2, 3])
    pool = agent.plan(TINY, iterations=3, out=tmp_path)
    stem = tmp_path / "Tiny" / pool.candidates[1].label
    npz, js = Stem.of(stem).npz, Stem.of(stem).json
    meta = json.loads(js.read_text())
    if damage == "empty_npz":
        npz.write_bytes(b"")
    elif damage == "truncated_npz":
        npz.write_bytes(npz.read_bytes()[:100])
    elif damage == "missing_key":
        del meta["length"]
        js.write_text(json.dumps(meta))
    elif damage == "params_null":
        meta["params"] = None
        js.write_text(json.dumps(meta))
    elif damage == "json_list":
        js.write_text("[1, 2]")
    else:
        js.write_text(js.read_text()[:40])
    with pytest.raises(ResultLoadError, match=js.stem):
        PlanResult.load(stem)
    log.clear()
    with pytest.warns(UserWarning, match=js.stem):
        again = agent.plan(TINY, iterations=3, out=tmp_path)
    assert log == [1.0]  # only the damaged candidate was planned again
    for x, y in zip(pool.candidates, again.candidates):
        assert np.array_equal(x.actions, y.actions)  # and identically, since the seed fixes it


def test_a_killed_saves_temporaries_are_cleaned_and_never_read(tmp_path):
    pool = SeedOnly(proposer="uniform", seeds=[1, 2]).plan(TINY, iterations=2, out=tmp_path)
    folder = tmp_path / "Tiny"
    stale = [folder / ".seed1-dgb0.85-rs1.ditree-tmp-x1y2z3.npz", folder / ".summary.ditree-tmp-abc.json"]
    for p in stale:
        p.write_bytes(b"half")
    again = SeedOnly(proposer="uniform", seeds=[1, 2]).plan(TINY, iterations=2, out=tmp_path)
    assert not any(p.exists() for p in stale)
    assert [c.label for c in again.candidates] == [c.label for c in pool.candidates]


def test_a_truncated_summary_names_the_file(tmp_path):
    SeedOnly(proposer="uniform", seeds=[1, 2]).plan(TINY, iterations=2, out=tmp_path)
    path = tmp_path / "Tiny" / "summary.json"
    path.write_text(path.read_text()[:30])
    with pytest.raises(ResultLoadError, match="summary.json"):
        PoolResult.load(tmp_path / "Tiny")


def test_summaries_are_strict_json_without_nan(tmp_path):
    write_json(tmp_path / "x.json", {"a": math.nan, "b": [math.inf, 1.0], "c": np.float64("nan")})

    def refuse(name):
        raise AssertionError(f"non-standard JSON constant {name}")

    assert json.loads((tmp_path / "x.json").read_text(), parse_constant=refuse) == {"a": None, "b": [None, 1.0], "c": None}
    # A pool with no success at all.
    SeedOnly(proposer="uniform", seeds=[1, 2]).plan(TINY, iterations=1, out=tmp_path)
    json.loads((tmp_path / "Tiny" / "summary.json").read_text(), parse_constant=refuse)


# ----- compact results (what a committed study holds) ------------------------------------------------

def test_a_compact_result_rebuilds_its_states_by_replay_and_refuses_edited_actions(tmp_path):
    res = Baseline(proposer="uniform", seed=1).plan(TINY, iterations=40)
    assert res.success
    res.save(tmp_path / "c", compact=True)
    back = PlanResult.load(tmp_path / "c", scenario=TINY)
    assert np.array_equal(back.snapshots, res.snapshots) and back.length == res.length
    light = PlanResult.load(tmp_path / "c", replay=False)
    # Without replay there are no states: a compact file holds the actions only.
    assert light.snapshots is None and light.xy is None and np.array_equal(light.actions, res.actions)
    # Edited actions with a re-computed checksum still fail: the replay no longer reproduces the states.
    npz, js = Stem.of(tmp_path / "c").npz, Stem.of(tmp_path / "c").json
    with np.load(npz) as data:
        assert set(data.files) == {"actions"}
        actions = data["actions"].copy()
    actions[5:] = 0.0
    np.savez_compressed(npz, actions=actions)
    from ditree_gym._io import sha256_file

    meta = json.loads(js.read_text())
    meta["arrays"]["sha256"] = sha256_file(npz)
    js.write_text(json.dumps(meta))
    with pytest.raises(ResultLoadError, match="replay"):
        PlanResult.load(tmp_path / "c", scenario=TINY)


def test_a_result_that_no_longer_replays_names_the_mujoco_versions(tmp_path):
    import mujoco

    from ditree_gym.planners.results import mujoco_hint

    res = Baseline(proposer="uniform", seed=1).plan(TINY, iterations=40)
    assert res.params["mujoco"] == mujoco.__version__  # recorded with every run (provenance, not identity)
    res.save(tmp_path / "c", compact=True)
    js = Stem.of(tmp_path / "c").json
    meta = json.loads(js.read_text())
    meta["length"] += 1.0  # as if the arithmetic had changed: the replay no longer gives the saved length
    meta["params"]["mujoco"] = "0.0.1"
    js.write_text(json.dumps(meta))
    with pytest.raises(ResultLoadError, match=r"planned under MuJoCo 0\.0\.1, replayed under " + mujoco.__version__):
        PlanResult.load(tmp_path / "c", scenario=TINY)
    assert mujoco_hint({"mujoco": mujoco.__version__}) == ""
    assert "does not record" in mujoco_hint({})


def test_the_committed_study_replays_under_the_pinned_mujoco():
    """Committed results are replayed bit for bit; a MuJoCo release that changes the integrator's
    arithmetic (4.1.0 did) turns them into collisions. pyproject.toml pins the version they replay under."""
    from pathlib import Path

    study = Path(__file__).resolve().parent.parent / "results" / "study"
    for stem in (study / "factorial" / "Shapes2" / "seed42-dgb0.85-rs1", study / "rs" / "Narrow" / "seed42-dgb0.85-rs0"):
        res = PlanResult.load(stem)  # raises, naming the versions, when it does not replay
        assert res.success and res.snapshots.shape[0] == res.steps + 1


def test_a_compact_failure_keeps_its_summary_but_no_trajectory(tmp_path):
    res = Baseline(proposer="uniform", seed=1).plan(TINY, iterations=8)  # ends on a node one edge out
    assert not res.success and len(res.actions) > 0
    res.save(tmp_path / "f", compact=True)
    npz, js = Stem.of(tmp_path / "f").npz, Stem.of(tmp_path / "f").json
    with np.load(npz) as data:
        assert data["actions"].shape == (0, 8)
    back = PlanResult.load(tmp_path / "f", scenario=TINY)
    assert not back.success and back.status == res.status and back.length == res.length
    assert back.actions.shape == (0, 8) and np.array_equal(back.snapshots, res.snapshots[:1])
    assert json.loads(js.read_text())["steps"] == len(res.actions)  # the summary is the run's own
    # A sidecar that claims a success without its trajectory is refused.
    meta = json.loads(js.read_text())
    meta["success"], meta["status"] = True, "goal"
    js.write_text(json.dumps(meta))
    with pytest.raises(ResultLoadError, match="without its trajectory"):
        PlanResult.load(tmp_path / "f", scenario=TINY)


# ----- the learned sampler under an iteration budget -------------------------------------------------

GOAL_TWO_CELLS = make_scenario(SMALL_MAP, (1, 1), (1, 3), name="TwoCells")


def test_compact_files_keep_float32_actions_only_when_that_is_exact(tmp_path):
    res = make_agent("baseline", seed=0, progress=False).plan(GOAL_TWO_CELLS, iterations=48)
    res.save(tmp_path / "flow", compact=True)
    with np.load(tmp_path / "flow.npz") as data:
        assert data["actions"].dtype == np.float32  # the sampler's torques are float32 numbers
    back = PlanResult.load(tmp_path / "flow", scenario=GOAL_TWO_CELLS)
    assert back.actions.dtype == np.float64 and np.array_equal(back.actions, res.actions)
    assert np.array_equal(back.snapshots, res.snapshots)
    uni = Baseline(proposer="uniform", seed=1).plan(TINY, iterations=40)
    assert uni.success  # a failure would keep no actions at all
    uni.save(tmp_path / "uniform", compact=True)
    with np.load(tmp_path / "uniform.npz") as data:
        assert data["actions"].dtype == np.float64  # uniform draws need all 64 bits


def test_the_learned_planner_is_bit_identical_under_a_seed_and_replays_to_the_goal():
    a = make_agent("baseline", seed=0, progress=False).plan(GOAL_TWO_CELLS, iterations=48)
    b = make_agent("baseline", seed=0, progress=False).plan(GOAL_TWO_CELLS, iterations=48)
    c = make_agent("baseline", seed=1, progress=False).plan(GOAL_TWO_CELLS, iterations=48)
    assert a.params["proposer"] == "flow" and a.success  # the sampler walks two open cells well within 48 edges
    assert np.array_equal(a.actions, b.actions) and np.array_equal(a.snapshots, b.snapshots)
    assert a.iterations == b.iterations and a.tree_size == b.tree_size
    assert not (a.actions.shape == c.actions.shape and np.array_equal(a.actions, c.actions))
    rep = replay(GOAL_TWO_CELLS, a.actions)
    assert rep.status == "goal" and np.array_equal(rep.snapshots, a.snapshots) and rep.length == a.length


def test_a_scenario_named_twice_on_the_command_line_is_refused(tmp_path, capsys):
    from ditree_gym.cli import main

    assert main(["plan", "--scenario", "Narrow", "Narrow", "--agent", "rrt", "--iterations", "2",
                 "--out", str(tmp_path), "--no-video", "--no-progress"]) == 2
    assert "Narrow more than once" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # refused before anything was planned or written
