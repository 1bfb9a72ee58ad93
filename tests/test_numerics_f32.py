"""The opt-in ``portable-f32`` numerics: exact float32 products, the network against torch, a committed plan digest."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ditree_gym import numerics as nx

ROOT = Path(__file__).resolve().parent.parent

#: The short plan of ``digests.make_plan`` (Narrow, seed 42, DGB 0.85, 24 edges, the same hash of its
#: path and tree) with the ``flow-f32`` proposer, as made on an AMD EPYC (AVX2, no AVX-512) and checked on
#: OpenBLAS's Sandybridge kernels with numpy's AVX2/FMA paths off. Another machine that gives other
#: bits has found a portability bug of these numerics.
F32_PLAN_DIGEST = "a6c7f8501cfc39845304d7f3cc8e3cf8e4358d737c3003a784d043741df7064a"


def _reference(x: np.ndarray, w: nx.F32Weights) -> np.ndarray:
    """:func:`f32_matmul` in Python integers (no float rounding in the sum), scaled back as it is."""
    q = [[int(v) for v in row] for row in w.q]
    out = []
    for row in x:
        t = float(np.max(np.abs(row)))
        r = max(t / w.limit, 2.0 ** -1000)
        xq = [int(v) for v in np.rint(row / r)]
        sums = np.array([float(sum(xq[k] * q[k][n] for k in range(len(xq)))) for n in range(w.shape[1])])
        out.append((sums * w.scale) * r)
    return np.array(out)


def _adversarial(k: int, n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """Weights whose first column is all +max (its column sum is the largest possible) and rows that
    fill the input limit with one sign: partial sums of that column reach the 2^24 bound."""
    w = rng.standard_normal((k, n)) * 0.05
    w[:, 0] = 0.05
    x = rng.standard_normal((6, k))
    x[0] = 3.0  # every product at its largest, all of one sign: the sum is limit * colsum
    x[1] = -7.5
    x[2, ::2] = 2.0
    x[2, 1::2] = -2.0  # alternating signs: partial sums swing, the total is small
    x[3] = 0.0  # an all-zero row
    x[4] *= 1e-300  # subnormal row scale territory
    x[5] = 3.0 - rng.random(k) * 3e-2  # all of one sign, near the limit, odd and even units: any overflow rounds
    return w, x


@pytest.mark.parametrize("k", [9, 384, 800])
def test_f32_products_are_exact_at_the_two_to_the_24_bound(k):
    rng = np.random.default_rng(k)
    w_, x = _adversarial(k, 5, rng)
    w = nx.F32Weights(w_)
    colsum = float(np.max(np.sum(np.abs(w.q.astype(np.float64)), axis=0)))
    # the limit is the tightest one: one more input unit could pass 2^24 in the fullest column
    assert w.limit * colsum <= 2.0 ** 24 < (w.limit + 1) * colsum
    got = nx.f32_matmul(x, w)
    ref = _reference(x, w)
    np.testing.assert_array_equal(got, ref)
    # the full-sign rows do reach the bound (the test is of the edge, not of easy sums)
    xq0 = np.rint(x[0] / (3.0 / w.limit))
    assert abs(float(xq0 @ w.q[:, 0].astype(np.float64))) > 2.0 ** 23
    # any summation order: permuted K, K in blocks of 37 summed in float32
    perm = rng.permutation(k)
    wp = nx.F32Weights.__new__(nx.F32Weights)
    wp.q, wp.scale, wp.limit, wp.shape = w.q[perm], w.scale, w.limit, w.shape
    np.testing.assert_array_equal(nx.f32_matmul(x[:, perm], wp), got)
    r = np.maximum(np.max(np.abs(x), axis=1, keepdims=True) / w.limit, 2.0 ** -1000)
    xq = np.rint(x / r).astype(np.float32)
    blocks = np.zeros((len(x), 5), dtype=np.float32)
    for i in range(0, k, 37):
        blocks += xq[:, i:i + 37] @ w.q[i:i + 37]
    np.testing.assert_array_equal((blocks.astype(np.float64) * w.scale) * r, got)
    # a row's result is its own: alone (the batch-1 path) or beside the others
    np.testing.assert_array_equal(np.concatenate([nx.f32_matmul(x[i:i + 1], w) for i in range(len(x))]), got)
    np.testing.assert_array_equal(nx.f32_matmul(x[0], w), got[0])
    # and it is the product to within the quantisation (8-bit weights, ~10-bit inputs)
    bound = 0.01 * np.abs(x).max(axis=1, keepdims=True) * np.abs(w_).sum(axis=0)
    assert np.all(np.abs(got - x @ w_) <= bound)


def test_f32_products_refuse_bad_inputs():
    w = nx.F32Linear(np.eye(3), None)
    for bad in (np.nan, np.inf):
        for x in (np.array([[1.0, bad, 0.0]]), np.array([[1.0, 2.0, 3.0], [1.0, bad, 0.0]])):
            with pytest.raises(ValueError, match="NaN or inf"):
                w(x)
    with pytest.raises(ValueError, match="finite"):
        nx.F32Weights(np.array([[np.nan]]))
    with pytest.raises(ValueError, match="w_bits"):
        nx.F32Weights(np.eye(2), w_bits=20)
    with pytest.raises(ValueError, match="2\\^24"):
        nx.F32Weights(np.ones((5000, 2)), w_bits=12)
    assert nx.f32_matmul(np.zeros((2, 0)), nx.F32Weights(np.zeros((0, 3)))).shape == (2, 3)


@pytest.fixture(scope="module")
def sampler():
    from ditree_gym.sampler.sampler import FlowSampler

    return FlowSampler.load(numerics="torch")


def _queries(sampler, b: int, seed: int):
    """Conditioning near the data's (normalised features ~ N(0, 1)) and sparse binary maps."""
    rng = np.random.default_rng(seed)
    norm = sampler._normalizer_arrays()
    cond = (norm["cond_mean"] + norm["cond_std"] * rng.standard_normal((b, len(norm["cond_mean"])))).astype(np.float32)
    maps = (rng.random((b, 20, 20)) < 0.2).astype(np.float32)
    return cond, maps


@pytest.mark.parametrize("steps", [1, 2])
def test_f32_sampling_agrees_with_torch(sampler, steps):
    """The stated tolerance of these numerics: torques in [-1, 1] within 3e-2 of the float32 torch
    network's, RMS within 3e-3 (measured on 512 recorded planner queries, one Euler step: max 8.4e-3,
    RMS 7.2e-4; the float64 portable numerics: 4.5e-6 and 8e-7)."""
    cond, maps = _queries(sampler, 64, 4)
    ref = sampler.sample(cond, maps, np.random.default_rng(9), steps=steps)
    f32 = sampler.with_numerics("portable-f32")
    got = f32.sample(cond, maps, np.random.default_rng(9), steps=steps)
    assert got.shape == ref.shape == (64, 64, 8) and got.dtype == np.float64
    err = got - ref
    worst, rms = float(np.abs(err).max()), float(np.sqrt(np.mean(err ** 2)))
    assert worst < 3e-2 and rms < 3e-3, (worst, rms)
    # not the float64 portable numerics' bits: these are numerics of their own
    portable = sampler.with_numerics("portable").sample(cond, maps, np.random.default_rng(9), steps=steps)
    assert not np.array_equal(got, portable)
    # the network's layers are float32 ones but the output layer, which stays exact float64
    net = f32.portable_net
    assert isinstance(net.inp, nx.F32Linear) and isinstance(net.films, nx.F32Linear)
    assert isinstance(net.out, nx.ExactLinear)


def test_f32_sampling_is_batch_and_thread_independent(sampler):
    from threadpoolctl import threadpool_limits

    from ditree_gym.sampler.portable import PortableFlowNet

    f32 = sampler.with_numerics("portable-f32")
    cond, maps = _queries(sampler, 16, 5)
    with threadpool_limits(limits=1, user_api="blas"):
        one = f32.sample(cond, maps, np.random.default_rng(11), steps=2)
    with threadpool_limits(limits=2, user_api="blas"):
        np.testing.assert_array_equal(f32.sample(cond, maps, np.random.default_rng(11), steps=2), one)
    # each query's network answer is its own: alone (fresh networks, no encoder cache) as in the batch
    net = f32.portable_net
    u = np.random.default_rng(12).standard_normal((16, 64, 8))
    t = np.linspace(0.0, 0.9, 16)
    c = cond.astype(np.float64)
    together = net.denoise(u, t, net.context(c, maps))
    for i in (0, 7, 15):
        fresh = PortableFlowNet.from_torch(sampler.net, linear=nx.F32Linear, out_linear=nx.ExactLinear)
        np.testing.assert_array_equal(fresh.denoise(u[i:i + 1], t[i:i + 1], fresh.context(c[i:i + 1], maps[i:i + 1])),
                                      together[i:i + 1])


_SAMPLE = ("import hashlib, numpy as np; from ditree_gym.sampler.sampler import FlowSampler; "
           "rng = np.random.default_rng(5); s = FlowSampler.load(numerics='portable-f32'); "
           "cond = rng.standard_normal((16, 98)).astype(np.float32); "
           "maps = (rng.random((16, 20, 20)) < 0.2).astype(np.float32); "
           "out = s.sample(cond, maps, np.random.default_rng(9), steps=2); "
           "print('DIGEST', hashlib.sha256(np.ascontiguousarray(out).tobytes()).hexdigest())")


def _sample_digest(env_extra: dict) -> str:
    env = dict(os.environ, **env_extra)
    out = subprocess.run([sys.executable, "-c", _SAMPLE], env=env, cwd=ROOT, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    return [line for line in out.stdout.splitlines() if line.startswith("DIGEST")][0]


def test_f32_sampling_ignores_the_kernel_path():
    """Two BLAS threads, and the kernels of an older x86-64 (OpenBLAS's Sandybridge sgemm, numpy's
    baseline code paths) give the bits of one thread on this machine's own kernels."""
    here = _sample_digest({"OPENBLAS_NUM_THREADS": "1"})
    old = {"OPENBLAS_NUM_THREADS": "2", "OPENBLAS_CORETYPE": "Sandybridge",
           "NPY_DISABLE_CPU_FEATURES": "AVX512F AVX512CD AVX512_SKX AVX2 FMA3 AVX F16C X86_V3 X86_V4"}
    assert _sample_digest(old) == here


def _plan_digest() -> str:
    """``digests.make_plan("Narrow")``'s hash, with the ``flow-f32`` proposer."""
    from ditree_gym.budget import Budget
    from ditree_gym.digests import PLAN_DGB, PLAN_ITERATIONS, PLAN_SEED, actions_digest
    from ditree_gym.planners.proposer import proposer_factory
    from ditree_gym.planners.rrt import KinodynamicRRT

    proposer = proposer_factory("flow-f32")[1](1.0)
    rrt = KinodynamicRRT("Narrow", proposer, dgb=PLAN_DGB, seed=PLAN_SEED)
    res = rrt.plan(Budget(iterations=PLAN_ITERATIONS, clock="cpu"))
    h = hashlib.sha256(bytes.fromhex(actions_digest(res.actions)))
    h.update(np.ascontiguousarray(res.tree_edge_xy, dtype="<f4").tobytes())
    h.update(np.ascontiguousarray(res.tree_parent, dtype="<i4").tobytes())
    return h.hexdigest()


def test_a_seeded_f32_plan_repeats_and_has_its_committed_digest():
    first = _plan_digest()
    assert _plan_digest() == first
    assert first == F32_PLAN_DIGEST, (f"the flow-f32 plan of Narrow (digests.make_plan's seed and edges) gave {first}, "
                                      f"the committed digest is {F32_PLAN_DIGEST}: these numerics gave other bits on "
                                      f"this machine; see docs/reproduction.md (Across machines)")


def test_the_f32_proposer_has_its_own_identity():
    from ditree_gym.agents.registry import make_agent
    from ditree_gym.planners.proposer import proposer_factory, proposer_identity

    f32 = proposer_factory("flow-f32")[1](1.0)
    portable = proposer_factory("flow")[1](1.0)
    assert f32.numerics == "portable-f32" and f32.portable  # features and warm start portable too
    assert proposer_identity(f32)["numerics"] == f"portable-f32-{nx.F32_REVISION}"
    assert {k: v for k, v in proposer_identity(f32).items() if k != "numerics"} == \
        {k: v for k, v in proposer_identity(portable).items() if k != "numerics"}
    agent = make_agent("guided", proposer="flow-f32")
    assert agent.proposer_name == "flow-f32"
    assert proposer_identity(agent.make_proposer(1.0))["numerics"] == "portable-f32-1"
    from ditree_gym.sampler.sampler import FlowSampler

    with pytest.raises(ValueError, match="numerics must be one of .*'portable-f32'"):
        FlowSampler.load(numerics="f32")
    # the expert has no float32 numerics: its choices are unchanged
    from ditree_gym.expert.policy import ExpertPolicy

    with pytest.raises(ValueError, match="numerics"):
        ExpertPolicy.load(numerics="portable-f32")
