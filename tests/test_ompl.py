"""OMPL's control planners as peers (ditree_gym/planners/ompl.py, the agents in ditree_gym/agents/ompl.py): construction, honesty of their
results, the propagator against the project's dynamics, determinism, and bad input."""

import hashlib
import json
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from ditree_gym._io import SIDECAR_SHA256, content_sha256
from ditree_gym.envs.dynamics import AntDynamics, smooth_random_actions
from ditree_gym.envs.planning import replay
from ditree_gym.envs.scenarios import get_scenario, make_scenario
from ditree_gym.envs.validity import StateValidity
from ditree_gym.agents import AGENTS, make_agent
from ditree_gym.agents import registry
from ditree_gym.agents.ompl import OMPL_AGENTS
from ditree_gym.agents.registry import plan_job_of
from ditree_gym.bench import peers
from ditree_gym.params import SUCCESS_RADIUS
from ditree_gym.planners import Budget, PlanResult
from ditree_gym.planners import ompl as ompl_planners
from ditree_gym.planners.ompl import OMPLPlanner, OMPLUnavailable, import_ompl, planner_class_name, probe_planners
from ditree_gym.planners.params import REPLAY_ATOL
from ditree_gym.robots import as_robot
from ditree_gym.robots.ant import AntRobot

from conftest import SMALL_MAP

try:
    import_ompl()
    HAVE_OMPL = True
except OMPLUnavailable:
    HAVE_OMPL = False
needs_ompl = pytest.mark.skipif(not HAVE_OMPL, reason="OMPL's Python bindings are not installed (pip install 'ditree-gym[ompl]')")

TINY = make_scenario(SMALL_MAP, (1, 1), (1, 2), name="Tiny")
#: Seed and iteration budget with which each planner reaches TINY's goal (measured; the runs are
#: deterministic under an iteration budget, so a change of the peers shows up as a failure here).
SOLVING = {"rrt": (1, 400), "kpiece": (1, 1300), "est": (1, 600), "syclop-rrt": (1, 1000), "syclop-est": (4, 1500)}


def _digest(res: PlanResult) -> str:
    h = hashlib.sha256()
    for a in (res.actions, res.snapshots, res.tree_xy, res.tree_parent):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _check_honest(res: PlanResult):
    """Whatever a run returns, it is what a fresh environment does with its actions."""
    rep = replay(TINY, res.actions)
    assert np.array_equal(rep.snapshots, res.snapshots)
    assert res.length == rep.length
    if res.success:
        assert res.status == "goal" and rep.status == "goal" and res.replay_identical
        assert res.stats["replay_max_diff"] == 0.0 and res.time_to_solution is not None
        assert len(res.actions) <= res.stats["path_steps"]  # cut at the first step inside the disk
    else:
        assert res.status in ("iterations", "time", "replay_mismatch") and res.time_to_solution is None
        assert rep.status != "goal" or res.status == "replay_mismatch"


# ----- what the bindings offer -------------------------------------------------------------------------

@needs_ompl
def test_which_control_planners_construct():
    probe = probe_planners()
    classes = ("RRT", "KPIECE1", "EST", "SyclopRRT", "SyclopEST")
    assert {k: probe[k] for k in classes} == dict.fromkeys(classes, "ok")
    # The module docstring says SST and PDST are unreachable with ompl 2.0.1; a wheel that binds them fails here.
    for cls in ("SST", "PDST"):
        assert "no constructor defined" in probe[cls]
    assert ompl_planners.ompl_version() == ompl_planners.OMPL_VERSION


def test_every_ompl_agent_constructs_from_its_preset():
    assert set(OMPL_AGENTS) == {"ompl-rrt", "ompl-kpiece", "ompl-est", "ompl-syclop-rrt", "ompl-syclop-est"}
    assert set(OMPL_AGENTS) <= set(AGENTS)
    for name in OMPL_AGENTS:
        agent = make_agent(name)  # needs no ompl: it is imported when planning
        assert [c.label for c in agent.candidates()] == ["seed42-dgb0.05"] and agent.reference() == "seed42-dgb0.05"
        assert agent.budget.seconds == 120 and not agent.pool
        assert agent.proposer_name == f"ompl-{agent.ompl_planner}"
        params = agent.run_params(TINY, agent.candidates()[0], agent.budget)
        assert params["proposer_identity"]["planner"] == agent.ompl_planner and params["agent"] == name
    assert make_agent("ompl-rrt", seed=7, dgb=0.3, proposer="uniform").candidates()[0].label == "seed7-dgb0.3"


# ----- bad input ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("make, error, message", [
    (lambda: OMPLPlanner(TINY, "prm"), KeyError, "unknown OMPL planner 'prm'; known: rrt, kpiece, est"),
    (lambda: planner_class_name(3), TypeError, "named by a string"),
    (lambda: OMPLPlanner(TINY, "sst"), ValueError, "SST cannot be constructed from ompl 2.0.1"),
    (lambda: OMPLPlanner(TINY, "PDST"), ValueError, "PDST cannot be constructed"),
    (lambda: make_agent("ompl-sst"), KeyError,
     "unknown agent 'ompl-sst'; known: .*ompl-rrt, ompl-kpiece, ompl-est, ompl-syclop-rrt, ompl-syclop-est"),
    (lambda: make_agent("ompl-syclop-rrt", decomposition="voronoi"), ValueError, "decomposition must be one of auto"),
    (lambda: OMPLPlanner(TINY, "rrt", decomposition="single"), ValueError, "RRT takes no decomposition"),
    (lambda: make_agent("ompl-syclop-est", dgb=0.5), ValueError, "SyclopEST's goal bias cannot be set"),
    (lambda: make_agent("ompl-rrt", seed=0), ValueError, "OMPL's RNG takes seeds from 1"),
    (lambda: make_agent("ompl-kpiece", dgb=0.5), ValueError, "KPIECE1's goal bias cannot be set"),
    (lambda: make_agent("ompl-est", dgb=0.5), ValueError, "EST's goal bias cannot be set"),
    (lambda: make_agent("ompl-rrt", dgb=1.5), ValueError, r"goal bias \(DGB\) must be a number in \[0, 1\]"),
    (lambda: make_agent("ompl-rrt", proposer="flow"), ValueError, "OMPL samples its own controls"),
    (lambda: make_agent("ompl-rrt", budget=0), ValueError, "positive number of seconds"),
    (lambda: make_agent("ompl-rrt", iterations=2.5), ValueError, "positive integer"),
    (lambda: OMPLPlanner(TINY).plan("ten"), TypeError, "an OMPL budget is a Budget or a number of seconds"),
    (lambda: OMPLPlanner(TINY).plan(None), ValueError, "no planning budget"),
    (lambda: make_agent("ompl-rrt").plan(TINY, budget=-1), ValueError, "positive number of seconds"),
])
def test_bad_input_is_a_clear_error(make, error, message):
    with pytest.raises(error, match=message):
        make()


def test_a_missing_ompl_names_the_extra(monkeypatch):
    for mod in ("ompl", "ompl.base", "ompl.control", "ompl.util"):
        monkeypatch.setitem(sys.modules, mod, None)  # `import ompl` now raises ImportError
    with pytest.raises(ImportError, match=r"pip install 'ditree-gym\[ompl\]'"):
        import_ompl()
    agent = make_agent("ompl-rrt")  # constructing needs no ompl
    with pytest.raises(OMPLUnavailable, match=r"ditree-gym\[ompl\]"):
        agent.plan(TINY, iterations=5)


# ----- the propagator is the project's dynamics ------------------------------------------------------

@needs_ompl
def test_ompl_propagation_is_ant_dynamics_propagate():
    ob, oc, ou = import_ompl()
    prob = ompl_planners._ControlProblem(as_robot(TINY), ob, oc)
    dyn, validity = AntDynamics(), StateValidity(TINY.maze, TINY.goal_xy)
    root = dyn.initial_snapshot(TINY.start_xy)
    action = smooth_random_actions(np.random.default_rng(0), 1)[0]
    control = prob.si.allocControl()
    for j in range(8):
        control[j] = float(action[j])
    start, result = prob.start_state(root), prob.space.allocState()
    prob.si.propagate(start, control, 10, result)  # OMPL: 10 steps of one env step each
    want = dyn.propagate(root, np.tile(action, (10, 1)), validity, stop_at_goal=False)
    assert want.status == "running"
    snap, verdict, latch = prob.read(result)
    assert np.array_equal(snap, want.snapshots[-1]) and verdict == 0 and not latch  # the full integration state
    assert prob.si.isValid(result)

    # Beside a wall: OMPL stops at the step whose sub-steps put the 1.2 disk into the wall, as AntDynamics does.
    near = dyn.initial_snapshot(TINY.start_xy + np.array([0.0, 0.75]))  # 0.05 clear of the top wall
    push = np.tile(np.array([1.0, 1.0, -1.0, -1.0, 1.0, 1.0, -1.0, -1.0]), (40, 1))
    want = dyn.propagate(near, push, validity, stop_at_goal=False)
    assert want.status in ("collision", "flip")
    for j in range(8):
        control[j] = float(push[0, j])
    steps = prob.si.propagateWhileValid(prob.start_state(near), control, 40, result)
    assert steps == want.event_step  # the valid prefix
    if steps:
        assert np.array_equal(prob.read(result)[0], want.snapshots[steps - 1])
    stepped = prob.space.allocState()
    prob.si.propagate(prob.start_state(want.snapshots[steps - 1] if steps else near), control, 1, stepped)
    assert not prob.si.isValid(stepped) and prob.read(stepped)[1] in (1, 2)

    # A motion that fails at its first step still pays for its whole look-ahead, and is counted as such.
    inside = dyn.initial_snapshot(TINY.start_xy + np.array([0.0, 0.9]))  # the disk 0.1 into the top wall
    before = (prob.calls, prob.simulated_steps, prob.lookaheads, prob.first_step_failures)
    prob.si.propagate(prob.start_state(inside), control, 1, stepped)
    assert not prob.si.isValid(stepped)
    after = (prob.calls, prob.simulated_steps, prob.lookaheads, prob.first_step_failures)
    assert np.subtract(after, before).tolist() == [1, ompl_planners.LOOKAHEAD_STEPS, 1, 1]


# ----- planning: honest results, determinism, files -------------------------------------------------

@needs_ompl
@pytest.mark.parametrize("planner", ["rrt", "kpiece", "est", "syclop-rrt", "syclop-est"])
def test_each_planner_solves_tiny_and_its_success_replays(planner):
    seed, iterations = SOLVING[planner]
    res = OMPLPlanner(TINY, planner, seed=seed).plan(120, iterations=iterations)
    assert res.success, (planner, res.status, res.iterations)
    _check_honest(res)
    assert res.iterations <= iterations and res.tree_size >= 2 and res.tree_parent[0] == -1
    assert res.stats["env_steps"] > 0 and res.params["ompl_planner"] == planner_class_name(planner)


@needs_ompl
def test_a_failure_says_so_and_replays_as_reported():
    res = OMPLPlanner(TINY, "kpiece", seed=5).plan(120, iterations=30)
    assert not res.success and res.status == "iterations" and res.iterations == 30
    _check_honest(res)
    assert res.stats["replay_status"] == "running"


@needs_ompl
def test_a_time_budget_ends_the_run():
    res = OMPLPlanner("Narrow", "est", seed=3).plan(2.0)  # Narrow is far out of reach in 2 s
    assert not res.success and res.status == "time"
    # The budget counts from the call; the bound only says the run stopped (generous: CI machines are loaded).
    assert res.wall_time >= 2.0 and res.stats["search_time"] < 30.0 and res.iterations > 0


@needs_ompl
def test_a_seed_and_an_iteration_budget_fix_the_run_bit_for_bit():
    runs = {}
    for seed in (3, 7, 3):
        res = OMPLPlanner(TINY, "rrt", seed=seed).plan(120, iterations=60)
        runs.setdefault(seed, []).append(_digest(res))
    assert runs[3][0] == runs[3][1] != runs[7][0]
    # A live robot is planned for as its scenario is (the Ant records no robot key).
    res = OMPLPlanner(as_robot(TINY), "rrt", seed=3).plan(120, iterations=60)
    assert _digest(res) == runs[3][0] and "robot" not in res.params
    # A fresh process (where OMPL's generators start from scratch) gives the same run.
    here = Path(__file__).resolve().parent
    code = (f"import sys; sys.path.insert(0, {str(here)!r}); from test_ompl import TINY, _digest; "
            "from ditree_gym.planners.ompl import OMPLPlanner; "
            "print('DIGEST', _digest(OMPLPlanner(TINY, 'rrt', seed=3).plan(120, iterations=60)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True,
                         cwd=here.parent).stdout
    assert f"DIGEST {runs[3][0]}" in out


@needs_ompl
def test_a_replay_mismatch_is_reported_not_hidden(monkeypatch):
    def drifting_replay(robot, actions):
        rep = replay(robot.scenario, actions)
        rep.snapshots[1:] += 1e-6  # as if the env diverged from OMPL's states
        return rep

    monkeypatch.setattr(AntRobot, "replay", drifting_replay)  # the robot's replay is the planner's check
    seed, iterations = SOLVING["rrt"]
    with pytest.warns(UserWarning, match="replay_mismatch"):
        res = OMPLPlanner(TINY, "rrt", seed=seed).plan(120, iterations=iterations)
    assert not res.success and res.status == "replay_mismatch" and res.time_to_solution is None
    assert res.stats["ompl_exact"] and res.stats["replay_max_diff"] > REPLAY_ATOL and res.replay_identical is False


@needs_ompl
def test_an_ompl_agent_saves_resumes_and_acts(tmp_path):
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    seed, iterations = SOLVING["est"]
    agent = make_agent("ompl-est", seed=seed, progress=False)
    res = agent.plan(TINY, iterations=iterations, out=tmp_path)
    assert res.success and (tmp_path / "Tiny" / "seed1-dgb0.05.npz").is_file()
    loaded = PlanResult.load(tmp_path / "Tiny" / "seed1-dgb0.05", scenario=TINY)
    assert np.array_equal(loaded.actions, res.actions) and loaded.status == "goal"
    again = make_agent("ompl-est", seed=seed, progress=False).plan(TINY, iterations=iterations, out=tmp_path)
    assert again.wall_time == res.wall_time  # loaded, not planned again
    from ditree_gym.agents import ResultClash

    with pytest.raises(ResultClash):  # the same label by another planner is another run
        make_agent("ompl-rrt", seed=seed, progress=False).plan(TINY, iterations=iterations, out=tmp_path)

    env = Monitor(gym.make("DiTreeAntMaze-Custom", maze_map=SMALL_MAP, start_cell=(1, 1), goal_cell=(1, 2)))
    rewards, lengths = evaluate_policy(agent, env, n_eval_episodes=1, return_episode_rewards=True)
    assert rewards == [1.0] and lengths == [len(res.actions)]


@needs_ompl
def test_the_plan_command_runs_an_ompl_agent(tmp_path, capfd):
    from ditree_gym.cli import main

    rc = main(["plan", "--scenario", "Narrow", "--agent", "ompl-kpiece", "--iterations", "20", "--no-video",
               "--no-progress", "--out", str(tmp_path)])
    out = capfd.readouterr().out
    assert rc == 0
    rows = json.loads(out)["results"]  # OMPL's own log lines stay off stdout
    (row,) = rows
    assert {k: row[k] for k in ("scenario", "solved", "length", "interrupted")} == {
        "scenario": "Narrow", "solved": "no", "length": None, "interrupted": False}
    assert row["planning_cpu_s"] > 0 and str(tmp_path / "Narrow" / "seed42-dgb0.05.json") in row["files"]
    res = PlanResult.load(tmp_path / "Narrow" / "seed42-dgb0.05")
    assert res.status == "iterations" and res.iterations == 20 and (tmp_path / "Narrow" / "seed42-dgb0.05.png").is_file()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _ = replay("Narrow", res.actions)  # the saved path replays


# ----- Syclop: the decomposition, what ompl 2.0.1 does with it ---------------------------------------------

@needs_ompl
def test_ompl_2_0_1_drops_a_python_decompositions_projection():
    # The module docstring says Syclop's maze-cell decomposition cannot reach C++ with ompl 2.0.1 (C++ locates
    # every state at coordinate 0); a wheel that fixes the trampoline fails here, and "auto" then gives "cells".
    assert ompl_planners.syclop_projection_reaches_cpp() is False
    assert ompl_planners.resolve_decomposition("auto") == "single"
    with pytest.raises(ValueError, match="never copies it back"):
        ompl_planners.resolve_decomposition("cells")
    with pytest.raises(ValueError, match="never copies it back"):
        OMPLPlanner(TINY, "syclop-rrt", decomposition="cells").plan(iterations=5)
    ident = OMPLPlanner("Narrow", "syclop-est").identity()["decomposition"]
    assert ident["kind"] == "single" and ident["regions_per_side"] == 1
    lo, hi = np.array(ident["low"]), np.array(ident["high"])
    assert np.all(lo < 0) and np.all(hi > 0)  # coordinate (0, 0), where 2.0.1 locates every state, is inside
    box = make_scenario(SMALL_MAP, (1, 1), (1, 2)).maze.bounds
    assert np.all(lo <= box[0]) and np.all(hi >= box[1])


@needs_ompl
@pytest.mark.parametrize("scenario", ["Narrow", "Shapes2"])
def test_the_cell_decomposition_maps_xy_to_its_maze_cell_and_keeps_walls_out(scenario):
    """The "cells" grid (the decomposition a wheel passing projections would run): regions are the maze's cells,
    wall and padding regions are marked, and the validity test Syclop's free-volume estimate uses gives them
    no valid sample, so every A* lead (an edge costs ~ 1/free volume^4 of each end) stays in free cells."""
    ob, oc, ou = import_ompl()
    ou.RNG.setSeed(11)
    prob = ompl_planners._ControlProblem(as_robot(scenario), ob, oc, "cells")
    grid, maze = prob.grid, prob.scenario.maze
    assert grid.cell == maze.scale / ompl_planners.SYCLOP_CELL_SPLIT and grid.regions == grid.length ** 2
    rng = np.random.default_rng(0)
    xy = rng.uniform(grid.lo, grid.hi, size=(4000, 2))
    for (x, y), cell in zip(xy, maze.xy_to_cell(xy)):
        rid = grid.region_of(x, y)
        ix, iy = rid // grid.length, rid % grid.length  # C++'s GridDecomposition order: y fastest
        assert grid.lo[0] + ix * grid.cell <= x < grid.lo[0] + (ix + 1) * grid.cell
        assert grid.lo[1] + iy * grid.cell <= y < grid.lo[1] + (iy + 1) * grid.cell
        assert grid.blocked[rid] == maze.is_wall_cell(cell)
    assert 0 < sum(grid.blocked) < grid.regions
    assert prob.decomposition.getNumRegions() == grid.regions
    assert prob.decomposition.getRegionVolume(0) == pytest.approx(grid.cell ** 2)
    # Syclop's free-volume estimate: OMPL's uniform samples of the whole space, tested by the checker.
    sampler, state = prob.si.allocStateSampler(), prob.space.allocState()
    valid, total = np.zeros(grid.regions), np.zeros(grid.regions)
    for _ in range(3000):
        sampler.sampleUniform(state)
        rid = grid.region_of(state[0][0], state[0][1])
        total[rid] += 1
        valid[rid] += prob.si.isValid(state)
    blocked = np.array(grid.blocked)
    assert valid[blocked].sum() == 0 and total[blocked].sum() > 0
    assert np.array_equal(valid[~blocked], total[~blocked])
    # The start and goal regions are free, and a full target drawn in a free region lies in it and is valid.
    start, goal = grid.region_of(*prob.scenario.start_xy), grid.region_of(*prob.scenario.goal_xy)
    assert not grid.blocked[start] and not grid.blocked[goal]
    ix, iy = divmod(start, grid.length)
    coord = [grid.lo[0] + (ix + 0.3) * grid.cell, grid.lo[1] + (iy + 0.6) * grid.cell]
    prob.decomposition.sampleFullState(sampler, coord, state)
    assert grid.region_of(state[0][0], state[0][1]) == start and prob.si.isValid(state)
    prob.goal_region.sampleGoal(state)
    assert prob.si.isValid(state) and prob.goal_region.isSatisfied(state)


@needs_ompl
@pytest.mark.parametrize("planner", ["syclop-rrt", "syclop-est"])
def test_a_syclop_run_is_fixed_by_its_seed_and_its_tree_stays_in_free_cells(planner):
    runs = [OMPLPlanner(TINY, planner, seed=seed).plan(120, iterations=150) for seed in (2, 2, 9)]
    assert _digest(runs[0]) == _digest(runs[1]) != _digest(runs[2])
    for res in runs:
        _check_honest(res)
        assert res.stats["syclop_decomposition"] == "single" and res.stats["syclop_regions"] == 1
        assert not TINY.maze.disk_collides(res.tree_xy, 1.2).any()
        # SyclopRRT draws one target per extension (sampleFullState); SyclopEST none.
        assert (res.stats["syclop_targets"] > 0) == (planner == "syclop-rrt")
    assert runs[0].params["proposer_identity"]["decomposition"]["kind"] == "single"


# ----- issue 30: the peers table is replayed; its clear errors; Syclop on ompl 1.7.0 (the side environment) ---

ROOT = Path(__file__).resolve().parents[1]
#: The interpreter of `make ompl-legacy`'s side environment (ompl 1.7.0), which CI does not build.
SIDE_PYTHON = ROOT / ".venv-ompl17" / "bin" / "python"
needs_side = pytest.mark.skipif(not SIDE_PYTHON.exists(), reason="the ompl 1.7.0 side environment of the Syclop peers "
                                "is not built here (`make ompl-legacy`; CI does not build it)")
#: A committed peers success with a short trajectory (1091 steps): its replay is cheap.
PEERS_RUN = ("ompl-est", "RandHugeMedium", "seed42-dgb0.05")


def _side(script: str) -> dict:
    """Run ``script`` in the side environment; the JSON it prints last. It leaves by os._exit: ompl 1.7.0's
    bindings crash the interpreter's own exit."""
    code = f"import json, os, sys\n{script}\nsys.stdout.flush()\nos._exit(0)\n"
    proc = subprocess.run([str(SIDE_PYTHON), "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _edited_peers_folder(tmp_path) -> tuple[Path, PlanResult, float]:
    """An --out folder holding a copy of PEERS_RUN whose sidecar says 0.53 of the geodesic bound, re-sealed
    with its content checksum as anyone can: ``(folder, the genuine result, the edited length)``."""
    planner, scenario, label = PEERS_RUN
    src = ROOT / "results" / "peers" / "runs" / planner / scenario / label
    genuine = PlanResult.load(src, replay=True)
    out = tmp_path / "peers"
    dst = out / "runs" / planner / scenario
    dst.mkdir(parents=True)
    (dst / f"{label}.npz").write_bytes(src.parent.joinpath(f"{label}.npz").read_bytes())
    meta = json.loads(src.parent.joinpath(f"{label}.json").read_text())
    edited = 0.53 * (get_scenario(scenario).geodesic_lower_bound() - SUCCESS_RADIUS)
    meta["length"] = edited
    meta[SIDECAR_SHA256] = content_sha256(meta)
    (dst / f"{label}.json").write_text(json.dumps(meta))
    return out, genuine, edited


@needs_ompl
def test_w6_the_peers_table_shows_the_replayed_length_not_an_edited_sidecars(tmp_path, monkeypatch):
    # W6: a committed success's sidecar edited to 0.53 of the lower bound (and re-sealed) was published as the
    # "replayed length". Now the benchmark replays every saved run it reuses: the edited one does not replay to
    # what its sidecar says, so it is named and planned again (here: the genuine run, instead of 120 s of OMPL).
    out, genuine, edited = _edited_peers_folder(tmp_path)
    planner, scenario, label = PEERS_RUN
    monkeypatch.setattr(registry, "plan_job", lambda **kw: genuine.product(compact=True))
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        rc = peers.main(["--planners", planner, "--scenarios", scenario, "--seeds", "42", "--workers", "1",
                         "--out", str(out)])
    assert rc == 0
    (row,) = json.loads((out / "peers.json").read_text())["runs"]
    assert row["success"] and row["length"] == round(genuine.length, 3) != round(edited, 3)
    assert row["length_over_bound"] > 1.0  # no success is shorter than the bound
    assert "saved without its trajectory" in (out / "summary.md").read_text()  # the failures' rows say what they are


@needs_ompl
def test_w6_the_peers_reuse_rule_refuses_an_edited_sidecar(tmp_path):
    out, genuine, _ = _edited_peers_folder(tmp_path)
    planner, scenario, label = PEERS_RUN
    agent = peers._agent(planner, 42)
    key = f"runs/{planner}/{scenario}/{label}"
    job = plan_job_of(agent, get_scenario(scenario), agent.candidates()[0], Budget(120.0, None, "cpu"), key)
    with pytest.warns(UserWarning, match="replay to status .* planned again"):
        assert peers.reuse_timed("cpu")(out / key, job) is None
    # The genuine files are reused, their row's length that of the replayed states.
    (out / f"{key}.json").write_text((ROOT / "results" / "peers" / f"{key}.json").read_text())
    loaded = {}
    assert peers.reuse_timed("cpu", None, loaded)(out / key, job) is not None
    row = peers.row_of(planner, scenario, 42, loaded[key], Budget(120.0, None, "cpu"))
    assert row["length"] == round(float(np.sum(np.linalg.norm(np.diff(genuine.xy, axis=0), axis=1))), 3)


@pytest.mark.parametrize("args, message", [
    (["--workers", "4096"], "--workers 4096 is more than this machine's"),
    (["--out", "FILE"], "exists and is not a folder"),
    (["--syclop-python", "/nonexistent/python"], "make ompl-legacy"),
])
def test_peers_bad_workers_out_and_side_environment_are_clear_errors_before_any_work(tmp_path, args, message):
    # Too many workers or a file as --out ended in a runner traceback after every agent was built.
    (tmp_path / "FILE").write_text("not a folder")
    args = [str(tmp_path / "FILE") if a == "FILE" else a for a in args]
    out = [] if "--out" in args else ["--out", str(tmp_path / "peers")]
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "peers.py"), "--planners", "ompl-syclop-rrt",
                           "--scenarios", "Narrow", "--seeds", "42", "--budget", "1", *out, *args],
                          capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert message in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "peers" / "runs").exists()


@needs_side
def test_ompl_1_7_0_puts_points_of_different_maze_cells_into_different_regions():
    # With 2.0.1 every state is located in one region (test_ompl_2_0_1_drops_...); with 1.7.0 the maze
    # decomposition's project() reaches C++: each cell's centre is located in its own region, the one
    # _SyclopGrid.region_of names.
    got = _side("""
from ditree_gym.planners import ompl as m
from ditree_gym.robots import as_robot
ob, oc, ou = m.import_ompl()
prob = m._ControlProblem(as_robot("Narrow"), ob, oc, m.resolve_decomposition("auto"))
g, st = prob.grid, prob.space.allocState()
pairs = []
for iy in range(g.length):
    for ix in range(g.length):
        x, y = g.lo[0] + (ix + 0.5) * g.cell, g.lo[1] + (iy + 0.5) * g.cell
        st[0][0], st[0][1] = x, y
        pairs.append([g.region_of(x, y), prob.decomposition.locateRegion(st)])
print(json.dumps({"version": m.ompl_version(), "kind": g.kind, "reaches": m.syclop_projection_reaches_cpp(),
                  "pairs": pairs}))
""")
    assert got["version"] == "1.7.0" and got["kind"] == "cells" and got["reaches"]
    want, located = zip(*got["pairs"])
    assert list(located) == list(want) and len(set(located)) == len(located) == 81


@needs_side
@pytest.mark.parametrize("planner", ["syclop-rrt", "syclop-est"])
def test_a_short_syclop_run_on_ompl_1_7_0_uses_the_maze_cells_and_replays(planner):
    got = _side(f"""
from ditree_gym.planners.ompl import OMPLPlanner
res = OMPLPlanner("Narrow", {planner!r}, seed=42).plan(None, iterations=300)
print(json.dumps({{"status": res.status, "stats": res.stats, "identity": res.params["proposer_identity"],
                  "tree": len(res.tree_xy), "identical": res.replay_identical}}))
""")
    assert got["status"] in ("goal", "iterations")  # not "replay_mismatch": OMPL's states are the env's
    assert got["identical"] and got["stats"]["replay_max_diff"] == 0.0 and got["tree"] > 1
    assert got["stats"]["syclop_decomposition"] == "cells" and got["stats"]["syclop_regions"] == 81
    assert got["identity"]["ompl"] == "1.7.0" and got["identity"]["decomposition"]["kind"] == "cells"
    assert (got["stats"]["syclop_targets"] > 0) == (planner == "syclop-rrt")


@needs_side
def test_the_peers_benchmark_states_its_syclop_runs_as_the_side_environments():
    # A 2.0.1 "single" row and a 1.7.0 "cells" row are two runs: the identity the driver states comes from the
    # side environment, so a saved row of the other wheel is never reused for it.
    (ident,) = peers.side_identities(str(SIDE_PYTHON), [("ompl-syclop-est", "Narrow", 42)], Budget(120.0, None, "cpu"))
    assert ident["proposer_identity"]["ompl"] == "1.7.0"
    assert ident["proposer_identity"]["decomposition"]["kind"] == "cells"
    if HAVE_OMPL:
        here = OMPLPlanner("Narrow", "syclop-est", seed=42).identity()
        assert here["ompl"] == ompl_planners.ompl_version() and here != ident["proposer_identity"]
