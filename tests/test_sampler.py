"""The flow-matching sampler: features, RS editing, the warm start, loading, data and training."""

import json

import numpy as np
import pytest
import torch

from ditree_gym.envs.dynamics import AntDynamics, smooth_random_actions
from ditree_gym.envs.maze import MazeMap
from ditree_gym.envs.validity import StateValidity
from ditree_gym.sampler import FlowProposer, FlowSampler, LinearSteering, SamplerLoadError
from ditree_gym.sampler.features import condition_features, condition_size, local_maps
from ditree_gym.sampler.model import FlowNet, Normalizer
from ditree_gym.sampler.params import CHUNK, HISTORY
from ditree_gym.sampler.sampler import ASSET_DIR, export
from ditree_gym.sampler.steering import PROXY_STATE


def _tiny_sampler(steering=None) -> FlowSampler:
    torch.manual_seed(0)
    net = FlowNet(condition_size(HISTORY), width=32, blocks=1, embed=32, map_features=16, time_features=8)
    return FlowSampler(net, Normalizer(condition_size(HISTORY), 8), {"history": HISTORY}, steering)


def _tiny_steering(rng=None) -> LinearSteering:
    rng = rng or np.random.default_rng(0)
    return LinearSteering(A=np.eye(PROXY_STATE) * 0.9, B=rng.normal(0, 0.01, (PROXY_STATE, 8)), c=np.zeros(PROXY_STATE),
                          W=rng.normal(0, 0.1, (PROXY_STATE + 1, 8)), action_std=np.full(8, 0.5), fit_r2={"x": 0.5})


def _states(n=4, seed=0):
    """(n, HISTORY, 15) qpos and (n, HISTORY, 14) qvel of a short random-actions rollout."""
    dyn = AntDynamics()
    maze = MazeMap.parse(np.pad(np.zeros((5, 5), dtype=int), 1, constant_values=1))
    rng = np.random.default_rng(seed)
    prop = dyn.propagate(dyn.initial_snapshot((0.0, 0.0), 0.7), smooth_random_actions(rng, 40),
                         StateValidity(maze, (100.0, 100.0)), stop_at_goal=False)
    q, v = prop.qpos, prop.qvel
    idx = np.arange(10, 10 + n * 5, 5)[:, None] + np.arange(-HISTORY + 1, 1)[None]
    return q[idx], v[idx]


# ----- features -------------------------------------------------------------------------------
def test_features_ignore_where_the_robot_is_and_which_way_it_faces():
    qpos, qvel = _states()
    prev = np.random.default_rng(1).uniform(-1, 1, (len(qpos), 8))
    target = qpos[:, -1, :2] + np.array([3.0, -1.0])
    base = condition_features(qpos, qvel, prev, target)
    assert base.shape == (len(qpos), condition_size(HISTORY)) and base.dtype == np.float32

    # Rotate the whole world by theta about z and translate it: positions, headings, velocities, target.
    theta, shift = 1.1, np.array([7.0, -3.0])
    c, s = np.cos(theta), np.sin(theta)
    rot = np.array([[c, -s], [s, c]])
    q2, v2 = qpos.copy(), qvel.copy()
    q2[..., :2] = qpos[..., :2] @ rot.T + shift
    yaw_quat = np.array([np.cos(theta / 2), 0, 0, np.sin(theta / 2)])
    from ditree_gym.sampler.features import _quat_mul

    q2[..., 3:7] = _quat_mul(np.broadcast_to(yaw_quat, qpos[..., 3:7].shape), qpos[..., 3:7])
    v2[..., :2] = qvel[..., :2] @ rot.T  # world-frame linear velocity; angular velocity is in the body frame
    moved = condition_features(q2, v2, prev, target @ rot.T + shift)
    np.testing.assert_allclose(moved, base, atol=2e-5)
    # ... while moving the target does change them.
    assert not np.allclose(condition_features(qpos, qvel, prev, target + 5.0), base)


def test_features_reject_bad_shapes():
    qpos, qvel = _states(2)
    with pytest.raises(ValueError, match="qpos must be"):
        condition_features(qpos[:, :, :10], qvel, np.zeros((2, 8)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="prev_action"):
        condition_features(qpos, qvel, np.zeros((3, 8)), np.zeros((2, 2)))


# ----- refinement strength ---------------------------------------------------------------------
def test_rs_zero_returns_the_warm_start_exactly_and_one_ignores_it():
    sampler = _tiny_sampler()
    rng = np.random.default_rng(0)
    cond = rng.standard_normal((5, condition_size(HISTORY))).astype(np.float32)
    maps = np.zeros((5, 20, 20), np.float32)
    warm = rng.uniform(-1, 1, (5, CHUNK, 8))
    out = sampler.sample(cond, maps, np.random.default_rng(1), warm_start=warm, rs=0.0)
    assert np.array_equal(out, warm) and out is not warm
    # RS = 1 is a full generation: the warm start does not matter.
    a = sampler.sample(cond, maps, np.random.default_rng(2), warm_start=warm, rs=1.0)
    b = sampler.sample(cond, maps, np.random.default_rng(2), warm_start=-warm, rs=1.0)
    c = sampler.sample(cond, maps, np.random.default_rng(2))
    assert np.array_equal(a, b) and np.array_equal(a, c)
    # In between it is an edit: neither the warm start nor the generation from noise.
    half = sampler.sample(cond, maps, np.random.default_rng(2), warm_start=warm, rs=0.5)
    assert not np.array_equal(half, warm) and not np.array_equal(half, a)
    assert np.all(np.abs(a) <= 1.0)


@pytest.mark.parametrize("bad", [-0.1, 1.5, float("nan"), "half", None])
def test_rs_outside_the_unit_interval_is_an_error(bad):
    sampler = _tiny_sampler()
    warm = np.zeros((1, CHUNK, 8))
    with pytest.raises(ValueError, match="refinement strength"):
        sampler.sample(np.zeros((1, condition_size(HISTORY))), np.zeros((1, 20, 20)), np.random.default_rng(0), warm, rs=bad)
    with pytest.raises(ValueError, match="refinement strength"):
        FlowProposer(rs=bad, sampler=_tiny_sampler(_tiny_steering()))


def test_editing_needs_a_warm_start_and_checks_shapes():
    sampler = _tiny_sampler()
    cond, maps = np.zeros((2, condition_size(HISTORY))), np.zeros((2, 20, 20))
    with pytest.raises(ValueError, match="none was given"):
        sampler.sample(cond, maps, np.random.default_rng(0), rs=0.5)
    with pytest.raises(ValueError, match="warm_start must have shape"):
        sampler.sample(cond, maps, np.random.default_rng(0), warm_start=np.zeros((2, 10, 8)), rs=0.5)
    with pytest.raises(ValueError, match="cond must be"):
        sampler.sample(cond[:, :5], maps, np.random.default_rng(0))
    with pytest.raises(TypeError, match="generator"):
        sampler.sample(cond, maps, 42)
    with pytest.raises(ValueError, match="steering"):
        FlowProposer(rs=0.5, sampler=sampler)  # no steering in this artifact


def test_sampling_is_seeded_by_the_generator_numpy_or_torch():
    sampler = _tiny_sampler()
    cond = np.random.default_rng(0).standard_normal((3, condition_size(HISTORY)))
    maps = np.zeros((3, 20, 20))
    a = sampler.sample(cond, maps, np.random.default_rng(7))
    assert np.array_equal(a, sampler.sample(cond, maps, np.random.default_rng(7)))
    assert not np.array_equal(a, sampler.sample(cond, maps, np.random.default_rng(8)))
    # torch's generator seeds the torch numerics; the portable ones take only numpy's, whose bits are portable
    reference = sampler.with_numerics("torch")
    t = reference.sample(cond, maps, torch.Generator().manual_seed(7))
    assert np.array_equal(t, reference.sample(cond, maps, torch.Generator().manual_seed(7)))
    with pytest.raises(TypeError, match="numpy.random.Generator"):
        sampler.sample(cond, maps, torch.Generator().manual_seed(7))


# ----- warm start ------------------------------------------------------------------------------
def test_warm_start_is_seeded_bounded_and_its_noise_shrinks(tmp_path):
    steering = _tiny_steering()
    qpos, qvel = _states(3)
    target = qpos[:, -1, :2] + 5.0
    a = steering.warm_start(qpos[:, -1], qvel[:, -1], target, np.random.default_rng(0))
    assert a.shape == (3, CHUNK, 8) and np.all(np.abs(a) <= 1)
    assert np.array_equal(a, steering.warm_start(qpos[:, -1], qvel[:, -1], target, np.random.default_rng(0)))
    quiet = steering.warm_start(qpos[:, -1], qvel[:, -1], target, np.random.default_rng(1), sigma0=0.0)
    assert np.array_equal(quiet, steering.warm_start(qpos[:, -1], qvel[:, -1], target, np.random.default_rng(2), sigma0=0.0))
    dev = np.abs(a - quiet).mean(axis=(0, 2))
    assert dev[:8].mean() > dev[-8:].mean()  # sigma_t = sigma_0 (1 - t / H)
    path = steering.save(tmp_path / "steering.npz")
    again = LinearSteering.load(path)
    assert all(np.array_equal(getattr(again, k), getattr(steering, k)) for k in ("A", "B", "c", "W", "action_std"))
    assert again.fit_r2 == steering.fit_r2
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a steering file"):
        LinearSteering.load(tmp_path / "bad.npz")


class _Payload:
    """An object a pickle would have to construct (and could run code doing so): weights_only refuses it."""


# ----- artifacts -------------------------------------------------------------------------------
def test_artifact_round_trip_and_load_errors(tmp_path):
    sampler = _tiny_sampler()
    folder = export(tmp_path / "art", sampler.net, sampler.normalizer, {"note": "test"})
    again = FlowSampler.load(folder)
    cond, maps = np.ones((2, condition_size(HISTORY))), np.zeros((2, 20, 20))
    assert np.array_equal(again.sample(cond, maps, np.random.default_rng(0)), sampler.sample(cond, maps, np.random.default_rng(0)))
    assert json.loads((folder / "flow.json").read_text())["training"] == {"note": "test"}

    with pytest.raises(SamplerLoadError, match="no sampler checkpoint"):
        FlowSampler.load(tmp_path / "nowhere")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "flow.pt").write_bytes(b"\x00garbage")
    with pytest.raises(SamplerLoadError, match="not a readable"):
        FlowSampler.load(tmp_path / "junk")

    (tmp_path / "evil").mkdir()
    torch.save({"format": "ditree-gym-flow-v1", "obj": _Payload()}, tmp_path / "evil" / "flow.pt")
    with pytest.raises(SamplerLoadError, match="not a readable"):
        FlowSampler.load(tmp_path / "evil")

    blob = torch.load(folder / "flow.pt", weights_only=True)
    (tmp_path / "other").mkdir()
    torch.save(dict(blob, config=dict(blob["config"], cond_dim=7)), tmp_path / "other" / "flow.pt")
    with pytest.raises(SamplerLoadError, match="conditioning features"):
        FlowSampler.load(tmp_path / "other")
    (tmp_path / "shapes").mkdir()
    torch.save(dict(blob, config=dict(blob["config"], width=64)), tmp_path / "shapes" / "flow.pt")
    with pytest.raises(SamplerLoadError, match="does not match"):
        FlowSampler.load(tmp_path / "shapes")
    (tmp_path / "fmt").mkdir()
    torch.save(dict(blob, format="something-else"), tmp_path / "fmt" / "flow.pt")
    with pytest.raises(SamplerLoadError, match="not a ditree-gym-flow-v1"):
        FlowSampler.load(tmp_path / "fmt")


def test_the_shipped_sampler_loads_on_cpu_and_proposes_chunks():
    from ditree_gym.planners.proposer import ProposalQuery, check_proposer

    assert (ASSET_DIR / "flow.pt").stat().st_size < 20e6
    sampler = FlowSampler.load()
    assert sampler.steering is not None and next(sampler.net.parameters()).device.type == "cpu"
    qpos, qvel = _states(3)
    maze = MazeMap.parse(np.pad(np.zeros((5, 5), dtype=int), 1, constant_values=1))
    query = ProposalQuery(qpos, qvel, np.zeros((3, 8)), qpos[:, -1, :2] + 4.0, local_maps(maze, qpos[:, -1]))
    for rs in (0.0, 0.5, 1.0):
        proposer = FlowProposer(rs=rs, sampler=sampler)
        check_proposer(proposer)
        out = proposer.propose(query, np.random.default_rng(0))
        assert out.shape == (3, CHUNK, 8) and np.all(np.abs(out) <= 1)
        assert np.array_equal(out, proposer.propose(query, np.random.default_rng(0)))


# ----- data and training -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    """A real recording, small: 4 episodes of up to 120 steps in 2 procedural mazes."""
    import os

    from ditree_gym.datasets import record

    root = tmp_path_factory.mktemp("sampler-data")
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root / "minari")
    try:
        assert record.main(["--transitions", "300", "--episode-steps", "120", "--episodes-per-chunk", "2",
                            "--workers", "1", "--out", str(root / "run"), "--dataset-id", "ditree/tiny-v0"]) == 0
        yield "ditree/tiny-v0", root
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def test_demonstrations_cut_valid_chunks_with_hindsight_targets(tiny_dataset):
    from ditree_gym.sampler.data import load_demonstrations
    from ditree_gym.sampler.params import HINDSIGHT_MIN

    demos = load_demonstrations(tiny_dataset[0], progress=False)
    n = len(demos.qpos)
    assert demos.maps.shape == (n, 20, 20) and demos.actions.shape == (n, 8) and len(demos.starts) > 0
    # Every chunk lies inside its episode.
    assert np.all(demos.starts + CHUNK <= demos.episode_end[demos.starts])
    batch = demos.batch(demos.starts[:16], np.random.default_rng(0))
    assert batch["cond"].shape == (16, condition_size(HISTORY)) and batch["actions"].shape == (16, CHUNK, 8)
    i = demos.starts[0]
    assert np.array_equal(batch["actions"][0], demos.actions[i:i + CHUNK].astype(np.float32))
    # The target is ahead in the same episode: its squashed distance matches some later state's.
    later = demos.qpos[i + HINDSIGHT_MIN:demos.episode_end[i] + 1, :2]
    dist = np.tanh(np.linalg.norm(later - demos.qpos[i, :2], axis=1) / 4.0)
    assert np.min(np.abs(dist - batch["cond"][0, -1])) < 1e-5


def test_training_resumes_exports_and_fits_steering(tiny_dataset, tmp_path):
    from ditree_gym.sampler import steering, train

    dataset_id, _ = tiny_dataset
    args = ["--dataset-id", dataset_id, "--out", str(tmp_path / "run"), "--batch", "16", "--width", "32",
            "--blocks", "1", "--checkpoint-every", "3", "--threads", "1"]
    assert train.main(args + ["--steps", "3"]) == 0  # an interrupted run: 3 steps of a planned 6
    state = torch.load(tmp_path / "run" / "train_state.pt", weights_only=False)
    assert state["step"] == 3
    assert train.main(args + ["--steps", "6", "--export", str(tmp_path / "art")]) == 0  # resumes at 3, runs to 6
    meta = json.loads((tmp_path / "art" / "flow.json").read_text())
    assert meta["training"]["steps"] == 6 and [e["step"] for e in meta["training"]["log"]] == [3, 6]
    assert steering.main(["--dataset-id", dataset_id, "--export", str(tmp_path / "art"), "--samples", "500"]) == 0
    loaded = FlowSampler.load(tmp_path / "art")
    assert loaded.steering is not None and set(loaded.steering.fit_r2) >= {"proxy_next_state", "steering_action"}


def test_flow_matching_learns_a_conditional_chunk():
    """A few hundred steps on a toy problem: the chunk is +0.5 or -0.5 everywhere, chosen by one
    conditioning feature. Sampling from noise must return the right sign for each condition."""
    from ditree_gym.sampler.train import flow_matching_loss

    torch.manual_seed(0)
    c_dim = condition_size(HISTORY)
    net = FlowNet(c_dim, width=64, blocks=2, embed=32, map_features=8, time_features=8)
    norm = Normalizer(c_dim, 8)
    opt = torch.optim.Adam(net.parameters(), 3e-3)
    gen = torch.Generator().manual_seed(0)
    for _ in range(300):
        sign = torch.randint(0, 2, (64,), generator=gen).float() * 2 - 1
        cond = torch.zeros(64, c_dim)
        cond[:, 0] = sign
        batch = {"cond": cond, "maps": torch.zeros(64, 20, 20), "actions": 0.5 * sign[:, None, None].expand(64, CHUNK, 8)}
        loss = flow_matching_loss(net, norm, batch, gen)
        opt.zero_grad()
        loss.backward()
        opt.step()
    sampler = FlowSampler(net, norm, {"history": HISTORY})
    cond = np.zeros((2, c_dim), np.float32)
    cond[:, 0] = [1, -1]
    out = sampler.sample(cond, np.zeros((2, 20, 20)), np.random.default_rng(0))
    assert np.all(np.abs(out[0] - 0.5) < 0.15) and np.all(np.abs(out[1] + 0.5) < 0.15)


def test_closed_loop_evaluation_writes_its_tables(tmp_path):
    """The evaluation script end to end with a tiny untrained model (the figures are the shipped model's, in the card)."""
    from ditree_gym.sampler import evaluate

    folder = export(tmp_path / "art", _tiny_sampler().net, _tiny_sampler().normalizer, {"note": "test"})
    _tiny_steering().save(folder / "steering.npz")
    assert evaluate.main(["--sampler", str(folder), "--episodes", "2", "--rs", "0", "1", "--threads", "1",
                          "--out", str(tmp_path / "eval"), "--card", str(tmp_path / "card.md")]) == 0
    summary = json.loads((tmp_path / "eval" / "summary.json").read_text())
    for setting in ("open", "corridor"):
        for rs in ("0", "1"):
            st = summary["settings"][setting][rs]
            assert st["episodes"] == 2
            assert st["success_rate"] + st["flip_rate"] + st["collision_rate"] + st["timeout_rate"] == pytest.approx(1.0)
    rows = (tmp_path / "eval" / "episodes.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 2 * 2
    assert summary["latency_one_thread"]["batch64_queries_per_s"] > 0
    assert "| open | 0 | 2 |" in (tmp_path / "card.md").read_text()
    with pytest.raises(SystemExit):
        evaluate.main(["--sampler", str(folder), "--rs", "2"])
