"""Issue 31: the compiled kernel of ``exact_matmul`` gives numpy's bits, on any input and thread count, and plans
replan identically on it.

Bits are compared as integers (``view(np.uint64)``), so that a -0.0 where numpy has +0.0 fails too. Each test
that compares the two paths also checks that the compiled kernel really ran: a silent fallback to numpy would
otherwise compare numpy with itself.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ditree_gym import numerics as nx

pytest.importorskip("numba", reason="the compiled kernel needs numba (a dependency of the package)")

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def kernel_calls(monkeypatch):
    """Counts the compiled kernel's products (those that ran on it, not on numpy)."""
    kern = nx._compiled()
    calls = []
    real = kern.product

    def counted(xq, w, threads=1):
        calls.append(threads)
        return real(xq, w, threads)

    monkeypatch.setattr(kern, "product", counted)
    before = nx.kernel(), nx.kernel_threads()
    yield calls
    nx.set_kernel(before[0])
    nx.set_kernel_threads(before[1])


def _bits(y: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(y, dtype=np.float64).view(np.uint64)


def _both(x, w, threads: int):
    """(numpy kernel's result, compiled kernel's result on ``threads`` threads)."""
    nx.set_kernel("numpy")
    ref = nx.exact_matmul(x, w)
    nx.set_kernel("compiled")
    nx.set_kernel_threads(threads)
    return ref, nx.exact_matmul(x, w)


def _cases():
    """(name, x, weights (K, N), w_bits): random, at the 2^53 bound, zeros, negatives, large K, odd shapes."""
    rng = np.random.default_rng(31)
    yield "random b16", rng.standard_normal((16, 384)), rng.standard_normal((384, 384)) * 0.05, nx.W_BITS
    yield "random b1", rng.standard_normal((1, 448)), rng.standard_normal((448, 256)) * 0.05, nx.W_BITS
    yield "wide b1", rng.standard_normal((1, 256)) * 30, rng.standard_normal((256, 3072)), nx.W_BITS
    # Every weight at the top magnitude, one sign, and equal inputs: each column's sum is the largest
    # the bound allows (2^a * max|x| * colsum just under 2^53 / 4 .. 2^53 / 2).
    k = 384
    yield "at the bound", np.full((5, k), 3.0) * np.array([1, -1, 7, -1e6, 1e-9])[:, None], np.ones((k, 40)), nx.W_BITS
    yield "large K at the bound", np.full((3, 20000), -0.7), -np.ones((20000, 33)), nx.W_BITS
    big = rng.standard_normal((2, 5000)) * 1e3
    yield "large K random", big, rng.standard_normal((5000, 70)), nx.W_BITS
    # Zeros: all-zero rows (every product +-0), exact cancellation to zero, zero columns, negative zeros.
    x = rng.standard_normal((6, 64))
    x[1] = 0.0
    x[2] = -0.0
    x[3, :] = 1.0
    w = rng.standard_normal((64, 48))
    w[:, 5] = 0.0
    w[:, 6] = -w[:, 6].copy()
    w[:32, 7], w[32:, 7] = 1.0, -1.0  # row 3 (all ones) cancels exactly in column 7
    w[:, 8] = -np.abs(w[:, 8])  # row 1 times negatives: -0 products, summed to +0 by BLAS
    yield "zeros and cancellation", x, w, nx.W_BITS
    yield "negative", -np.abs(rng.standard_normal((16, 100))), -np.abs(rng.standard_normal((100, 17))), nx.W_BITS
    yield "tiny and huge rows", rng.standard_normal((4, 50)) * np.array([1e-280, 1e-8, 1e8, 1e300])[:, None], \
        rng.standard_normal((50, 20)), nx.W_BITS
    yield "N below a chunk", rng.standard_normal((7, 9)), rng.standard_normal((9, 3)), nx.W_BITS
    yield "one column", rng.standard_normal((16, 130)), rng.standard_normal((130, 1)), nx.W_BITS
    # Weights past float32's 24 bits: the kernel keeps them in float64 (still exact).
    yield "30-bit weights", rng.standard_normal((16, 96)), rng.standard_normal((96, 50)), 30


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("case", list(_cases()), ids=lambda c: c[0])
def test_the_compiled_kernel_gives_numpys_bits(case, threads, kernel_calls):
    _, x, weights, bits = case
    w = nx.QuantizedWeights(weights, w_bits=bits)
    ref, got = _both(x, w, threads)
    assert kernel_calls == [threads]
    assert got.shape == ref.shape and got.dtype == ref.dtype
    np.testing.assert_array_equal(_bits(got), _bits(ref))
    assert w.compact.dtype == (np.float32 if bits <= 24 else np.float64)
    np.testing.assert_array_equal(w.compact, w.q)  # the compact weights are the same integers


def test_the_bound_cases_reach_the_bound():
    """The "at the bound" inputs do what they are there for: a column sum above 2^50 (so a kernel that
    lost bits, e.g. by accumulating in float32, would differ), and zeros come out +0 in the numpy path."""
    cases = {c[0]: c for c in _cases()}
    for name in ("at the bound", "large K at the bound"):
        _, x, weights, bits = cases[name]
        w = nx.QuantizedWeights(weights, w_bits=bits)
        nx.set_kernel("numpy")
        y = nx.exact_matmul(x, w)
        # the integer sums: y times 2^(a + bits), with a the row's input bits (exact_matmul's rule)
        a = np.array([min(nx.MAX_INPUT_BITS, np.frexp(2.0 ** 53 / (np.abs(r).max() * w.colsum))[1] - 2) for r in x])
        assert (np.abs(y) * 2.0 ** (w.bits + a[:, None])).max() > 2.0 ** 50, name
    _, x, weights, bits = cases["zeros and cancellation"]
    y = nx.exact_matmul(x, nx.QuantizedWeights(weights, w_bits=bits))
    assert (y[1] == 0).all() and not np.signbit(y[1]).any() and y[3, 7] == 0 and not np.signbit(y[3, 7])


@pytest.mark.parametrize("threads", [1, 2])
def test_any_input_layout_and_batch_gives_the_same_bits(threads, kernel_calls):
    rng = np.random.default_rng(7)
    w = nx.QuantizedWeights(rng.standard_normal((130, 70)) * 0.1)
    base = rng.standard_normal((16, 260))
    inputs = {"strided": base[:, ::2], "transposed": np.asfortranarray(base[:, :130]), "one row, 1-D": base[0, :130],
              "3-D": base[:12, :130].reshape(3, 4, 130), "float32": base[:5, :130].astype(np.float32)}
    for b in (1, 2, 3, 4, 5, 16):
        inputs[f"batch {b}"] = base[:b, 1:131]
    for name, x in inputs.items():
        ref, got = _both(x, w, threads)
        assert got.shape == ref.shape, name
        np.testing.assert_array_equal(_bits(got), _bits(ref), err_msg=name)
    assert len(kernel_calls) == len(inputs)
    # a row's result does not depend on the batch beside it, on either thread count
    rows = np.concatenate([nx.exact_matmul(base[i:i + 1, 1:131], w) for i in range(16)])
    np.testing.assert_array_equal(_bits(rows), _bits(nx.exact_matmul(base[:, 1:131], w)))


@pytest.mark.parametrize("threads", [1, 2])
def test_tall_products_go_to_numpy_and_would_give_the_same_bits_compiled(threads, kernel_calls, monkeypatch):
    """Beyond ``COMPILED_MAX_ROWS`` rows numpy's BLAS is faster and takes the product; the compiled kernel,
    made to take them, gives the same bits (the map encoder's convolution is such a product)."""
    rng = np.random.default_rng(3)
    w = nx.QuantizedWeights(rng.standard_normal((144, 32)) * 0.2)
    x = rng.standard_normal((nx.COMPILED_MAX_ROWS + 1, 144))
    ref, got = _both(x, w, threads)
    assert kernel_calls == []
    monkeypatch.setattr(nx, "COMPILED_MAX_ROWS", 10 ** 9)
    for rows in (17, 33, 1600):
        x = rng.standard_normal((rows, 144))
        ref, got = _both(x, w, threads)
        np.testing.assert_array_equal(_bits(got), _bits(ref), err_msg=f"{rows} rows")
    assert kernel_calls == [threads] * 3


def test_kernel_choice_and_threads_are_checked_and_restored(kernel_calls):
    with pytest.raises(ValueError, match=r"'numpy', 'compiled'.*'blas'"):
        nx.set_kernel("blas")
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="threads must be an integer >= 1"):
            nx.set_kernel_threads(bad)
    nx.set_kernel_threads(1)
    with nx.single_threaded(2):
        assert nx.kernel_threads() == 2
        nx.set_kernel("compiled")
        nx.exact_matmul(np.ones((1, 40)), nx.QuantizedWeights(np.ones((40, 40))))
    assert nx.kernel_threads() == 1 and kernel_calls == [2]
    assert nx.set_kernel("numpy") == "compiled" and nx.kernel() == "numpy"
    nx.exact_matmul(np.ones((1, 40)), nx.QuantizedWeights(np.ones((40, 40))))
    assert kernel_calls == [2]  # the numpy kernel does not touch the compiled one


def test_the_weights_stay_in_step_with_their_compact_copy():
    w = nx.QuantizedWeights(np.arange(12.0).reshape(3, 4))
    with pytest.raises(ValueError, match="read-only"):
        w.q[0, 0] = 5.0
    assert w.compact.dtype == np.float32
    w.q = w.q[::-1]
    np.testing.assert_array_equal(w.compact, w.q)


def _kernel_in_subprocess(value: str | None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != nx.KERNEL_ENV}
    if value is not None:
        env[nx.KERNEL_ENV] = value
    return subprocess.run([sys.executable, "-c", "from ditree_gym import numerics as nx; print(nx.kernel())"],
                          check=False, env=env, cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_the_environment_variable_chooses_the_kernel():
    assert _kernel_in_subprocess(None).stdout.strip() == "compiled"  # numba is installed here
    assert _kernel_in_subprocess("numpy").stdout.strip() == "numpy"
    bad = _kernel_in_subprocess("fast")
    assert bad.returncode != 0 and "DITREE_GYM_KERNEL must be one of 'numpy', 'compiled', got 'fast'" in bad.stderr


_ISA_SCRIPT = """
import hashlib, sys
import numpy as np
sys.path.insert(0, {tests!r})
from test_kernel import _cases
from ditree_gym import numerics as nx
nx.set_kernel({kernel!r})
h = hashlib.sha256()
for name, x, weights, bits in _cases():
    w = nx.QuantizedWeights(weights, w_bits=bits)
    for threads in (1, 2):
        nx.set_kernel_threads(threads)
        h.update(np.ascontiguousarray(nx.exact_matmul(x, w)).view(np.uint64).tobytes())
print(nx.kernel(), h.hexdigest())
"""


def _run_script(script: str, kernel: str, extra: dict, timeout: int) -> list[str]:
    """``script`` (formatted with the tests folder and ``kernel``) in a fresh interpreter under ``extra``
    environment variables; its printed words (the kernel that ran, a digest)."""
    env = dict(os.environ, **extra)
    code = script.format(tests=str(ROOT / "tests"), kernel=kernel)
    out = subprocess.run([sys.executable, "-c", code], check=False, env=env, cwd=ROOT, capture_output=True,
                         text=True, timeout=timeout)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout.split()


def test_the_kernel_compiled_for_a_baseline_x86_64_gives_the_same_bits(tmp_path):
    """Another machine compiles the kernel for its own instruction set (numba targets the host CPU). Built
    here for numba's generic CPU (no AVX, no FMA), in a fresh cache, every case gives numpy's bits."""
    generic = _run_script(_ISA_SCRIPT, "compiled", {"NUMBA_CPU_NAME": "generic", "NUMBA_CACHE_DIR": str(tmp_path)}, 600)
    assert generic[0] == "compiled" and any(tmp_path.rglob("*.nbi"))  # compiled there, for that CPU
    assert generic[1] == _run_script(_ISA_SCRIPT, "numpy", {}, 600)[1]


def test_a_short_plan_replans_its_digest_on_the_compiled_kernel_on_one_and_two_threads(kernel_calls, fused_calls,
                                                                                       monkeypatch):
    """The committed digest of the Narrow plan (24 edges), made on the compiled kernel: on one thread every
    sampler layer is a fused one (and the tall map-encoder products are numpy's); then with its products split
    across two threads, where the numpy code runs on the threaded product (the planner runs under
    ``single_threaded()``, which would set one: here it is made to set two)."""
    from ditree_gym import digests

    entry = digests.read_table()["plan:Narrow"]
    nx.set_kernel("compiled")
    nx.prepare_kernel()  # its warm-up products (once per process) are not the plan's
    kernel_calls.clear()
    fused_calls.clear()
    assert digests.make_plan("Narrow") == entry
    assert len(fused_calls) > 100 and kernel_calls == []
    fused = len(fused_calls)
    one = len(kernel_calls)
    real = nx.single_threaded
    monkeypatch.setattr(nx, "single_threaded", lambda threads=1: real(2))
    assert digests.make_plan("Narrow") == entry
    # (fewer products the second time: the sampler's cache already holds the maps)
    assert len(kernel_calls) > one + 100 and set(kernel_calls[one:]) == {2} and len(fused_calls) == fused


# ----- the fused layers of the portable flow network --------------------------------------------------
# The fused functions make ordinary rounded float64 operations (unlike the exact product), so these tests
# compare them with numerics' numpy functions on adversarial inputs, bit for bit, check that their machine
# code has no FMA, and replan a digest through them.

@pytest.fixture
def fused_calls(monkeypatch):
    """Counts the fused layers that ran (:func:`ditree_gym._kernel.fused_linear` calls)."""
    kern = nx._compiled()
    calls = []
    real = kern.fused_linear

    def counted(*args):
        calls.append(len(args[0]))
        return real(*args)

    monkeypatch.setattr(kern, "fused_linear", counted)
    before = nx.kernel(), nx.kernel_threads()
    yield calls
    nx.set_kernel(before[0])
    nx.set_kernel_threads(before[1])


def _elementwise_inputs() -> np.ndarray:
    """About 3.6 million float64: every scale from subnormal to 1e308, both signs, signed zeros and infinities,
    the clip at +-708 and its neighbours, and the ties of exp's reduction (x log2(e) at a half-integer, where
    the rint of k rounds to even) with their neighbouring floats."""
    rng = np.random.default_rng(311)

    def neighbours(x, n=8):
        out, up, down = [x], x, x
        for _ in range(n):
            up, down = np.nextafter(up, np.inf), np.nextafter(down, -np.inf)
            out += [up, down]
        return out

    parts = [rng.standard_normal(10 ** 6) * 3, rng.uniform(-760, 760, 10 ** 6),
             rng.standard_normal(4 * 10 ** 5) * 10.0 ** rng.integers(-320, 300, 4 * 10 ** 5),
             rng.integers(0, 2 ** 63, 4 * 10 ** 5, dtype=np.uint64).view(np.float64),  # any bit pattern
             np.array([0.0, np.inf, 5e-324, 2.2250738585072014e-308, 1e308])]
    parts += neighbours((np.arange(-1030, 1030) + 0.5) * np.log(2.0))
    parts += neighbours(np.array([708.0, 709.78, 745.1, 36.7, 1e-9]), 50)
    x = np.concatenate(parts)
    x = x[~np.isnan(x)]
    return np.concatenate([x, -x])


def test_the_fused_exp_and_silu_give_numpys_bits():
    kern = nx._compiled()
    x = _elementwise_inputs()
    assert x.size > 3 * 10 ** 6
    with np.errstate(all="ignore"):
        ref_exp, ref_silu = nx.exp(x), nx.silu(x)
    got = np.empty_like(x)
    kern.exp_into(x, got)
    np.testing.assert_array_equal(_bits(got), _bits(ref_exp))
    kern.silu_into(x, got)
    np.testing.assert_array_equal(_bits(got), _bits(ref_silu))
    assert np.signbit(got[x == 0]).sum() == (x == 0).sum() // 2  # silu(-0) = -0, silu(+0) = +0: both seen
    # in place, as the map encoder calls it
    y = x.copy()
    kern.silu_into(y, y)
    np.testing.assert_array_equal(_bits(y), _bits(ref_silu))
    nan = np.array([np.nan, -np.nan])
    kern.exp_into(nan, got[:2])
    assert np.isnan(got[:2]).all()


def _linear_cases():
    """(name, x, ExactLinear): the product's cases of :func:`_cases` (at the 2^53 bound, zeros and -0, tiny and
    huge rows, 30-bit weights kept in float64) as layers with and without a bias, and the network's shapes."""
    rng = np.random.default_rng(17)
    for name, x, weights, bits in _cases():
        if len(x) > nx.COMPILED_MAX_ROWS:
            continue
        layer = nx.ExactLinear(weights.T, rng.standard_normal(weights.shape[1]))
        if bits != nx.W_BITS:
            layer.w = nx.QuantizedWeights(weights, w_bits=bits)
        yield name, x, layer
        yield name + ", no bias", x, nx.ExactLinear(weights.T, None)
    zero_bias = nx.ExactLinear(rng.standard_normal((20, 30)), np.zeros(20))
    x = rng.standard_normal((3, 30))
    x[1] = -0.0  # -0 rows give -0 outputs, which the +0 bias turns +0
    yield "zero bias", x, zero_bias
    yield "zero weights", rng.standard_normal((2, 30)), nx.ExactLinear(np.zeros((20, 30)), rng.standard_normal(20))
    for k, n in ((384, 384), (256, 3072), (512, 384), (384, 512)):
        layer = nx.ExactLinear(rng.standard_normal((n, k)) * 0.05, rng.standard_normal(n) * 0.1)
        for b in (1, 2, 3, 4, 5, 16):
            yield f"{k} x {n}, batch {b}", rng.standard_normal((b, k)) * 2.0, layer


@pytest.mark.parametrize("case", list(_linear_cases()), ids=lambda c: c[0])
def test_a_fused_linear_layer_gives_numpys_bits(case, fused_calls):
    _, x, layer = case
    kern = nx._compiled()
    nx.set_kernel("numpy")
    y = layer(x)
    ref = {kern.PLAIN: y, kern.SILU: nx.silu(y)}
    res0 = np.random.default_rng(1).standard_normal(y.shape)
    res0[0, : y.shape[1] // 2] = -y[0, : y.shape[1] // 2]  # exact cancellation to +0 in the residual add
    ref[kern.RESIDUAL] = res0 + y
    nx.set_kernel("compiled")
    for mode, want in ref.items():
        res = res0.copy() if mode == kern.RESIDUAL else None
        got = kern.linear(x, layer, mode, res)
        assert got.shape == want.shape
        np.testing.assert_array_equal(_bits(got), _bits(want), err_msg=f"mode {mode}")
        if res is not None:
            assert got is res  # added in place
    # a row's result does not depend on the rows beside it (the one-row form of exact_matmul is another code path)
    rows = np.concatenate([kern.linear(x[i:i + 1], layer) for i in range(len(x))])
    np.testing.assert_array_equal(_bits(rows), _bits(y))
    assert fused_calls == [len(x)] * 3 + [1] * len(x)


def test_a_fused_linear_layer_refuses_what_exact_matmul_refuses():
    kern = nx._compiled()
    layer = nx.ExactLinear(np.ones((4, 6)), None)
    for bad in (np.nan, np.inf, -np.inf):
        x = np.ones((3, 6))
        x[2, 4] = bad
        with pytest.raises(ValueError, match="exact_matmul: the input holds NaN or inf"):
            layer(x)
        with pytest.raises(ValueError, match="exact_matmul: the input holds NaN or inf"):
            kern.linear(x, layer)


def _norm_inputs():
    """(name, h (B, W), films (B, 2 W)): the network's width and others (odd, a power of two, one), constant rows
    (zero variance), -0.0, huge rows whose squares overflow, tiny ones whose squares underflow."""
    rng = np.random.default_rng(23)
    for w in (384, 1, 3, 100, 512, 513):
        yield f"width {w}", rng.standard_normal((16, w)) * 3 + 1, rng.standard_normal((16, 2 * w))
    h = rng.standard_normal((8, 384))
    h[0] = 2.5
    h[1] = -0.0
    h[2, ::2] = -0.0
    h[3] *= 1e160
    h[4] *= 1e-170
    h[5] = np.where(h[5] > 0, 1e300, -1e300)
    h[6, :3] = 0.0
    films = rng.standard_normal((8, 768))
    films[7, :384] = -1.0  # 1 + scale = 0: the FiLM multiplies by zero (signed zeros)
    films[6] = -0.0
    yield "adversarial", h, films
    yield "one row", rng.standard_normal((1, 384)), rng.standard_normal((1, 768))


@pytest.mark.parametrize("case", list(_norm_inputs()), ids=lambda c: c[0])
def test_the_fused_layer_norm_film_and_affine_give_numpys_bits(case):
    _, h, films = case
    kern = nx._compiled()
    w = h.shape[1]
    with np.errstate(all="ignore"):
        y = nx.layer_norm(h)
        y *= 1.0 + films[:, :w]
        y += films[:, w:]
        for silu in (False, True):
            got = kern.fused_norm(h, films, films, 0, w, True, True, silu, 1e-5)
            np.testing.assert_array_equal(_bits(got), _bits(nx.silu(y) if silu else y), err_msg=f"FiLM, silu {silu}")
        scale, shift = films[0, :w].copy(), films[0, w:].copy()
        a = nx.layer_norm(h)
        a *= scale
        a += shift
    got = kern.fused_norm(h, scale[None], shift[None], 0, 0, False, False, False, 1e-5)
    np.testing.assert_array_equal(_bits(got), _bits(a), err_msg="affine")


def test_the_fused_layers_machine_code_has_no_fma():
    """Without fast-math LLVM must not contract ``a * b + c`` into one FMA (a different rounding). Compiled
    afresh here (cached code cannot be inspected), for this machine's CPU; a fast-math function beside them
    shows that the check finds an FMA where the CPU has one and the compiler may use it."""
    import re

    import llvmlite.binding as llvm
    import numba

    kern = nx._compiled()
    fma = re.compile(r"\bv?f(?:n)?m(?:add|sub)\w*")
    layer = nx.ExactLinear(np.ones((8, 8)), np.zeros(8))
    x, one = np.ones((2, 8)), np.ones(8)
    w = layer.w
    calls = {"fused_linear": (x, w.compact, w.colsum, w.bits, layer.b, True, kern.SILU, kern._NO_ROWS),
             "fused_norm": (x, x, x, 0, 0, True, True, True, 1e-5), "silu_into": (one, one.copy()),
             "exp_into": (one, one.copy())}
    for name, args in calls.items():
        fresh = numba.njit(nogil=True, boundscheck=False)(getattr(kern, name).py_func)
        fresh(*args)
        asm = fresh.inspect_asm(fresh.signatures[0])
        assert len(re.findall(r"\bv?mul[sp]d\b", asm)) >= 4, name  # the arithmetic is there to be checked
        assert not fma.findall(asm), (name, sorted(set(fma.findall(asm))))

    def fused_by_fast_math(a, b, c):
        for i in range(a.shape[0]):
            c[i] = a[i] * b[i] + c[i]

    control = numba.njit(fastmath=True)(fused_by_fast_math)
    control(one, one, one.copy())
    if llvm.get_host_cpu_features().get("fma", False):
        assert fma.findall(control.inspect_asm(control.signatures[0]))


def _sample_both(sampler, b: int, steps: int, seed: int, rs: float = 1.0):
    rng = np.random.default_rng(seed)
    cfg = sampler.net.config
    cond = (rng.standard_normal((b, cfg["cond_dim"])) * 2).astype(np.float32)
    maps = (rng.random((b, cfg["map_size"], cfg["map_size"])) < 0.25).astype(np.float32)
    warm = None if rs == 1.0 else np.clip(rng.standard_normal((b, sampler.chunk, cfg["action_dim"])) * 0.4, -1, 1)
    out = {}
    for kernel in ("numpy", "compiled"):
        nx.set_kernel(kernel)
        sampler.portable_net._map_cache.clear()  # the map encoder runs on each path
        out[kernel] = sampler.sample(cond, maps, np.random.default_rng(seed + 1), warm_start=warm, rs=rs, steps=steps)
    return out["numpy"], out["compiled"]


@pytest.fixture(scope="module")
def portable_sampler():
    from ditree_gym.sampler.sampler import FlowSampler

    return FlowSampler.load(numerics="portable")


@pytest.mark.parametrize("b, steps, rs", [(1, 1, 1.0), (1, 2, 1.0), (16, 1, 1.0), (16, 2, 1.0), (5, 2, 0.5)])
def test_the_sampler_on_the_fused_layers_gives_numpys_bits(portable_sampler, b, steps, rs, fused_calls):
    for seed in range(3):
        ref, got = _sample_both(portable_sampler, b, steps, seed, rs)
        np.testing.assert_array_equal(_bits(got), _bits(ref), err_msg=f"seed {seed}")
    from ditree_gym.sampler.sampler import _euler_schedule

    # per call: 2 conditioning layers, the second map convolution (100 patch rows a map) where it is fused,
    # the map layer, then per Euler step 2 embedding layers, input, films, 2 per block, output
    conv = [100 * b] if 100 * b <= nx.FUSED_CONV_MAX_ROWS else []
    per_step = 5 + 2 * len(portable_sampler.portable_net.blocks)
    assert fused_calls == ([b, b] + conv + [b] + [b] * per_step * len(_euler_schedule(rs, steps))) * 3


def test_the_compiled_map_lookup_and_pooling_give_numpys_bits(portable_sampler, fused_calls):
    """The first convolution's table lookup and pooling, compiled, on binary maps (empty, full, random, a lone
    cell at each border); a map that is not binary, and a table holding -0.0 (whose maxima could depend on
    the order of comparison), take the numpy code."""
    from ditree_gym.sampler import portable

    net = portable_sampler.portable_net
    kern = nx._compiled()
    rng = np.random.default_rng(8)
    maps = (rng.random((12, 20, 20)) < np.linspace(0, 1, 12)[:, None, None]).astype(np.float64)
    maps[0], maps[1] = 0.0, 1.0
    for i, (y, x) in enumerate(((0, 0), (0, 19), (19, 0), (19, 19), (0, 7), (11, 19))):
        maps[6 + i] = 0.0
        maps[6 + i, y, x] = 1.0
    want = portable._maxpool2(net._conv1_silu(maps))
    got = kern.binary_conv_pool(maps, net._conv1_lookup())
    np.testing.assert_array_equal(_bits(got), _bits(want))
    committed = net._conv1_lookup()
    assert not np.signbit(committed[committed == 0]).any()  # the committed network's table takes the compiled path
    # any table, repeated values included, not only the network's
    table = rng.standard_normal((512, 5))
    table[::3, 1] = 0.0
    table[1::3, 2] = 1.5
    p = np.pad(maps.astype(np.int64), ((0, 0), (1, 1), (1, 1)))
    code = sum(p[:, dy:dy + 20, dx:dx + 20] << (3 * dy + dx) for dy in range(3) for dx in range(3))
    np.testing.assert_array_equal(_bits(kern.binary_conv_pool(maps, table)), _bits(portable._maxpool2(table[code])))
    half = maps.copy()
    half[3, 4, 4] = 0.5
    assert kern.binary_conv_pool(half, table) is None
    nx.set_kernel("compiled")
    np.testing.assert_array_equal(_bits(net._encode_maps(half[2:4])), _bits(_encode_numpy(net, half[2:4])))
    before = net._conv1_table, net._table_poolable
    try:
        net._conv1_table, net._table_poolable = net._conv1_table.copy(), None
        net._conv1_table[7, 0] = -0.0
        np.testing.assert_array_equal(_bits(net._encode_maps(maps[:2])), _bits(_encode_numpy(net, maps[:2])))
        assert net._table_poolable is False
    finally:
        net._conv1_table, net._table_poolable = before


def _encode_numpy(net, maps):
    before = nx.set_kernel("numpy")
    try:
        return net._encode_maps(maps)
    finally:
        nx.set_kernel(before)


def test_the_sampler_on_maps_that_are_not_binary_gives_numpys_bits(portable_sampler, fused_calls):
    rng = np.random.default_rng(12)
    cfg = portable_sampler.net.config
    cond = rng.standard_normal((3, cfg["cond_dim"])).astype(np.float32)
    maps = rng.random((3, cfg["map_size"], cfg["map_size"])).astype(np.float32)
    out = {}
    for kernel in ("numpy", "compiled"):
        nx.set_kernel(kernel)
        portable_sampler.portable_net._map_cache.clear()
        out[kernel] = portable_sampler.sample(cond, maps, np.random.default_rng(2), steps=2)
    np.testing.assert_array_equal(_bits(out["compiled"]), _bits(out["numpy"]))
    assert fused_calls


def test_the_fused_layers_stand_aside_where_they_do_not_apply(portable_sampler, fused_calls):
    """Above ``COMPILED_MAX_ROWS`` rows, on two threads and on the numpy kernel the numpy code runs (and agrees)."""
    ref, got = _sample_both(portable_sampler, nx.COMPILED_MAX_ROWS + 1, 1, 4)
    np.testing.assert_array_equal(_bits(got), _bits(ref))
    nx.set_kernel_threads(2)
    ref, got = _sample_both(portable_sampler, 2, 1, 4)
    np.testing.assert_array_equal(_bits(got), _bits(ref))
    assert fused_calls == []
    nx.set_kernel_threads(1)
    _sample_both(portable_sampler, 2, 1, 4)
    assert fused_calls  # and the same call on one thread does use them


_FUSED_ISA_SCRIPT = """
import hashlib, sys
import numpy as np
sys.path.insert(0, {tests!r})
from test_kernel import _elementwise_inputs, _linear_cases, _norm_inputs
from ditree_gym import numerics as nx
from ditree_gym.sampler.sampler import FlowSampler
nx.set_kernel({kernel!r})
h = hashlib.sha256()
x = _elementwise_inputs()[::7]
with np.errstate(all="ignore"):
    if nx.kernel() == "compiled":
        kern = nx._compiled()
        out = np.empty_like(x)
        kern.exp_into(x, out)
        h.update(out.view(np.uint64).tobytes())
        kern.silu_into(x, out)
        h.update(out.view(np.uint64).tobytes())
        for name, x, layer in _linear_cases():
            h.update(kern.linear(x, layer, kern.SILU).view(np.uint64).tobytes())
        for name, x, films in _norm_inputs():
            h.update(kern.fused_norm(x, films, films, 0, x.shape[1], True, True, True, 1e-5).view(np.uint64).tobytes())
    else:
        h.update(nx.exp(x).view(np.uint64).tobytes())
        h.update(nx.silu(x).view(np.uint64).tobytes())
        for name, x, layer in _linear_cases():
            h.update(nx.silu(layer(x)).view(np.uint64).tobytes())
        for name, x, films in _norm_inputs():
            w = x.shape[1]
            y = nx.layer_norm(x) * (1.0 + films[:, :w]) + films[:, w:]
            h.update(nx.silu(y).view(np.uint64).tobytes())
s = FlowSampler.load(numerics="portable")
rng = np.random.default_rng(5)
for b in (1, 16):
    cond = rng.standard_normal((b, s.net.config["cond_dim"])).astype(np.float32)
    maps = (rng.random((b, 20, 20)) < 0.2).astype(np.float32)
    h.update(s.sample(cond, maps, np.random.default_rng(b), steps=2).view(np.uint64).tobytes())
print(nx.kernel(), h.hexdigest())
"""


def test_the_fused_layers_compiled_for_a_baseline_x86_64_give_the_same_bits(tmp_path):
    """The fused layers built for numba's generic CPU (no AVX, no FMA; libm's rint where SSE4.1's is missing),
    in a fresh cache, give the numpy path's bits on the elementwise, layer and norm cases and two sampler calls."""
    generic = _run_script(_FUSED_ISA_SCRIPT, "compiled",
                          {"NUMBA_CPU_NAME": "generic", "NUMBA_CACHE_DIR": str(tmp_path)}, 900)
    assert generic[0] == "compiled" and any(tmp_path.rglob("*.fused_linear-*.nbi"))
    assert generic[1] == _run_script(_FUSED_ISA_SCRIPT, "numpy", {}, 900)[1]
