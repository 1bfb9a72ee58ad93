"""Bad inputs are refused where they enter, with an error that names the argument or the file.

Each test here reproduces a defect of issue 12: a bad environment argument that blamed another one,
was silently coerced or failed only later; a map read through a dict's keys; a binary CSV; custom
scenarios that all shared the name "Custom"; damaged sampler, result and pool files. Sampler tests
damage a copy of the shipped artifact, never the artifact itself.
"""

import json
import shutil
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from conftest import SMALL_MAP
from ditree_gym import digests
from ditree_gym._io import content_sha256
from ditree_gym.cli import main
from ditree_gym.envs.ant_maze import DiTreeAntMazeEnv
from ditree_gym.envs.dynamics import ant_layout
from ditree_gym.envs.maze import MazeError, MazeMap
from ditree_gym.envs.scenarios import get_scenario, make_scenario
from ditree_gym.hybrid import HybridResult, PoolError, PoolTrajectory, load_trajectories, save_pool
from ditree_gym.params import COLLISION_RADIUS, FLIP_UP_Z, MAZE_SCALE, SUCCESS_RADIUS
from ditree_gym.sampler import FlowProposer, FlowSampler, SamplerLoadError
from ditree_gym.sampler.sampler import ASSET_DIR


def _both_ways(kwargs):
    """Build the environment through gym.make and directly: both must refuse the same arguments."""
    yield lambda: gym.make("DiTreeAntMaze-Shapes2", **kwargs)
    yield lambda: DiTreeAntMazeEnv("Shapes2", **kwargs)


# ----- environment arguments ---------------------------------------------------------------------

@pytest.mark.parametrize("value", [float("nan"), float("inf"), 3.0, MAZE_SCALE / 2, 0.0, -1.0])
def test_collision_radius_out_of_range_is_blamed_on_itself(value):
    # Before: nan and 3.0 failed as "position_noise must lie in [0, nan]" / "[0, -1]".
    for make in _both_ways({"collision_radius": value}):
        with pytest.raises(ValueError, match=r"^collision_radius must"):
            make()


@pytest.mark.parametrize("label, value", [("collision_radius", "1.2"), ("collision_radius", None),
                                          ("collision_radius", True), ("success_radius", "1.8"),
                                          ("flip_up_z", "0"), ("position_noise", "0.1"), ("position_noise", [0.1])])
def test_a_number_argument_given_another_type_is_a_type_error_naming_it(label, value):
    # Before: "unsupported operand type(s) for -: 'float' and 'str'" (from gymnasium's re-raise).
    for make in _both_ways({label: value}):
        with pytest.raises(TypeError, match=rf"^{label} must be a number"):
            make()


@pytest.mark.parametrize("value", [1000.0, MAZE_SCALE / 2, float("nan"), 0.0, -0.5])
def test_success_radius_must_stay_inside_the_goal_cell(value):
    # Before: success_radius=1000 built, and the first step ended in success.
    for make in _both_ways({"success_radius": value}):
        with pytest.raises(ValueError, match=r"^success_radius must"):
            make()


def test_flip_up_z_of_one_is_refused():
    # Before: accepted, and every tilted state counted as a flip.
    for make in _both_ways({"flip_up_z": 1.0}):
        with pytest.raises(ValueError, match=r"^flip_up_z"):
            make()


@pytest.mark.parametrize("value", ["no", "False", 0, 1, None, 1.0])
def test_terminate_on_collision_must_be_a_real_bool(value):
    # Before: "no" was taken as True (bool("no")).
    for make in _both_ways({"terminate_on_collision": value}):
        with pytest.raises(TypeError, match=r"^terminate_on_collision must be True or False"):
            make()


@pytest.mark.parametrize("label, value, error", [("width", 0, ValueError), ("height", -5, ValueError),
                                                 ("width", 480.0, TypeError), ("height", "480", TypeError),
                                                 ("width", True, TypeError)])
def test_render_size_is_checked_at_construction(label, value, error):
    # Before: width=0 built fine and failed only at render().
    for make in _both_ways({label: value, "render_mode": "rgb_array"}):
        with pytest.raises(error, match=rf"^{label} must be a positive integer"):
            make()


def test_good_arguments_still_build_and_are_stored_as_given():
    env = DiTreeAntMazeEnv("Shapes2", success_radius=1, collision_radius=np.float32(1.0), flip_up_z=-1,
                           position_noise=np.float64(0.5), terminate_on_collision=np.bool_(False), width=np.int64(64),
                           height=48)
    assert env.validity.success_radius == 1.0 and env.validity.collision_radius == 1.0 and env.validity.flip_up_z == -1.0
    assert env.position_noise == 0.5 and env.terminate_on_collision is False
    assert (env.ant_env.width, env.ant_env.height) == (64, 48)
    # The defaults sit inside the bounds documented in params.py.
    assert 0 < COLLISION_RADIUS < MAZE_SCALE / 2 and 0 < SUCCESS_RADIUS < MAZE_SCALE / 2 and -1 <= FLIP_UP_Z < 1
    env.close()


def test_a_thin_disk_is_accepted_by_the_env_but_refused_by_the_planners():
    # Below the ant's reach, wall-free propagation is no longer exact (params.COLLISION_RADIUS).
    from ditree_gym.agents import resolve_problem

    env = gym.make("DiTreeAntMaze-Shapes2", collision_radius=0.5)
    assert env.unwrapped.validity.collision_radius == 0.5
    with pytest.raises(ValueError, match="collision radius"):
        resolve_problem(env)
    env.close()


# ----- maps --------------------------------------------------------------------------------------

@pytest.mark.parametrize("source", [
    {"111": "top", (1, 0, 1): "middle", (1, 1, 1): "bottom"},  # before: parsed, from the keys, as a 3 x 3 map
    {"walls": SMALL_MAP},  # before: "cell (0, 0) is 'w'"
])
def test_a_dict_is_not_a_maze_map(source):
    with pytest.raises(MazeError, match=r"got a dict \(a mapping's keys are not the rows"):
        MazeMap.parse(source)
    with pytest.raises(MazeError, match="dict"):
        make_scenario(source, (1, 1), (1, 2))


def test_a_dict_row_is_not_a_row():
    rows = [[1, 1, 1], {0: 1, 1: 0, 2: 1}, [1, 1, 1]]
    with pytest.raises(MazeError, match="row 1 is a dict"):
        MazeMap.parse(rows)


def test_a_binary_csv_names_the_file(tmp_path):
    path = tmp_path / "maze.csv"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe")
    # Before: UnicodeDecodeError without the file's name.
    with pytest.raises(MazeError, match=r"maze\.csv.*not a text CSV file"):
        MazeMap.parse(path)
    with pytest.raises(MazeError, match=r"maze\.csv"):
        gym.make("DiTreeAntMaze-Custom", maze_map=str(path), start_cell=(1, 1), goal_cell=(1, 2))


# ----- custom scenarios --------------------------------------------------------------------------

def test_custom_scenarios_are_named_by_their_content():
    a = make_scenario(SMALL_MAP, (1, 1), (3, 1))
    b = make_scenario(SMALL_MAP, (1, 1), (1, 3))
    # Before: both were "Custom", so their results shared output folders.
    assert a.name == f"Custom-{a.fingerprint[:10]}" and b.name == f"Custom-{b.fingerprint[:10]}" and a.name != b.name
    assert make_scenario(np.array(SMALL_MAP), (1, 1), (3, 1)).name == a.name  # same problem, same name
    assert a.paper_name == a.name
    assert make_scenario(SMALL_MAP, (1, 1), (3, 1), name="L").name == "L"
    env = gym.make("DiTreeAntMaze-Custom", maze_map=SMALL_MAP, start_cell=(1, 1), goal_cell=(3, 1))
    assert env.unwrapped.scenario.name == a.name
    env.close()


@pytest.mark.parametrize("name, error", [("a/b", ValueError), ("..", ValueError), ("", ValueError), ("  ", ValueError),
                                         (3, TypeError)])
def test_a_custom_name_must_be_a_folder_name(name, error):
    with pytest.raises(error, match="scenario name must be"):
        make_scenario(SMALL_MAP, (1, 1), (3, 1), name=name)


# ----- sampler artifact --------------------------------------------------------------------------

@pytest.fixture
def artifact(tmp_path):
    """A copy of the shipped sampler artifact, to damage."""
    folder = tmp_path / "sampler"
    shutil.copytree(ASSET_DIR, folder)
    return folder


@pytest.mark.parametrize("damage", ["truncated", "binary", "list"])
def test_a_damaged_flow_json_names_the_file(artifact, damage):
    path = artifact / "flow.json"
    text = path.read_text()
    path.write_bytes({"truncated": text[:text.index(":") + 2].encode() + b"\n", "binary": b"\xff\xfe{",
                      "list": b"[1, 2]"}[damage])
    # Before: json.JSONDecodeError "Expecting value: line 2 column 1 (char ...)" without the file.
    with pytest.raises(SamplerLoadError, match=r"flow\.json"):
        FlowSampler.load(artifact)


@pytest.mark.parametrize("damage", [b"", b"garbage, not a zip", "truncated"])
def test_a_damaged_steering_npz_only_stops_the_warm_start(artifact, damage):
    path = artifact / "steering.npz"
    path.write_bytes(path.read_bytes()[:200] if damage == "truncated" else damage)
    # Before: FlowSampler.load raised BadZipFile / EOFError, so even RS = 1 agents could not start.
    sampler = FlowSampler.load(artifact)
    assert FlowProposer(rs=1.0, sampler=sampler).rs == 1.0
    with pytest.raises(SamplerLoadError, match=r"steering\.npz"):
        FlowProposer(rs=0.5, sampler=sampler)
    with pytest.raises(SamplerLoadError, match=r"steering\.npz"):
        _ = sampler.steering
    # Repaired, it is read on the next use.
    shutil.copy(ASSET_DIR / "steering.npz", path)
    assert FlowProposer(rs=0.5, sampler=sampler).sampler.steering is not None


# ----- hybrid result files -----------------------------------------------------------------------

def _small_trajectory(t=3):
    snapshots = np.zeros((t + 1, ant_layout().size))
    snapshots[:, 0] = np.linspace(0.0, 1.0, t + 1)  # time, then torso x
    return np.zeros((t, 8)), snapshots


def _saved_result(tmp_path):
    actions, snapshots = _small_trajectory()
    result = HybridResult(actions=actions, snapshots=snapshots, length=float("nan"), status="no_pool", fallback=True,
                          fallback_reason="test", source="", delta=float("nan"))
    return result.save(tmp_path / "fused")


def test_a_hybrid_result_round_trips_with_undefined_numbers(tmp_path):
    side = _saved_result(tmp_path)
    back = HybridResult.load(side)
    assert np.isnan(back.length) and np.isnan(back.delta) and back.status == "no_pool" and back.actions.shape == (3, 8)


def test_loading_a_missing_hybrid_result_names_the_file(tmp_path):
    # Before: a bare FileNotFoundError.
    with pytest.raises(ValueError, match=r"nowhere"):
        HybridResult.load(tmp_path / "nowhere")


@pytest.mark.parametrize("damage", [b"", b"PK\x03\x04 cut short", "truncated"])
def test_a_damaged_hybrid_npz_names_the_file(tmp_path, damage):
    _saved_result(tmp_path)
    npz = tmp_path / "fused.npz"
    npz.write_bytes(npz.read_bytes()[:100] if damage == "truncated" else damage)
    # Before: EOFError / BadZipFile without the file's name.
    with pytest.raises(ValueError, match=r"fused\.npz"):
        HybridResult.load(tmp_path / "fused")


def _edit_json(path, edit):
    """Rewrite a sidecar: ``edit`` changes the dict in place (returns None) or returns what to write instead."""
    meta = json.loads(path.read_text())
    out = edit(meta)
    path.write_text(out if isinstance(out, str) else json.dumps(meta if out is None else out))


def _drop(key):
    def edit(meta):
        del meta[key]

    return edit


@pytest.mark.parametrize("edit", [
    pytest.param(_drop("status"), id="missing key"),
    pytest.param(_drop("arrays"), id="missing arrays"),
    pytest.param(lambda m: m.update(status=None), id="status null"),
    pytest.param(lambda m: m.update(route=None), id="route null"),
    pytest.param(lambda m: m.update(params=None, fallback="yes"), id="fallback a string"),
    pytest.param(lambda m: [m], id="a list"),
    pytest.param(lambda m: json.dumps(m)[:40], id="truncated"),
    pytest.param(lambda m: m.update(arrays="../elsewhere.npz"), id="arrays elsewhere"),
])
def test_a_damaged_hybrid_sidecar_names_the_file(tmp_path, edit):
    side = _saved_result(tmp_path)
    _edit_json(side, edit)
    # Before: TypeError (missing argument), AttributeError ('list' has no 'get') or JSONDecodeError.
    with pytest.raises(ValueError, match=r"fused\.json"):
        HybridResult.load(side)


# ----- candidates and pools ----------------------------------------------------------------------

def _saved_candidate(folder, name="a", **kwargs):
    actions, snapshots = _small_trajectory()
    return PoolTrajectory(actions, snapshots, label=name, **kwargs).save(folder / name)


@pytest.mark.parametrize("damage", [b"", b"not a zip", "truncated"])
def test_a_damaged_candidate_npz_names_the_file(tmp_path, damage):
    _saved_candidate(tmp_path)
    npz = tmp_path / "a.npz"
    npz.write_bytes(npz.read_bytes()[:100] if damage == "truncated" else damage)
    with pytest.raises(PoolError, match=r"a\.npz"):
        PoolTrajectory.load(tmp_path / "a")


@pytest.mark.parametrize("edit", [
    pytest.param(lambda m: m.update(params=None), id="params null"),
    pytest.param(lambda m: m.update(meta=[1]), id="meta a list"),
    pytest.param(_drop("success"), id="missing success"),
    pytest.param(lambda m: m.update(success="no"), id="success a string"),
    pytest.param(lambda m: m.update(label=None), id="label null"),
    pytest.param(lambda m: [m], id="a list"),
    pytest.param(lambda m: json.dumps(m)[:30], id="truncated"),
])
def test_a_damaged_candidate_sidecar_names_the_file(tmp_path, edit):
    side = _saved_candidate(tmp_path)
    _edit_json(side, edit)
    # Before: "params": null loaded as meta {"params": None}, "success": "no" as True, a list as AttributeError.
    with pytest.raises(PoolError, match=r"a\.json"):
        PoolTrajectory.load(tmp_path / "a")


def test_a_planner_sidecar_with_params_still_loads(tmp_path):
    side = _saved_candidate(tmp_path)
    planner = {"success": True, "params": {"seed": 42}, "arrays": "a.npz"}
    _edit_json(side, lambda m: dict(planner, sidecar_sha256=content_sha256(planner)))  # sealed, as every saved one is
    cand = PoolTrajectory.load(tmp_path / "a")
    assert cand.meta == {"params": {"seed": 42}} and cand.label == "a" and cand.success is True


def test_load_trajectories_ignores_the_temporaries_of_a_killed_write(tmp_path):
    _saved_candidate(tmp_path, "a")
    _saved_candidate(tmp_path, "b")
    # What atomic_path leaves behind when the writer is killed: .{stem}.XXXX{suffix}, possibly half-written.
    (tmp_path / ".c.k3j9x2.npz").write_bytes(b"PK\x03\x04")
    (tmp_path / ".b.q8w1z0.npz").write_bytes(b"")
    (tmp_path / ".b.q8w1z0.json").write_text("{")
    # Before: BadZipFile / EOFError from the hidden files.
    assert [c.label for c in load_trajectories(tmp_path)] == ["a", "b"]


def test_load_trajectories_names_a_damaged_index(tmp_path):
    actions, snapshots = _small_trajectory()
    save_pool(tmp_path / "pool", [PoolTrajectory(actions, snapshots, label="a")])
    index = tmp_path / "pool" / "pool.json"
    index.write_text(index.read_text()[:20])
    with pytest.raises(PoolError, match=r"pool\.json"):
        load_trajectories(tmp_path / "pool")
    index.write_text(json.dumps({"candidates": ["../a"]}))
    with pytest.raises(PoolError, match=r"pool\.json.*file names"):
        load_trajectories(tmp_path / "pool")
    (tmp_path / "study").mkdir()
    (tmp_path / "study" / "summary.json").write_text(json.dumps({"results": [{"label": None}]}))
    with pytest.raises(PoolError, match=r"summary\.json"):
        load_trajectories(tmp_path / "study")


# ===== issue 30 (helper C): command-line and API bad inputs =======================================
# Each test fails on commit 81c6f11 for the reason its docstring's "before" names.

RESULTS = Path(__file__).resolve().parent.parent / "results" / "study"


def _study(tmp_path, fused: bool = True) -> Path:
    """A study folder holding the committed Shapes2 factorial pool (with its fused results, or without)."""
    root = tmp_path / "study"
    (root / "factorial").mkdir(parents=True)
    shutil.copy(RESULTS / "factorial" / "study.json", root / "factorial" / "study.json")
    shutil.copytree(RESULTS / "factorial" / "Shapes2", root / "factorial" / "Shapes2",
                    ignore=None if fused else shutil.ignore_patterns("hgraph*"))
    return root


def _snapshot(folder: Path) -> dict:
    return {p.relative_to(folder): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


@pytest.mark.parametrize("fused", [True, False])
def test_w8_study_from_with_out_writes_tables_and_fusions_only_under_out(tmp_path, capsys, monkeypatch, fused):
    """Before: --out was ignored; DIR/tables was rewritten (a one-row Table I) and a re-fused pool saved in DIR."""
    import ditree_gym.hybrid

    root, out = _study(tmp_path, fused), tmp_path / "out"
    before = _snapshot(root)
    # Fusing a pool takes 15-25 CPU-seconds: the committed fused result stands in for it.
    monkeypatch.setattr(ditree_gym.hybrid, "hybridize", lambda cands, scenario, *a, **k: HybridResult.load(
        RESULTS / "factorial" / "Shapes2" / "hgraph", scenario=scenario))
    code = main(["study", "factorial", "--from", str(root), "--out", str(out), "--scenarios", "Shapes2",
                 "--no-progress"])
    assert code == 0
    assert _snapshot(root) == before  # DIR is only read
    rows = (out / "tables" / "table1_factorial.csv").read_text().splitlines()
    assert len(rows) == 2 and rows[1].startswith("Shapes2,")
    refused = out / "fused" / "factorial" / "Shapes2" / "hgraph.json"
    err = capsys.readouterr().err
    assert f"tables written to {out / 'tables'}" in err
    if fused:  # the committed fused results are reused from DIR, nothing fused again
        assert not refused.exists() and "none written" in err
    else:
        assert refused.is_file() and f"saved under {out / 'fused'}" in err


def test_w8_study_from_a_subset_without_out_is_refused(tmp_path, capsys):
    """Before: exit 0, DIR/tables/table1_factorial.csv replaced by the subset's one row."""
    root = _study(tmp_path)
    before = _snapshot(root)
    assert main(["study", "factorial", "--from", str(root), "--scenarios", "Shapes2", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "--scenarios Shapes2" in err and "pass --out" in err and str(root / "tables") in err
    assert _snapshot(root) == before


def test_planning_a_subset_into_the_committed_study_is_refused_before_planning(capsys, monkeypatch):
    """Before: `study factorial --scenarios Shapes2` planned into results/study, then replaced its 15-row tables
    by one."""
    from ditree_gym import study

    monkeypatch.setattr(study, "plan_study", lambda *a, **k: pytest.fail("planned"))
    tables = RESULTS / "tables" / "table1_factorial.csv"
    stamp = tables.stat().st_mtime_ns
    assert main(["study", "factorial", "--scenarios", "Shapes2", "--iterations", "2", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "plans into the committed study" in err and "pass --out" in err
    assert tables.stat().st_mtime_ns == stamp


def test_w8_study_from_into_the_committed_study_folder_is_refused(tmp_path, capsys):
    """Before: --out was ignored (DIR/tables written); as honoured, it would replace the committed tables."""
    root = _study(tmp_path)
    tables = RESULTS / "tables" / "table1_factorial.csv"
    stamp = tables.stat().st_mtime_ns
    assert main(["study", "factorial", "--from", str(root), "--out", str(RESULTS), "--scenarios", "Shapes2"]) == 2
    assert "is a study folder of its own" in capsys.readouterr().err
    assert tables.stat().st_mtime_ns == stamp and not (root / "tables").exists()


def test_video_takes_no_progress_as_documented(tmp_path, monkeypatch):
    """Before: "unrecognized arguments: --no-progress", though the README documents it for `video`."""
    import ditree_gym.render

    seen = {}

    def write_video(path, frames, *args, progress=None, **kwargs):
        seen["progress"] = progress  # the frames are not rendered: only what reaches the writer matters

    monkeypatch.setattr(ditree_gym.render, "write_video", write_video)
    stem = RESULTS / "factorial" / "Shapes2" / "seed42-dgb0.85-rs1"  # only read: the video goes to --out
    assert main(["video", str(stem), "--out", str(tmp_path / "v.mp4"), "--no-progress"]) == 0
    assert seen == {"progress": False}


def test_video_of_a_custom_scenario_says_it_cannot_be_drawn(tmp_path, capsys):
    """Before: "unknown scenario 'Custom-...' Known: ...", as if the name were a typo."""
    from ditree_gym.agents import make_agent

    custom = make_scenario(SMALL_MAP, (1, 1), (3, 1))
    make_agent("baseline", proposer="uniform", progress=False).plan(custom, iterations=8, out=tmp_path / "runs")
    stem = tmp_path / "runs" / custom.name / "seed42-dgb0.85-rs1"
    assert main(["video", str(stem), "--out", str(tmp_path / "v.mp4")]) == 2
    err = capsys.readouterr().err
    assert "not one of the benchmark scenarios" in err and "does not store its map" in err and "write_plan_video" in err
    assert not (tmp_path / "v.mp4").exists()


def _no_drive(monkeypatch):
    import ditree_gym.envs.dynamics

    def drive(*args, **kwargs):
        raise AssertionError("rollout drove before its arguments were checked")

    monkeypatch.setattr(ditree_gym.envs.dynamics, "smooth_random_actions", drive)


def test_rollout_negative_seed_names_the_flag(tmp_path, capsys, monkeypatch):
    """Before: "expected non-negative integer" (numpy's words, no flag named)."""
    _no_drive(monkeypatch)
    assert main(["rollout", "--policy", "random", "--steps", "5", "--seed", "-1", "--out", str(tmp_path)]) == 2
    assert "--seed must be a non-negative integer, got -1" in capsys.readouterr().err


@pytest.mark.parametrize("where", ["a file", "a file's child", "a folder at a video"])
def test_rollout_out_that_cannot_be_written_is_refused_before_the_drive(tmp_path, capsys, monkeypatch, where):
    """Before: the drive and the replay ran, then a raw FileExistsError / NotADirectoryError traceback."""
    _no_drive(monkeypatch)
    (tmp_path / "file").write_text("x")
    out = {"a file": tmp_path / "file", "a file's child": tmp_path / "file" / "sub",
           "a folder at a video": tmp_path / "ro"}
    (tmp_path / "ro" / "rollout_top.mp4").mkdir(parents=True)
    assert main(["rollout", "--policy", "random", "--steps", "5", "--out", str(out[where]), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and str(out[where]) in err


def test_plan_refuses_a_folder_where_a_figure_or_video_goes_before_planning(tmp_path, capsys):
    """Before: the run was planned and saved, then a raw IsADirectoryError traceback at its figure."""
    (tmp_path / "Shapes2" / "seed42-dgb0.85-rs1.png").mkdir(parents=True)
    code = main(["plan", "--scenario", "Shapes2", "--agent", "baseline", "--iterations", "8", "--proposer", "uniform",
                 "--out", str(tmp_path), "--no-progress"])
    assert code == 2
    assert "seed42-dgb0.85-rs1.png" in capsys.readouterr().err
    assert not list(tmp_path.rglob("*.npz"))  # nothing planned


@pytest.fixture
def no_digest_made(monkeypatch):
    def made(*args, **kwargs):
        raise AssertionError("a digest was made before the request was checked")

    monkeypatch.setattr(digests, "make_plan", made)
    monkeypatch.setattr(digests, "make_fusion", made)


@pytest.mark.parametrize("argv, message", [
    (["--plans", "Shapes2", "--fusions", "--table", "{tmp}/missing.json"], "no such digest table"),
    (["--plans", "Shapes2", "--fusions", "--table", "{tmp}/damaged.json"], "damaged digest table"),
    (["--plans", "Nowhere", "--fusions"], "--plans: unknown scenario"),
    (["--plans", "--fusions", "Nowhere"], "--fusions: unknown scenario"),
    (["--plans", "--car-plans", "--fusions"], "nothing to check"),
    (["--plans", "--car-plans", "Nowhere", "--fusions"], "--car-plans: unknown scenario"),
    (["--plans", "--car-plans", "Narrow", "Narrow", "--fusions"], "--car-plans names Narrow more than once"),
    (["--plans", "--fusions", "Shapes"], "holds no digest of fusion:Shapes"),
    (["--write", "--plans", "Shapes2", "--fusions"], "would replace"),
])
def test_digests_bad_requests_are_refused_before_anything_is_made(tmp_path, capsys, no_digest_made, argv, message):
    """Before: raw tracebacks (a missing table's after every plan was made); nothing at all checked 0 and passed."""
    damaged = json.loads(digests.TABLE.read_text())
    damaged["entries"][0].pop("sha256")
    (tmp_path / "damaged.json").write_text(json.dumps(damaged))
    assert digests.main([a.format(tmp=tmp_path) for a in argv]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("kwargs, match", [
    ({"size": 0}, "size must be a positive integer"), ({"size": -3}, "size must be a positive integer"),
    ({"size": 2.5}, "size must be a positive integer"), ({"resolution": 0.0}, "resolution must be a positive"),
    ({"resolution": float("nan")}, "resolution must be a positive"), ({"resolution": -0.5}, "resolution must be"),
    ({"xy": [float("nan"), 0.0]}, "xy must be finite"), ({"xy": [[0.0, float("inf")]]}, "xy must be finite"),
    ({"xy": [0.0, 1.0, 2.0, 3.0]}, r"xy must have shape \(2,\) or \(N, 2\)"),
    ({"yaw": float("nan")}, "yaw must be finite"),
])
def test_local_map_bad_arguments_are_refused(kwargs, match):
    """Before: an empty, all-wall or one-cell-repeated map, returned silently."""
    maze = get_scenario("Shapes2").maze
    xy = kwargs.pop("xy", [0.0, 0.0])
    with pytest.raises(ValueError, match=rf"^local_map {match}"):
        maze.local_map(xy, **kwargs)
    assert maze.local_map([0.0, 0.0], 0.3).shape == (20, 20)  # good arguments still work


def test_evaluating_an_agent_in_another_scenario_is_refused():
    """Before: a Shapes2 plan played in Narrow, silently (mean reward 0, as if the planner had failed there)."""
    from ditree_gym.agents import make_agent

    agent = make_agent("baseline", proposer="uniform", progress=False)
    agent.plan("Shapes2", iterations=8)
    noisy = Monitor(gym.make("DiTreeAntMaze-Shapes2", position_noise=0.8, max_episode_steps=5))
    evaluate_policy(agent, noisy, n_eval_episodes=1)  # its own goal, moved by noise: played
    with pytest.raises(ValueError, match=r"planned for the goal of Shapes2.*desired_goal.*another scenario"):
        evaluate_policy(agent, Monitor(gym.make("DiTreeAntMaze-Narrow", max_episode_steps=5)), n_eval_episodes=1)
