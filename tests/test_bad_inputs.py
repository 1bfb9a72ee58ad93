"""Bad inputs are refused where they enter, with an error that names the argument or the file.

Each test here reproduces a defect of issue 12: a bad environment argument that blamed another one,
was silently coerced or failed only later; a map read through a dict's keys; a binary CSV; custom
scenarios that all shared the name "Custom"; damaged sampler, result and pool files. Sampler tests
damage a copy of the shipped artifact, never the artifact itself.
"""

import json
import shutil

import gymnasium as gym
import numpy as np
import pytest

from conftest import SMALL_MAP
from ditree_gym.envs.ant_maze import DiTreeAntMazeEnv
from ditree_gym.envs.dynamics import ant_layout
from ditree_gym.envs.maze import MazeError, MazeMap
from ditree_gym.envs.scenarios import make_scenario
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
    _edit_json(side, lambda m: {"success": True, "params": {"seed": 42}, "arrays": "a.npz"})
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
