"""The car on the command line and in the peers benchmark: ``plan --robot car`` (results, figure, the
car's top-view video, resume), ``video`` of a saved car result, the study refusing a folder of the
other robot and reading a car study with the car's bound, and ``benchmarks/peers.py --robot car``.

The car is planned with the uniform proposer (its learned sampler, ``assets/car_sampler``, may not
be installed); every run here is a few seconds."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from ditree_gym.cli import main
from ditree_gym.envs.scenarios import get_scenario
from ditree_gym.planners.results import PlanResult, ResultLoadError
from ditree_gym.robots.car import CarSpec
from ditree_gym.store import Stem

SPEC = CarSpec()
#: The committed (Ant) study.
COMMITTED_STUDY = Path(__file__).resolve().parent.parent / "results" / "study"
#: Narrow for the car: the uniform RRT (seed 42, DGB 0.05) reaches the goal after 6,880 edges (~6 s).
ITERATIONS = 8000
LABEL = "seed42-dgb0.05"
#: The car study's scenario and edges per candidate: RandHugeMedium's goal is 6.45 m from its start
#: for the car; at 1,200 edges 5 of the 15 factorial candidates (uniform controls) solve it (~14 s).
STUDY_SCENARIO, STUDY_ITERATIONS = "RandHugeMedium", 1200


def car_problem(name: str):
    """The car's robot in scenario ``name`` (its maze at 1 m cells)."""
    return SPEC.build(get_scenario(name))


def learned_car_sampler_installed() -> bool:
    from ditree_gym.planners.proposer import ProposerUnavailable
    from ditree_gym.agents import make_agent

    agent = make_agent("baseline", robot="car", progress=False)
    try:
        agent.run_config(get_scenario("Narrow"), agent.candidates()[0]).make_proposer()
    except ProposerUnavailable:
        return False
    return True


@pytest.fixture(scope="module")
def car_plan(tmp_path_factory):
    """``plan --robot car --agent rrt`` on Narrow: (out folder, the printed report)."""
    import contextlib
    import io

    out = tmp_path_factory.mktemp("car-plan")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        rc = main(["plan", "--robot", "car", "--agent", "rrt", "--scenario", "Narrow", "--iterations", str(ITERATIONS),
                   "--video-every", "64", "--out", str(out), "--no-progress"])
    assert rc == 0
    return out, json.loads(printed.getvalue())


# ----- the robot option ------------------------------------------------------------------------------

def test_robot_choices_are_the_registered_robots_and_a_bad_name_is_a_usage_error(capsys):
    from ditree_gym.cli.parser import ROBOT_CHOICES
    from ditree_gym.robots import DEFAULT_ROBOT, robot_names
    from ditree_gym.study.catalogue import STUDY_ROOTS, VERIFY_OUTS

    # the package's robots (a test may register more, e.g. tests/point_robot.py, which the CLI does not offer)
    assert set(ROBOT_CHOICES) == {"ant", "car"} <= set(robot_names()) and ROBOT_CHOICES[0] == DEFAULT_ROBOT
    assert set(STUDY_ROOTS) == set(VERIFY_OUTS) == set(ROBOT_CHOICES)
    assert STUDY_ROOTS["ant"] == "results/study" and STUDY_ROOTS["car"] != STUDY_ROOTS["ant"]  # the Ant's unchanged
    for argv in (["plan", "--robot", "boat", "--agent", "rrt"], ["study", "factorial", "--robot", "boat"]):
        assert main(argv) == 2
        assert "argument --robot: unknown robot 'boat'; known: ant, car" in capsys.readouterr().err


def test_flow_on_the_car_without_its_sampler_is_a_clear_error(tmp_path, capsys):
    rc = main(["plan", "--robot", "car", "--agent", "baseline", "--scenario", "Narrow", "--iterations", "1",
               "--no-video", "--out", str(tmp_path / "flow"), "--no-progress"])
    err = capsys.readouterr().err
    if learned_car_sampler_installed():  # the sampler shipped: one edge is planned, no error
        assert rc == 0 and (tmp_path / "flow" / "Narrow" / "seed42-dgb0.85-rs1.json").is_file()
    else:  # refused before anything is planned or written, naming the problem and the way out
        assert rc == 2 and "Traceback" not in err
        assert "agent 'baseline' with proposer 'flow' cannot plan the car" in err and "--proposer uniform" in err
        assert not (tmp_path / "flow").exists()


# ----- plan and video ----------------------------------------------------------------------------------

def test_plan_car_writes_a_replayable_car_result_with_its_figure_and_video(car_plan):
    out, report = car_plan
    assert report["robot"] == "car" and report["results"][0]["solved"] == "yes"
    stem = Stem(out / "Narrow" / LABEL)
    side = json.loads(stem.json.read_text())
    assert side["params"]["robot"]["name"] == "car" and side["params"]["proposer"] == "uniform"
    rob = car_problem("Narrow")
    assert side["params"]["problem"]["fingerprint"] == rob.scenario.fingerprint != get_scenario("Narrow").fingerprint
    # Loaded by its registered scenario's name (the car's problem of it), replayed from the start.
    res = PlanResult.load(stem.path)
    rep = rob.replay(res.actions)
    assert res.success and rep.status == "goal" and np.array_equal(rep.snapshots, res.snapshots)
    assert res.length >= rob.scenario.geodesic_lower_bound(rob.collision_radius) - rob.success_radius
    with pytest.raises(ResultLoadError, match="fingerprint differs"):  # another scenario is still refused
        PlanResult.load(stem.path, scenario=get_scenario("Shapes2"))
    for suffix in (".png", ".mp4"):
        assert stem.file(suffix).stat().st_size > 5000
    import imageio.v2 as imageio

    reader = imageio.get_reader(stem.file(".mp4"))
    try:
        # The car's real time: 50 frames per simulated second at stride 1 (its 0.02 s steps), the
        # states every 64th and the last; the whole maze only (no follow view): wider than tall, as Narrow.
        assert reader.get_meta_data()["fps"] == 50
        frames = [f for f in reader]
    finally:
        reader.close()
    assert len(frames) == len(range(0, len(res.snapshots), 64)) + ((len(res.snapshots) - 1) % 64 != 0)
    assert frames[0].shape[1] > frames[0].shape[0]


def test_a_rerun_of_a_car_plan_resumes_and_an_ant_plan_there_is_refused(car_plan, capsys):
    out, _ = car_plan
    sidecar = out / "Narrow" / f"{LABEL}.json"
    before = sidecar.stat().st_mtime_ns
    argv = ["plan", "--robot", "car", "--agent", "rrt", "--scenario", "Narrow", "--iterations", str(ITERATIONS),
            "--no-video", "--out", str(out), "--no-progress"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(argv) == 0  # its saved run is the same run: loaded, not planned again
    assert not [str(w.message) for w in caught if "planned again" in str(w.message)]
    assert sidecar.stat().st_mtime_ns == before
    capsys.readouterr()
    assert main(argv[:1] + argv[3:]) == 2  # the Ant's run of the same name is another run
    assert "of other runs under the names this run writes" in capsys.readouterr().err


def test_video_renders_a_saved_car_result_with_the_cars_top_view(car_plan, tmp_path, capsys):
    import imageio.v3 as iio

    from ditree_gym.cli.saved import load_saved, robot_of
    from ditree_gym.envs.car_maze import TopViewRenderer
    from ditree_gym.render import TITLE_HEIGHT, TRAIL_RGBA, frame_count, plan_frames

    out, _ = car_plan
    stem = out / "Narrow" / LABEL
    gif = tmp_path / "car.gif"
    assert main(["video", str(stem), "--out", str(gif), "--height", "96", "--every", "200", "--no-progress"]) == 0
    report = json.loads(capsys.readouterr().out)
    frames = iio.imread(gif, index=None)
    assert report["frames"] == len(frames) == frame_count(report["states"], 200) > 2
    assert frames.shape[1] == TITLE_HEIGHT + 96 and not np.array_equal(frames[1], frames[-1])
    # The frames are the car's top view of its own maze (1 m cells): its outline drawn in its colour
    # where the car is, the trail (the videos' blue) growing.
    result = load_saved(stem)
    robot = robot_of(result)
    assert robot.spec == SPEC and robot.scenario.maze.scale == 1.0
    shown = list(plan_frames(robot.scenario, result.snapshots, every=400, height=96, robot=robot))
    body = np.array(TopViewRenderer.BODY, np.uint8)
    trail = np.array([round(255 * c) for c in TRAIL_RGBA[:3]], np.uint8)
    assert all((f == body).all(axis=-1).any() for f in shown)
    counts = [int((f == trail).all(axis=-1).sum()) for f in shown]
    assert counts[-1] > counts[0]
    # --compare draws the car too (one panel here)
    assert main(["video", "--compare", str(out / "Narrow"), "--out", str(tmp_path / "cmp.gif"), "--height", "80",
                 "--every", "400", "--no-progress"]) == 0
    assert json.loads(capsys.readouterr().out)["frames"] == frame_count(report["states"], 400)


# ----- the study ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def car_study(tmp_path_factory):
    """A car factorial study folder on one scenario, planned with uniform controls (the preset's
    learned sampler is not needed to test the folder's robot): the study's own planning functions."""
    from ditree_gym import runner
    from ditree_gym.agents import make_agent
    from ditree_gym.agents.registry import reuse_plan
    from ditree_gym.budget import Budget
    from ditree_gym.study.planning import open_study_folder, study_jobs

    root = tmp_path_factory.mktemp("car-study")
    agent = make_agent("factorial", proposer="uniform", robot="car", progress=False)
    budget = Budget(None, STUDY_ITERATIONS, "cpu")
    folder = open_study_folder(root, "factorial", agent, budget)
    res = runner.run_all(study_jobs(agent, budget, [get_scenario(STUDY_SCENARIO)]), folder, reuse=reuse_plan,
                         progress=False)
    assert res["made"] == 15
    return root


def test_a_car_study_folder_records_its_robot_and_is_refused_as_the_ants(car_study, tmp_path, capsys):
    manifest = json.loads((car_study / "factorial" / "study.json").read_text())
    assert manifest["robot"] == SPEC.identity()
    committed = json.loads((COMMITTED_STUDY / "factorial" / "study.json").read_text())
    assert "robot" not in committed  # the Ant's manifest records none
    base = ["--scenarios", STUDY_SCENARIO, "--no-progress"]
    for argv in (["study", "factorial", "--from", str(car_study), "--out", str(tmp_path / "t"), *base],  # tables
                 ["study", "verify", "--from", str(car_study), "--out", str(tmp_path / "v"), *base],  # verify
                 ["study", "factorial", "--out", str(car_study), "--iterations", "5", *base]):  # planning into it
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert "is a study planned for the car, read here as the ant's" in err and "--robot car" in err, err
    assert not (tmp_path / "t").exists() and not (tmp_path / "v" / "verify.json").exists()
    # ... and the committed Ant study is refused as the car's
    assert main(["study", "verify", "--from", str(COMMITTED_STUDY), "--robot", "car", "--out", str(tmp_path / "v2")]) == 2
    assert "planned for the ant, read here as the car's" in capsys.readouterr().err


def test_a_car_study_is_tabulated_with_the_cars_bound_and_fusion(car_study, tmp_path, capsys):
    out = tmp_path / "tables"
    assert main(["study", "factorial", "--from", str(car_study), "--robot", "car", "--scenarios", STUDY_SCENARIO,
                 "--out", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    row = json.loads((out / "tables" / "table1_factorial.json").read_text())["rows"][0]
    rob = car_problem(STUDY_SCENARIO)
    bound = rob.scenario.geodesic_lower_bound(rob.collision_radius)
    assert row["env_name"] == STUDY_SCENARIO and row["complete"] and row["successes"] == 5
    assert row["geodesic_bound"] == round(bound, 2)  # metres in the car's maze, not the Ant's units
    assert row["pool_formed"] and bound <= row["hgraph"] <= row["best_ind"]
    fused = json.loads((out / "fused" / "factorial" / STUDY_SCENARIO / "hgraph.json").read_text())
    assert fused["robot"] == SPEC.identity() and fused["delta"] == pytest.approx(0.03)  # the car's scale


def test_a_car_study_with_its_presets_learned_sampler_plans_or_is_refused_clearly(tmp_path, capsys):
    rc = main(["study", "factorial", "--robot", "car", "--out", str(tmp_path / "s"), "--scenarios", "Narrow",
               "--iterations", "1", "--no-progress"])
    err = capsys.readouterr().err
    if learned_car_sampler_installed():
        manifest = json.loads((tmp_path / "s" / "factorial" / "study.json").read_text())
        assert rc == 0 and manifest["robot"] == SPEC.identity() and manifest["proposer"] == "flow"
    else:
        assert rc == 2 and "Traceback" not in err and "study 'factorial' plans the car" in err
        assert not (tmp_path / "s" / "factorial").exists()


# ----- the peers benchmark ------------------------------------------------------------------------------

def test_the_peers_benchmark_plans_the_car(tmp_path, capsys):
    from ditree_gym.bench import peers

    out = tmp_path / "peers-car"
    argv = ["--robot", "car", "--planners", "rrt", "--scenarios", "Narrow", "--seeds", "5", "--budget", "1",
            "--clock", "cpu", "--workers", "1", "--out", str(out)]
    assert peers.main(argv) == 0
    capsys.readouterr()
    side = json.loads((out / "runs" / "rrt" / "Narrow" / "seed5-dgb0.05.json").read_text())
    assert side["params"]["robot"] == SPEC.identity() and side["arrays"]["compact"] is True
    data = json.loads((out / "peers.json").read_text())
    (row,) = data["runs"]
    assert data["config"]["robot"] == "car" and row["robot"] == "car" and row["planner"] == "rrt"
    rob = car_problem("Narrow")
    bound = rob.scenario.geodesic_lower_bound(rob.collision_radius) - rob.success_radius
    ant = get_scenario("Narrow").geodesic_lower_bound() - 1.8
    assert row["geodesic_to_goal_region"] == round(bound, 3) < ant / 3  # metres at 1 m cells, not the Ant's units
    assert row["env_steps"] > 0 and row["env_steps_per_s"] == pytest.approx(row["env_steps"] / row["search_s"], rel=1e-2)
    assert (out / "peers.csv").read_text().splitlines()[0].endswith(",robot")
    assert (out / "summary.md").read_text().startswith("Robot: the car")
    assert peers.main(argv) == 0  # resumed: the car's run is reused
    assert "1 runs already in" in capsys.readouterr().err
    assert peers.OUT_FOLDERS == {"ant": "runs/benchmarks/peers", "car": "runs/benchmarks/peers-car"}
