"""Kinodynamic shortcutting: shorter or unchanged, replayed from the start, deterministic, never worse.

The fixture is the committed factorial pool of Narrow (real candidates of the shipped sampler, see
tests/test_study_analysis.py), its shortest candidate rebuilt by replay.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from ditree_gym.cli import main
from ditree_gym.cli.plan import _post_shortcut
from ditree_gym.envs.dynamics import Propagation
from ditree_gym.envs.planning import replay
from ditree_gym.envs.scenarios import get_scenario
from ditree_gym.hybrid import HybridResult, ShortcutConfig, hybridize, shortcut
from ditree_gym.planners.results import PlanResult

NARROW = Path(__file__).resolve().parent.parent / "results" / "study" / "factorial" / "Narrow"
ROUNDS = 2  # the whole-path attempt plus one random pair: enough to see a shortcut kept, a few seconds


@pytest.fixture(scope="module")
def best():
    if not NARROW.is_dir():
        pytest.fail(f"the committed study results are missing ({NARROW}); they are part of the repository")
    ok = []
    for side in sorted(NARROW.glob("seed*.json")):
        meta = json.loads(side.read_text())
        if meta["status"] == "goal":
            ok.append((meta["length"], side.with_suffix("")))
    return PlanResult.load(min(ok)[1])


@pytest.fixture(scope="module")
def shortened(best):
    return shortcut(best, "Narrow", rounds=ROUNDS)


def test_a_shortcut_is_shorter_and_replays_to_the_goal_in_a_fresh_environment(best, shortened):
    assert shortened.status == "goal" and not shortened.fallback, shortened.fallback_reason
    assert shortened.shortcuts_accepted >= 1 and shortened.input_length == pytest.approx(best.length)
    assert shortened.length < best.length
    rep = replay("Narrow", shortened.actions)
    assert rep.status == "goal" and rep.length == pytest.approx(shortened.length, abs=1e-12)
    # The kept prefix is the candidate's own actions, bit for bit, up to the first shortcut's state.
    first = shortened.route[0]["from"]
    assert np.array_equal(shortened.actions[:first], best.actions[:first])
    # Each kept shortcut shortened the trajectory it was applied to.
    lengths = [best.length] + [s["length"] for s in shortened.route]
    assert all(b < a for a, b in zip(lengths, lengths[1:]))


def test_shortcutting_is_deterministic_under_its_seed(best, shortened):
    again = shortcut(best, "Narrow", rounds=ROUNDS)
    assert np.array_equal(again.actions, shortened.actions) and again.route == shortened.route


class _FailingTracker:
    """A tracker whose every execution collides at once: no shortcut can be kept."""

    def track(self, state, route_xy, robot, max_steps, rng, *, stop_index=None, max_deviation=None):
        prop = robot.propagate(state, np.zeros((1, robot.action_dim)))
        return Propagation(prop.snapshots, prop.actions, "collision", 0, prop.layout)


def test_when_no_shortcut_survives_the_input_comes_back_unchanged(best):
    res = shortcut(best, "Narrow", rounds=ROUNDS, tracker=_FailingTracker())
    assert res.fallback and res.shortcuts_accepted == 0 and res.bridges_rejected == res.bridges_verified >= 1
    assert np.array_equal(res.actions, best.actions) and res.length == pytest.approx(best.length, abs=1e-12)
    assert "none of" in res.fallback_reason


def test_hgraph_plus_shortcut_keeps_the_pools_references_and_is_never_longer():
    scen = get_scenario("Narrow")
    # An H-Graph result of the pool's three shortest candidates (the committed study keeps only the
    # fused result's sidecar, and three candidates fuse in seconds).
    ok = sorted((json.loads(p.read_text())["length"], p.with_suffix("")) for p in NARROW.glob("seed*.json")
                if json.loads(p.read_text())["status"] == "goal")
    fused = hybridize([PlanResult.load(stem) for _, stem in ok[:3]], scen)
    res = shortcut(fused, scen, rounds=1)
    assert res.length <= fused.length + 1e-12 and res.status == "goal"
    assert res.best_individual == fused.best_individual and res.labels == fused.labels
    assert res.gain_vs_best_pct >= fused.gain_vs_best_pct - 1e-9


@pytest.mark.parametrize("bad, match", [
    ({"rounds": -1}, "rounds"), ({"rounds": 1.5}, "rounds"), ({"margins": []}, "margins"),
    ({"margins": "0.3"}, "margins"), ({"margins": [0.3, float("nan")]}, "margins"), ({"min_gap": 0}, "min_gap"),
    ({"min_saving": -0.1}, "min_saving"), ({"verify_replay": "yes"}, "verify_replay"),
])
def test_bad_shortcut_settings_are_refused_naming_the_field(bad, match):
    with pytest.raises(ValueError, match=match):
        ShortcutConfig(**bad)


def test_an_unsuccessful_trajectory_is_refused(best):
    class Cut:
        actions = best.actions[:10]
        snapshots = best.snapshots[:11]

    with pytest.raises(ValueError, match="successful"):
        shortcut(Cut(), "Narrow")


def test_the_plan_commands_post_step_saves_replays_and_resumes(best, tmp_path):
    scen = get_scenario("Narrow")
    row = _post_shortcut(scen, best, tmp_path, "baseline", 1, video=False, every=8)
    stem = tmp_path / "Narrow" / "baseline+shortcut"
    assert row["shortcut_length"] <= round(best.length, 2) and stem.with_suffix(".png").is_file()
    saved = HybridResult.load(stem, scenario=scen)  # a compact-free save: states as executed
    assert replay(scen, saved.actions).status == "goal"
    mtime = stem.with_suffix(".json").stat().st_mtime_ns
    assert _post_shortcut(scen, best, tmp_path, "baseline", 1, video=False, every=8) == row
    assert stem.with_suffix(".json").stat().st_mtime_ns == mtime  # reused, not made again
    _post_shortcut(scen, best, tmp_path, "baseline", 2, video=False, every=8)  # other rounds: made again
    assert stem.with_suffix(".json").stat().st_mtime_ns != mtime
    mtime = stem.with_suffix(".json").stat().st_mtime_ns
    from ditree_gym.hybrid import params as P

    P.POSTPROCESS_REVISION += 1  # new shortcutting code: the same input and rounds are shortcut again
    try:
        _post_shortcut(scen, best, tmp_path, "baseline", 2, video=False, every=8)
    finally:
        P.POSTPROCESS_REVISION -= 1
    assert stem.with_suffix(".json").stat().st_mtime_ns != mtime


def test_shortcut_rounds_without_post_is_refused_before_planning(tmp_path, capsys):
    code = main(["plan", "--scenario", "Narrow", "--shortcut-rounds", "2", "--out", str(tmp_path / "o")])
    assert code == 2 and "--post shortcut" in capsys.readouterr().err and not (tmp_path / "o").exists()
    code = main(["plan", "--scenario", "Narrow", "--post", "shortcut", "--shortcut-rounds", "-1",
                 "--out", str(tmp_path / "o")])
    assert code == 2 and "rounds" in capsys.readouterr().err and not (tmp_path / "o").exists()


# ----- the tracker's attempts ----------------------------------------------------------------------

def test_the_tracker_falls_back_to_a_carrot_held_off_the_walls():
    """RaceTrack's shortest committed candidate grazes the walls: tracking its own route with the
    carrot on it collides within a few units; the default attempts (route, then 0.45 and 0.6 off the
    walls) reach the goal, within 3% of the candidate's length (measured 1.3%)."""
    from ditree_gym.hybrid import ExpertTracker, track_route
    from ditree_gym.metrics import path_length
    from ditree_gym.robots import as_robot

    scen = get_scenario("RaceTrack")
    cand = PlanResult.load(NARROW.parent / "RaceTrack" / "seed242-dgb0.15-rs1", scenario=scen)
    route = np.vstack([cand.xy, scen.goal_xy])
    robot = as_robot(scen)
    on_route = ExpertTracker(wall_margins=(None,))
    assert track_route(cand.snapshots[0], route, robot, tracker=on_route).status == "collision"
    tracker = ExpertTracker()
    got = track_route(cand.snapshots[0], route, robot, tracker=tracker)
    assert got.status == "goal" and tracker.attempts >= 2
    assert path_length(np.vstack([cand.xy[:1], got.xy])) <= 1.03 * cand.length
    rep = replay(scen, got.actions)  # the attempt kept is an execution from the start, as any other
    assert rep.status == "goal" and np.array_equal(rep.snapshots[1:], got.snapshots)


def test_a_carrot_near_a_wall_is_moved_to_the_clearance_asked_for():
    from ditree_gym.hybrid import ExpertTracker
    from ditree_gym.robots import as_robot

    scen = get_scenario("RaceTrack")
    robot = as_robot(scen)
    near = np.array([-19.19, 4.64])  # where the on-route attempt above hits the wall
    before = scen.maze.disk_clearance(near[None], 5.0)[0]
    moved = ExpertTracker.off_walls(near, robot, 0.45)
    assert before < 1.2 + 0.45 and scen.maze.disk_clearance(moved[None], 5.0)[0] >= 1.2 + 0.45 - 1e-6
    assert np.array_equal(ExpertTracker.off_walls(near, robot, None), near)


@pytest.mark.parametrize("bad", [(), (-0.1,), ("x",), (True,), (float("inf"),)])
def test_bad_wall_margins_are_refused(bad):
    from ditree_gym.hybrid import ExpertTracker

    with pytest.raises(ValueError, match="wall_margins"):
        ExpertTracker(wall_margins=bad)
