"""Portable numerics: exact products, elementary functions, and the portable networks against their torch references."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ditree_gym import numerics as nx

ROOT = Path(__file__).resolve().parent.parent


def _row_bits(row: np.ndarray, w: nx.QuantizedWeights) -> int:
    """The fractional bits a row is quantised to: the most for which no partial sum reaches 2^53."""
    top = float(np.max(np.abs(row)))
    return nx.MAX_INPUT_BITS if top == 0 else min(nx.MAX_INPUT_BITS, int(np.frexp(2.0 ** 53 / (top * w.colsum))[1]) - 2)


def _exact_reference(x: np.ndarray, w: nx.QuantizedWeights) -> np.ndarray:
    """The same product in Python integers (no float rounding at all), scaled back."""
    wq = [[int(v) for v in row] for row in w.q]
    out = []
    for row in x:
        a = _row_bits(row, w)
        xq = [int(v) for v in np.rint(row * 2.0 ** a)]
        out.append([math.ldexp(float(sum(xq[k] * wq[k][j] for k in range(len(xq)))), -(a + w.bits))
                    for j in range(w.shape[1])])
    return np.array(out)


@pytest.mark.parametrize("scale", [1e-3, 1.0, 50.0, 1e6])
def test_exact_matmul_equals_integer_arithmetic_and_ignores_the_order(scale):
    rng = np.random.default_rng(0)
    x = rng.standard_normal((5, 300)) * scale
    w = nx.QuantizedWeights(rng.standard_normal((300, 7)) * 0.1)
    got = nx.exact_matmul(x, w)
    np.testing.assert_array_equal(got, _exact_reference(x, w))
    # Any summation order gives the same bits: permute K, or sum K in blocks.
    perm = rng.permutation(300)
    wp = nx.QuantizedWeights.__new__(nx.QuantizedWeights)
    wp.q, wp.bits, wp.colsum, wp.shape = w.q[perm], w.bits, w.colsum, w.shape
    np.testing.assert_array_equal(nx.exact_matmul(x[:, perm], wp), got)
    a = np.array([[_row_bits(row, w)] for row in x])
    xq = np.rint(x * 2.0 ** a)
    blocks = sum(xq[:, i:i + 37] @ w.q[i:i + 37] for i in range(0, 300, 37))
    np.testing.assert_array_equal(blocks * 2.0 ** -(a + w.bits), got)
    # A row's result does not depend on the rows beside it (each is quantised on its own).
    np.testing.assert_array_equal(np.concatenate([nx.exact_matmul(x[i:i + 1], w) for i in range(5)]), got)
    # And it is the product to within the quantisation.
    np.testing.assert_allclose(got, x @ (w.q * 2.0 ** -w.bits), rtol=0, atol=1e-6 * scale * 300)


def test_exact_matmul_refuses_non_finite_inputs():
    w = nx.QuantizedWeights(np.eye(3))
    with pytest.raises(ValueError, match="NaN or inf"):
        nx.exact_matmul(np.array([[1.0, np.nan, 0.0]]), w)
    with pytest.raises(ValueError, match="finite"):
        nx.QuantizedWeights(np.array([[np.inf]]))


def test_elementary_functions_agree_with_numpy():
    x = np.linspace(-40, 40, 20001)
    np.testing.assert_allclose(nx.exp(x), np.exp(x), rtol=5e-13)
    np.testing.assert_allclose(nx.tanh(x), np.tanh(x), rtol=0, atol=5e-13)
    small = np.linspace(-0.1, 0.1, 2001)
    np.testing.assert_allclose(nx.tanh(small), np.tanh(small), rtol=1e-13, atol=1e-300)
    np.testing.assert_allclose(nx.silu(x), x / (1 + np.exp(-x)), rtol=1e-12, atol=1e-300)
    big = np.linspace(-300, 300, 50001)
    s, c = nx.sin_cos(big)
    np.testing.assert_allclose(s, np.sin(big), rtol=0, atol=1e-13)
    np.testing.assert_allclose(c, np.cos(big), rtol=0, atol=1e-13)
    with pytest.raises(ValueError, match="1e5"):
        nx.sin_cos(np.array([1e6]))


def test_sums_and_layer_norm_agree_with_numpy():
    rng = np.random.default_rng(1)
    x = rng.standard_normal((4, 384)) * 3 + 1
    np.testing.assert_allclose(nx.tree_sum(x), x.sum(axis=1), rtol=1e-13)
    ref = (x - x.mean(1, keepdims=True)) / np.sqrt(x.var(1, keepdims=True) + 1e-5)
    np.testing.assert_allclose(nx.layer_norm(x), ref, rtol=0, atol=1e-12)
    assert nx.tree_sum(np.zeros((2, 0))).shape == (2,)


def test_heading_is_the_yaw_without_trigonometry():
    from ditree_gym.envs.validity import torso_yaw

    rng = np.random.default_rng(2)
    q = rng.standard_normal((1000, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    yaw = torso_yaw(q)
    c, s = nx.heading(q)
    np.testing.assert_allclose(c, np.cos(yaw), atol=1e-14)
    np.testing.assert_allclose(s, np.sin(yaw), atol=1e-14)
    ch, sh = nx.half_angle(c, s)
    np.testing.assert_allclose(ch, np.cos(yaw / 2), atol=1e-12)
    np.testing.assert_allclose(sh, np.sin(yaw / 2), atol=1e-12)
    assert nx.heading(np.array([0.0, 0.0, 0.0, 0.0])) == (1.0, 0.0)  # degenerate: no heading, the identity


@pytest.fixture(scope="module")
def sampler():
    from ditree_gym.sampler.sampler import FlowSampler

    return FlowSampler.load(numerics="torch")


def test_portable_flow_network_matches_torch(sampler):
    import torch

    rng = np.random.default_rng(3)
    b = 5
    cond = rng.standard_normal((b, sampler.net.config["cond_dim"])).astype(np.float32)
    maps = (rng.random((b, 20, 20)) < 0.3).astype(np.float32)
    maps[1] = maps[0]  # a repeated map goes through the encoder cache: the same features
    u = rng.standard_normal((b, 64, 8)).astype(np.float32)
    t = np.array([0.0, 0.25, 0.5, 0.75, 0.99], dtype=np.float32)
    net = sampler.portable_net
    with torch.no_grad():
        ctx = sampler.net.context(torch.from_numpy(cond), torch.from_numpy(maps))
        ref = sampler.net.denoise(torch.from_numpy(u), torch.from_numpy(t), ctx).numpy()
    got_ctx = net.context(cond.astype(np.float64), maps)
    np.testing.assert_allclose(got_ctx, ctx.numpy(), rtol=0, atol=1e-4)
    got = net.denoise(u.astype(np.float64), t.astype(np.float64), got_ctx)
    np.testing.assert_allclose(got, ref, rtol=0, atol=2e-4)
    # the encoder cache returns exactly what it would compute
    fresh = type(net)(sampler.net.state_dict(), sampler.net.config)
    np.testing.assert_array_equal(fresh.map_features(maps[::-1].copy()), net.map_features(maps[::-1].copy()))
    # a cache smaller than a batch's maps evicts the oldest and still answers every row exactly
    import ditree_gym.sampler.portable as portable

    small = type(net)(sampler.net.state_dict(), sampler.net.config)
    old_size, portable.MAP_CACHE_SIZE = portable.MAP_CACHE_SIZE, 2
    try:
        for _ in range(2):
            np.testing.assert_array_equal(small.map_features(maps), got_ctx[:, -net.map_fc.w.shape[1]:])
        assert len(small._map_cache) == 2
    finally:
        portable.MAP_CACHE_SIZE = old_size
    # each query's answer is its own: the same bits alone as beside the other queries
    one = [fresh.denoise(u[i:i + 1].astype(np.float64), t[i:i + 1].astype(np.float64),
                         type(net)(sampler.net.state_dict(), sampler.net.config).context(cond[i:i + 1].astype(np.float64),
                                                                                        maps[i:i + 1]))
           for i in range(b)]
    np.testing.assert_array_equal(np.concatenate(one), got)


@pytest.mark.parametrize("rs", [1.0, 0.5])
def test_portable_sampling_matches_torch_sampling(sampler, rs):
    rng = np.random.default_rng(4)
    b = 4
    cond = rng.standard_normal((b, sampler.net.config["cond_dim"])).astype(np.float32)
    maps = (rng.random((b, 20, 20)) < 0.2).astype(np.float32)
    warm = None if rs == 1.0 else np.clip(rng.standard_normal((b, 64, 8)) * 0.3, -1, 1)
    ref = sampler.sample(cond, maps, np.random.default_rng(9), warm_start=warm, rs=rs)
    port = sampler.with_numerics("portable")
    got = port.sample(cond, maps, np.random.default_rng(9), warm_start=warm, rs=rs)
    assert got.shape == ref.shape == (b, 64, 8) and got.dtype == np.float64
    np.testing.assert_allclose(got, ref, rtol=0, atol=2e-4)
    np.testing.assert_array_equal(port.sample(cond, maps, np.random.default_rng(9), warm_start=warm, rs=rs), got)
    with pytest.raises(TypeError, match="numpy.random.Generator"):
        import torch

        port.sample(cond, maps, torch.Generator(), rs=1.0)
    with pytest.raises(ValueError, match="numerics must be one of"):
        sampler.with_numerics("fast")


def test_portable_expert_matches_torch():
    from ditree_gym.expert.policy import ExpertPolicy

    rng = np.random.default_rng(5)
    qpos = rng.standard_normal((64, 15))
    qpos[:, 3:7] /= np.linalg.norm(qpos[:, 3:7], axis=1, keepdims=True)
    qvel, goal = rng.standard_normal((64, 14)), rng.standard_normal((64, 2)) * 5
    ref = ExpertPolicy.load().act(qpos, qvel, goal)
    got = ExpertPolicy.load(numerics="portable").act(qpos, qvel, goal)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-4)
    with pytest.raises(ValueError, match="numerics"):
        ExpertPolicy.load(numerics="fast")


def test_the_flow_proposer_records_its_numerics():
    from ditree_gym.planners.proposer import proposer_factory, proposer_identity

    portable = proposer_factory("flow")[1](1.0)
    torch_ = proposer_factory("flow-torch")[1](1.0)
    assert proposer_identity(portable)["numerics"] == f"portable-{nx.PORTABLE_REVISION}"
    # the torch path keeps the identity every committed result has (no numerics entry), so they still resume
    assert "numerics" not in proposer_identity(torch_)
    assert {k: v for k, v in proposer_identity(portable).items() if k != "numerics"} == proposer_identity(torch_)
    # every plan says where it was made, outside its identity
    from ditree_gym.budget import Budget
    from ditree_gym.planners.results import IDENTITY_KEYS
    from ditree_gym.planners.rrt import KinodynamicRRT

    params = KinodynamicRRT("Narrow", portable).params(Budget(iterations=1))
    assert params["platform"]["machine"] and "cpu" in params["platform"] and "libc" in params["platform"]
    assert "platform" not in IDENTITY_KEYS


_PLAN = ("import hashlib, numpy as np; from ditree_gym.planners.rrt import KinodynamicRRT; from ditree_gym.budget import Budget; "
         "from ditree_gym.planners.proposer import proposer_factory; {setup}"
         "r = KinodynamicRRT('Narrow', proposer_factory('flow')[1](0.5), dgb=0.85, seed=7).plan(Budget(iterations=20)); "
         "print('DIGEST', hashlib.sha256(np.ascontiguousarray(r.actions).tobytes()).hexdigest())")


def _digest_in_subprocess(env_extra: dict, setup: str = "") -> str:
    env = dict(os.environ, **env_extra)
    out = subprocess.run([sys.executable, "-c", _PLAN.format(setup=setup)], env=env, cwd=ROOT, capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    return [line for line in out.stdout.splitlines() if line.startswith("DIGEST")][0]


def test_thread_settings_and_kernel_paths_never_change_a_portable_plan():
    """RS 0.5 exercises the warm start too. One thread, two BLAS and torch threads, and the kernels
    of an older x86-64 (torch's and numpy's baseline code paths, OpenBLAS's Sandybridge kernels)."""
    one = _digest_in_subprocess({"OPENBLAS_NUM_THREADS": "1"}, "import torch; torch.set_num_threads(1); ")
    two = _digest_in_subprocess({"OPENBLAS_NUM_THREADS": "2"}, "import torch; torch.set_num_threads(2); ")
    old = _digest_in_subprocess({"ATEN_CPU_CAPABILITY": "default", "NPY_DISABLE_CPU_FEATURES": "AVX2 FMA3 AVX F16C X86_V3",
                                 "OPENBLAS_CORETYPE": "Sandybridge"})
    assert one == two == old


def test_a_torch_study_folder_is_not_resumed_with_other_numerics(tmp_path):
    """A study planned with the torch sampler (as the earlier one, results/study-torch, was): the
    portable default is another run, refused before anything is planned, and the message says why
    and how to read the results. Its manifest: the committed study's, as the torch sampler records
    it (no ``numerics`` in the proposer identity), written sealed as the planner writes one."""
    import json

    from ditree_gym import store
    from ditree_gym.budget import Budget
    from ditree_gym.store import Stem
    from ditree_gym.study.planning import StudyError, open_study_folder, study_agent

    (tmp_path / "factorial").mkdir()
    manifest = json.loads((ROOT / "results" / "study" / "factorial" / "study.json").read_text())
    assert manifest["proposer_identity"].pop("numerics") == "portable-1"  # the committed study is portable
    manifest.pop("sidecar_sha256")
    store.write(Stem.of(tmp_path / "factorial" / "study.json"), None, manifest)
    before = sorted(p.name for p in (tmp_path / "factorial").iterdir())
    with pytest.raises(StudyError, match="float32 torch sampler.*flow-torch.*--from"):
        open_study_folder(tmp_path, "factorial", study_agent("factorial"), Budget(120.0, None, "cpu"))
    assert sorted(p.name for p in (tmp_path / "factorial").iterdir()) == before
