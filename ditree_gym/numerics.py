"""Portable arithmetic: the same bits on every IEEE-754 machine, whatever its vector units or BLAS.

Why this exists. A search amplifies the last bit: two machines whose float kernels differ by one
ulp in one activation grow different trees from the same seed. Replays of saved actions agree
across the machines we tried (MuJoCo's integrator is C, calling glibc's libm, which takes the
same code path on every FMA-capable x86-64), but torch's float32 kernels, OpenBLAS's matrix
products and numpy's vectorised transcendental functions all follow the CPU (AVX2 vs AVX-512 code
paths, FMA or not, the summation order a kernel picks). Measured: the same code, seed and MuJoCo
replanned on another x86-64 machine gave other trajectories, and ``ATEN_CPU_CAPABILITY=default``
alone changed a run's trajectory here.

What is portable. IEEE-754 makes every *elementwise* ``+ - * /`` and ``sqrt`` correctly rounded,
so a numpy expression built from them, one ufunc at a time (numpy never fuses two ufuncs into an
FMA), gives the same bits everywhere. What is not: reductions and matrix products, whose order
(and FMA use) the kernel chooses, and ``exp``/``tanh``/``sin``/``cos``/``arctan2``, which numpy and
libm implement differently per instruction set. This module replaces each of those:

* :func:`exact_matmul`: a matrix product made *exact*, so that order cannot matter. The weights
  are rounded once to integers times a power of two (``W_BITS`` significant bits), each input row
  to integers times a power of two chosen for that row so that every partial sum is an integer below
  2^53; a float64 BLAS product of such integers is exact on any kernel, in any order, on any
  number of threads. The only rounding is the quantisation itself, which is elementwise.
* :func:`tree_sum`: a sum in a fixed pairwise order, from elementwise additions.
* :func:`exp`, :func:`tanh`, :func:`sigmoid`, :func:`silu`, :func:`sin_cos`: range reduction and
  polynomials written with elementwise operations only (accurate to a few ulp of float64, far
  below the float32 the models were trained in; what matters is that they are the same everywhere).

Cost and limits: see ``docs/reproduction.md`` ("Across machines"). Randomness comes from numpy's
``Generator`` (integer arithmetic, portable); its float32 normal sampler calls libm's ``expf`` /
``log1pf`` in the ziggurat's rare wedge and tail paths, which glibc computes in double and rounds,
so two machines could differ there only when a double result falls within an ulp of a float32
rounding boundary.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import math
import os
import platform
import sys

import numpy as np

#: Numerics revision: part of the identity of every result made with the portable path. Raise it
#: whenever an operation here changes its bits.
PORTABLE_REVISION = 1

#: Significant bits kept of each weight matrix (relative to its largest entry). 20 bits is a
#: relative rounding of 1e-6, beneath float32 training noise; it leaves 33 of float64's 53 bits
#: for the inputs and the accumulation of up to a few thousand terms.
W_BITS = 20

#: Most fractional bits an input is quantised to (2^-30 ~ 1e-9 absolute); fewer when its range
#: would let a partial sum reach 2^53 (:func:`exact_matmul` chooses per row).
MAX_INPUT_BITS = 30

_TWO53 = 2.0 ** 53

#: How a learned network is evaluated: ``"portable"`` (this module: the same bits everywhere) or
#: ``"torch"`` (its float32 torch form, whose kernels follow the CPU). The sampler and the expert
#: both take one of these.
NUMERICS = ("portable", "torch")


def check_numerics(numerics, choices: tuple = NUMERICS) -> str:
    """``numerics`` when it is one of ``choices`` (default :data:`NUMERICS`), else a ValueError naming them."""
    if numerics not in choices:
        raise ValueError(f"numerics must be one of {', '.join(map(repr, choices))}, got {numerics!r}")
    return numerics


# ----- the kernel of the integer product ----------------------------------------------------------
#: How :func:`exact_matmul` multiplies its quantised operands. ``"compiled"``: the fixed-order numba
#: kernel of :mod:`ditree_gym._kernel` (weights held as float32, half the bytes of float64; compiled
#: on first use and cached on disk) for products of up to :data:`COMPILED_MAX_ROWS` rows, splittable
#: across threads (:func:`set_kernel_threads`), numpy's for taller ones; and, on one thread, the
#: portable flow network's fused layers (a linear layer with its quantisation, bias and SiLU or residual
#: add, a layer norm with its FiLM, in one compiled call each: the same IEEE operations in the same
#: order as this module's numpy functions, so the same bits; see :mod:`ditree_gym.sampler.portable`).
#: ``"numpy"``: numpy's float64 ``@`` (OpenBLAS) and numpy's elementwise code. The two give the same
#: bits: the product of such integers is exact however it is computed. The default is ``"compiled"``
#: when numba is installed; the environment variable ``DITREE_GYM_KERNEL`` (read at import) or
#: :func:`set_kernel` choose.
KERNELS = ("numpy", "compiled")
KERNEL_ENV = "DITREE_GYM_KERNEL"

#: The compiled kernel takes products of at most this many rows; taller ones (the map encoder's
#: convolution of 100 patches per map, batches beyond the planner's 16) go to numpy's BLAS, whose
#: register-blocked kernels win there. Measured on the network's shapes, one thread, a shared AMD EPYC
#: (numpy / compiled time of the bare product, medians): 1.0-1.6 at 1 row, 1.0-2.4 at 4, 0.8-1.05 at
#: 16, 0.6-0.9 at 32-64, 0.5-0.7 at 400-1600. Both give the same bits, so this is about speed only.
COMPILED_MAX_ROWS = 16

#: The portable flow network's second map convolution (100 patch rows per map, 144 x 32 weights) runs
#: as one fused compiled layer (quantisation, product, bias and SiLU) up to this many rows, on numpy's
#: BLAS product beyond. Measured like COMPILED_MAX_ROWS (numpy product and SiLU / BLAS product and
#: compiled SiLU / fused, us): 292 / 217 / 163 at 100 rows, 422 / 389 / 401 at 400, 1479 / 1424 / 1680
#: at 1600. The same bits either way.
FUSED_CONV_MAX_ROWS = 400


def _check_kernel(name, where: str) -> str:
    if name not in KERNELS:
        raise ValueError(f"{where} must be one of {', '.join(map(repr, KERNELS))}, got {name!r}")
    if name == "compiled" and importlib.util.find_spec("numba") is None:
        raise ValueError(f"{where} {name!r} needs numba, which is not installed: `pip install numba`, "
                         "or choose 'numpy'")
    return name


def _default_kernel() -> str:
    name = os.environ.get(KERNEL_ENV)
    if name is None:
        return "compiled" if importlib.util.find_spec("numba") is not None else "numpy"
    return _check_kernel(name, f"the environment variable {KERNEL_ENV}")


_kernel_state = {"name": _default_kernel(), "threads": 1, "prepared": set()}  # prepared: thread counts loaded


def kernel() -> str:
    """The kernel :func:`exact_matmul` uses now (one of :data:`KERNELS`); results record it nowhere, as
    it cannot change a bit."""
    return _kernel_state["name"]


def set_kernel(name: str) -> str:
    """Make :func:`exact_matmul` use the kernel ``name`` (one of :data:`KERNELS`); returns the previous one."""
    before, _kernel_state["name"] = _kernel_state["name"], _check_kernel(name, "the kernel")
    return before


def kernel_threads() -> int:
    """How many threads the compiled kernel splits a product's columns across (1 unless set)."""
    return _kernel_state["threads"]


def set_kernel_threads(threads: int) -> int:
    """Split the compiled kernel's products across ``threads`` (>= 1; at most numba's pool, the machine's
    cores by default, are used); returns the previous count. Exact on any count, so only speed changes;
    :func:`single_threaded` sets it for a block. The numpy kernel's threads are OpenBLAS's."""
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise ValueError(f"threads must be an integer >= 1, got {threads!r}")
    before, _kernel_state["threads"] = _kernel_state["threads"], int(threads)
    return before


def _compiled():
    """:mod:`ditree_gym._kernel`, imported on first use: numba's import costs about half a CPU-second,
    and most users of this module (environments, torch numerics) never multiply."""
    global _kernel
    if _kernel is None:
        from ditree_gym import _kernel as module

        _kernel = module
    return _kernel


_kernel = None


def prepare_kernel() -> str:
    """Load the chosen kernel now (numba's import and the compiled code from its disk cache, about 1
    CPU-s; compiling on the very first use on a machine, 10-30 s): a timed run then does not pay it
    inside its first plan. The threaded kernel too when :func:`kernel_threads` is above 1 (not
    otherwise: its thread pool, once started, makes a later ``fork`` unsafe), and the flow network's fused
    layers (:mod:`ditree_gym._kernel`). Returns :func:`kernel`."""
    threads = _kernel_state["threads"]
    if _kernel_state["name"] == "compiled" and threads not in _kernel_state["prepared"]:
        # Once per thread count and process: every flow proposer asks (FlowProposer), and the loaded code stays.
        kern = _compiled()
        w = QuantizedWeights(np.ones((4, 2 * kern.CHUNK_ALIGN)))
        for rows in (1, 4):
            kern.product(np.ones((rows, 4)), w.compact, _kernel_state["threads"])
        x = np.ones((1, 4))
        kern.linear(x, ExactLinear(np.ones((4, 4)), np.zeros(4)), kern.SILU)
        kern.fused_norm(x, x, x, 0, 0, False, False, False, 1e-5)
        kern.silu_into(x[0], x[0])
        kern.binary_conv_pool(np.zeros((1, 2, 2)), np.zeros((512, 1)))
        _kernel_state["prepared"].add(threads)
    return _kernel_state["name"]


def _int_product(xq: np.ndarray, w: QuantizedWeights) -> np.ndarray:
    """``xq @ w.q`` for integer-valued ``xq`` (..., K) within :func:`exact_matmul`'s bound -> (..., N), on
    the chosen kernel."""
    if _kernel_state["name"] == "numpy" or xq.size > COMPILED_MAX_ROWS * xq.shape[-1]:
        return xq @ w.q
    kern = _kernel if _kernel is not None else _compiled()
    compact = w._compact if getattr(w, "_compact", None) is not None else w.compact
    if xq.ndim == 2 and xq.flags.c_contiguous:
        return kern.product(xq, compact, _kernel_state["threads"])
    rows = np.ascontiguousarray(xq.reshape(-1, xq.shape[-1]))
    return kern.product(rows, compact, _kernel_state["threads"]).reshape(xq.shape[:-1] + (w.shape[1],))


class QuantizedWeights:
    """A weight matrix ``W`` (K, N) stored as integers ``Wq`` times ``2^-bits``, ready for :func:`exact_matmul`.

    ``q``: ``Wq`` (K, N) as float64, read-only (assign a new array to change it). ``compact``: the
    same integers in the compiled kernel's storage (float32 when they fit, as the default 20-bit
    weights do), made from ``q`` on first use. ``colsum``: the largest column sum of ``|Wq|``, the
    bound that decides how finely an input may be quantised.
    """

    __slots__ = ("_q", "_compact", "bits", "colsum", "shape")

    def __init__(self, w: np.ndarray, w_bits: int = W_BITS):
        w = np.asarray(w, dtype=np.float64)
        if w.ndim != 2 or not np.all(np.isfinite(w)):
            raise ValueError(f"weights must be a finite (K, N) matrix, got shape {w.shape}")
        top = float(np.max(np.abs(w))) if w.size else 0.0
        # frexp gives top = m * 2^e with 0.5 <= m < 1, so |w| * 2^(w_bits - e) < 2^w_bits.
        e = int(np.frexp(top)[1]) if top > 0 else 0
        self.bits = int(w_bits - e)
        self.q = np.rint(np.ldexp(w, self.bits))
        self.colsum = float(np.max(np.sum(np.abs(self.q), axis=0))) if w.size else 0.0
        self.shape = w.shape

    @property
    def q(self) -> np.ndarray:
        return self._q

    @q.setter
    def q(self, value: np.ndarray) -> None:
        # Read-only, so that the compact copy made from it can never fall out of step.
        self._q = np.array(value, dtype=np.float64)
        self._q.flags.writeable = False
        self._compact = None

    @property
    def compact(self) -> np.ndarray:
        if getattr(self, "_compact", None) is None:
            from ditree_gym import _kernel

            self._compact = _kernel.compact(self._q)
        return self._compact


def _row_tops(x: np.ndarray, what: str):
    """The largest ``|entry|`` of each row of ``x`` (..., K) float64, which fixes that row's quantisation:
    a Python float for a single row (the planner's batch 1, scaled without array calls), else (..., 1).
    One reduction, into which NaN and inf propagate, is also the finiteness check: a ValueError naming
    ``what`` when the input holds either."""
    top = np.maximum.reduce(np.abs(x), axis=-1)
    if top.ndim == 0 or top.size == 1:
        t = float(top.reshape(-1)[0]) if top.size else 0.0
        if not math.isfinite(t):
            raise ValueError(f"{what}: the input holds NaN or inf")
        return t
    top = top[..., None]
    if not np.isfinite(top).all():
        raise ValueError(f"{what}: the input holds NaN or inf")
    return top


def exact_matmul(x: np.ndarray, w: QuantizedWeights) -> np.ndarray:
    """``x @ W`` for ``x`` (..., K), computed exactly on the quantised operands -> (..., N) float64.

    Each row of ``x`` is rounded to a multiple of ``2^-a`` with the largest ``a <= MAX_INPUT_BITS``
    for which ``max|row_q| * colsum(|W_q|) < 2^53``: then every product and every partial sum is an
    integer that float64 represents exactly, so the BLAS result does not depend on its order. ``a``
    depends only on that row's values, so a row's result is the same on every machine *and* in any
    batch: the sampler's answer to one query never depends on the other queries beside it (nor
    does a cached map encoding on the batch it was first computed in).

    Written for few numpy calls (a planner makes about 30 of these per sampler call, at batch 1 to
    16, where each call's fixed cost is comparable to the product): one reduction gives the row
    maxima and, through them, the NaN / inf check; scalings are in place. The operations on every
    element are those of the reference formulation (``tests/test_speed_equivalence.py`` pins it).
    """
    x = np.asarray(x, dtype=np.float64)
    if not x.shape[-1]:
        return np.zeros(x.shape[:-1] + (w.shape[1],))
    top = _row_tops(x, "exact_matmul")
    if isinstance(top, float):
        # One row (the planner's batch 1): the scaling in Python floats, the same IEEE operations
        # as the array form below (a product, a division, frexp's exponent), without array calls.
        a = MAX_INPUT_BITS
        if w.colsum > 0 and top > 0:
            a = min(a, math.frexp(_TWO53 / (top * w.colsum))[1] - 2)
        xq = x * math.ldexp(1.0, a)
        np.rint(xq, out=xq)
        y = _int_product(xq, w)
        y *= math.ldexp(1.0, -(a + w.bits))
        return y
    if w.colsum > 0:
        # Largest a with 2^a * top * colsum < 2^53 (rounding may add half a unit per entry: keep a
        # bit spare). An all-zero row takes a = MAX_INPUT_BITS, as any a gives it the same zeros.
        denom = top * w.colsum
        busy = denom > 0
        idle = not busy.all()
        if idle:
            denom[~busy] = 1.0
        a = np.frexp(_TWO53 / denom)[1].astype(np.int64)
        a -= 2
        np.minimum(a, MAX_INPUT_BITS, out=a)
        if idle:
            a[~busy] = MAX_INPUT_BITS
    else:
        a = np.full(top.shape, MAX_INPUT_BITS, dtype=np.int64)
    # Powers of two built from their exponent bits: exact scalings (|a| and |a + bits| stay far
    # inside the normal range), cheaper than ldexp.
    xq = x * ((a + 1023) << 52).view(np.float64)
    np.rint(xq, out=xq)
    y = _int_product(xq, w)
    y *= ((1023 - w.bits - a) << 52).view(np.float64)
    return y


class _Linear:
    """``y = x @ W + b`` with a subclass's exact product; ``weight`` in torch's (N, K) layout, ``bias`` (N,) or None."""

    __slots__ = ("w", "b")
    _weights: type  # the quantised form of W the product takes
    _product = None  # (x (B, K), weights) -> (B, N) float64

    def __init__(self, weight: np.ndarray, bias: np.ndarray | None):
        self.w = self._weights(np.asarray(weight, dtype=np.float64).T)
        self.b = None if bias is None else np.asarray(bias, dtype=np.float64)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        y = type(self)._product(x, self.w)
        if self.b is not None:
            y += self.b  # in place: y + b, elementwise, the same bits
        return y


class ExactLinear(_Linear):
    """``y = x @ W + b`` with :func:`exact_matmul` (numerics ``"portable"``); ``weight`` in torch's (N, K)
    layout, ``bias`` (N,) or None."""

    __slots__ = ()
    _weights = QuantizedWeights
    _product = staticmethod(exact_matmul)


def tree_sum(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """Sum along ``axis`` in a fixed pairwise order (zero-padded to a power of two), elementwise adds only."""
    x = np.asarray(x, dtype=np.float64)
    if axis not in (-1, x.ndim - 1):
        x = np.moveaxis(x, axis, -1)
    n = x.shape[-1]
    if n == 0:
        return np.zeros(x.shape[:-1])
    width = 1 << (n - 1).bit_length()
    # One scratch buffer, halved in place level by level: the additions (and the +0.0 padding) of
    # the reference form, without an array per level.
    buf = np.zeros(x.shape[:-1] + (width,))
    buf[..., :n] = x
    while width > 1:
        width //= 2
        np.add(buf[..., :width], buf[..., width : 2 * width], out=buf[..., :width])
    return buf[..., 0]


def layer_norm(x: np.ndarray, eps: float = 1e-5) -> np.ndarray:
    """``(x - mean) / sqrt(var + eps)`` over the last axis (biased variance, as torch's LayerNorm)."""
    n = x.shape[-1]
    mean = tree_sum(x)
    mean /= n
    d = x - mean[..., None]
    var = tree_sum(d * d)
    var /= n
    var += eps
    np.sqrt(var, out=var)
    d /= var[..., None]
    return d


# ----- elementary functions ------------------------------------------------------------------------
# Cody-Waite constants: LN2_HI has trailing zero bits, so k * LN2_HI is exact for |k| < 2^11.
_LOG2E = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
# exp(r) on |r| <= ln(2)/2 by its Taylor series to r^10 (truncation below 3e-13 relative: the
# networks were trained in float32, whose rounding is 6e-8; more terms would only cost time).
_EXP_COEF = [1.0 / float(np.prod(np.arange(1, k + 1), dtype=np.float64)) for k in range(11)]


def exp(x: np.ndarray) -> np.ndarray:
    """``e^x`` elementwise (arguments clipped to [-708, 708])."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 0:
        return exp(x.reshape(1)).reshape(())
    x = np.maximum(x, -708.0)  # np.clip's values (NaN kept), without its Python-level wrapper
    np.minimum(x, 708.0, out=x)
    k = np.rint(x * _LOG2E)
    t = k * _LN2_HI
    r = np.subtract(x, t, out=x)  # x is this function's own copy
    np.multiply(k, _LN2_LO, out=t)
    r -= t
    # Horner from the top coefficient, in place: p = c10; p = p * r + c for c = c9 .. c0.
    p = r * _EXP_COEF[-1]
    p += _EXP_COEF[-2]
    for c in reversed(_EXP_COEF[:-2]):
        p *= r
        p += c
    # p * 2^k with 2^k built from its exponent bits: exact (p in [0.7, 1.5], |k| <= 1021, so no
    # overflow or subnormal), the same bits as np.ldexp at a tenth of its cost.
    ki = k.astype(np.int64)
    ki += 1023
    ki <<= 52
    p *= ki.view(np.float64)
    return p


def sigmoid(x: np.ndarray) -> np.ndarray:
    """``1 / (1 + e^-x)`` elementwise."""
    e = exp(np.negative(np.asarray(x, dtype=np.float64)))
    e += 1.0
    return np.divide(1.0, e, out=e)


def silu(x: np.ndarray) -> np.ndarray:
    """``x * sigmoid(x)`` elementwise (torch's SiLU)."""
    x = np.asarray(x, dtype=np.float64)
    s = sigmoid(x)
    return np.multiply(x, s, out=s)


def tanh(x: np.ndarray) -> np.ndarray:
    """``tanh(x)`` elementwise: ``sign(x) (1 - e^-2|x|) / (1 + e^-2|x|)``, with ``-expm1`` near 0 by its series."""
    x = np.asarray(x, dtype=np.float64)
    a = np.abs(x)
    e = exp(-2.0 * a)
    big = (1.0 - e) / (1.0 + e)
    # Near 0, 1 - e cancels: tanh(a) = a - a^3/3 + 2a^5/15 - 17a^7/315 + 62a^9/2835 (|a| < 0.05: error < 1e-17).
    a2 = a * a
    small = a * (1.0 + a2 * (-1.0 / 3 + a2 * (2.0 / 15 + a2 * (-17.0 / 315 + a2 * (62.0 / 2835)))))
    return np.where(x < 0, -1.0, 1.0) * np.where(a < 0.05, small, big)


# sin / cos: x = n (pi/2) + r by three-part Cody-Waite reduction (fdlibm's constants), then the
# Taylor series on |r| <= pi/4 (truncation below 1e-16). Exact enough for |x| up to about 1e5.
_2_OVER_PI = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e+00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624871116645580e-21
_SIN_COEF = [(-1.0) ** k / float(np.prod(np.arange(1, 2 * k + 2), dtype=np.float64)) for k in range(10)]
_COS_COEF = [(-1.0) ** k / float(np.prod(np.arange(1, 2 * k + 1), dtype=np.float64)) for k in range(10)]


def sin_cos(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(sin x, cos x)`` elementwise for |x| <= 1e5."""
    x = np.asarray(x, dtype=np.float64)
    if x.size and float(np.max(np.abs(x))) > 1e5:
        raise ValueError("sin_cos: arguments beyond 1e5 rad are not reduced accurately here")
    n = np.rint(x * _2_OVER_PI)
    r = ((x - n * _PIO2_1) - n * _PIO2_2) - n * _PIO2_3
    r2 = r * r
    s = np.full_like(r, _SIN_COEF[-1])
    for c in reversed(_SIN_COEF[:-1]):
        s = s * r2 + c
    s = s * r
    c_ = np.full_like(r, _COS_COEF[-1])
    for c in reversed(_COS_COEF[:-1]):
        c_ = c_ * r2 + c
    q = np.mod(n, 4.0)
    sin = np.where(q == 0, s, np.where(q == 1, c_, np.where(q == 2, -s, -c_)))
    cos = np.where(q == 0, c_, np.where(q == 1, -s, np.where(q == 2, -c_, s)))
    return sin, cos


def heading(quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(cos yaw, sin yaw)`` of MuJoCo quaternions (..., 4) (w, x, y, z) without any trigonometry.

    The yaw of ``atan2(2(wz + xy), 1 - 2(y^2 + z^2))`` has its cosine and sine as that pair divided
    by its norm: two products, a square root and a division, all correctly rounded.
    """
    q = np.asarray(quat, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    sy = 2.0 * (w * z + x * y)
    cy = 1.0 - 2.0 * (y * y + z * z)
    r = np.sqrt(sy * sy + cy * cy)
    ok = r > 0
    safe = np.where(ok, r, 1.0)
    return np.where(ok, cy / safe, 1.0), np.where(ok, sy / safe, 0.0)


def half_angle(cos: np.ndarray, sin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(cos(t/2), sin(t/2))`` from ``(cos t, sin t)`` with t in (-pi, pi]: half-angle formulas, no trigonometry."""
    cos, sin = np.asarray(cos, dtype=np.float64), np.asarray(sin, dtype=np.float64)
    ch = np.sqrt(np.maximum(0.0, (1.0 + cos) * 0.5))
    # sin(t/2) = sin t / (2 cos(t/2)) where cos(t/2) is not small; near t = pi, sqrt((1 - cos) / 2) with sin's sign.
    far = ch > 0.5
    sh = np.where(far, sin / (2.0 * np.where(far, ch, 1.0)),
                  np.where(sin < 0, -1.0, 1.0) * np.sqrt(np.maximum(0.0, (1.0 - cos) * 0.5)))
    return ch, sh


@functools.lru_cache(maxsize=1)
def platform_record() -> dict:
    """The machine a result was made on: CPU model, architecture, C library (whose libm MuJoCo
    calls), numpy's vector extensions, and the versions of the numeric libraries. Recorded with
    every plan (``params["platform"]``), never part of its identity: what it explains is why a
    non-portable run may differ elsewhere."""
    import mujoco

    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features
        simd = [k for k, v in features.items() if v and k.startswith(("AVX", "FMA", "X86_V"))]
    except ImportError:  # numpy < 2
        simd = []
    return {"cpu": cpu, "machine": platform.machine(), "system": platform.system(),
            "libc": " ".join(platform.libc_ver()).strip(), "python": platform.python_version(), "numpy": np.__version__,
            "numpy_simd": simd, "mujoco": mujoco.__version__}


@contextlib.contextmanager
def single_threaded(threads: int = 1):
    """Run the block with ``threads`` BLAS threads, ``threads`` threads of the compiled product kernel
    (:func:`set_kernel_threads`) and, when torch is loaded, ``threads`` torch threads; the caller's
    settings are restored afterwards.

    Why: a plan makes thousands of small products (batch 16). On two threads of a machine with
    other work, each waits for the other core (measured: a 16 x 384 x 384 product 0.24 ms on one
    OpenBLAS thread, 2.8 ms on two beside a busy core; torch's proposer 25x slower). Portable
    numerics give the same bits on any thread count, so this is about speed only; torch numerics
    also change their bits with the thread count, which this fixes for them.
    """
    from threadpoolctl import threadpool_limits

    torch = sys.modules.get("torch")
    before = torch.get_num_threads() if torch is not None else None
    kernel_before = set_kernel_threads(threads)
    try:
        with threadpool_limits(limits=threads, user_api="blas"):
            if torch is not None:
                torch.set_num_threads(threads)
            try:
                yield
            finally:
                if torch is not None:
                    torch.set_num_threads(before)
    finally:
        set_kernel_threads(kernel_before)


# ----- exact float32 products: the "portable-f32" numerics of the flow sampler ------------------------
# The same argument as exact_matmul's with float32's 24 bits instead of float64's 53: if every
# operand is an integer and every partial sum stays at or below 2^24 in magnitude, a float32 BLAS
# product is exact in any order, with FMA or not, on any kernel and thread count. Half the bytes of
# a float64 weight and float32 BLAS (twice the lanes per vector): a memory-bound batch-1 product
# costs about half. The price is precision: few bits per weight and per input (see F32_W_BITS).

#: Name of these numerics for :class:`~ditree_gym.sampler.sampler.FlowSampler` (beside
#: :data:`NUMERICS`, which the expert shares and which does not offer them).
F32_NUMERICS = "portable-f32"

#: Revision of the float32 numerics, recorded as ``portable-f32-<revision>``: raise it whenever an
#: operation of this section (or the network's use of it) changes its bits.
F32_REVISION = 1

#: Significant bits of each weight *column* (|q| <= 2^F32_W_BITS - 1, scaled per output). The
#: inputs then get what is left of 2^24: about 24 - F32_W_BITS - log2(K / 4) bits per row (10 for
#: the 384-wide blocks at 8). Measured on 512 recorded planner queries (one Euler step, every
#: layer in float32, chunk torques against the float32 torch network): 6 / 7 / 8 / 9 / 10 / 11 bits
#: gave an RMS error of 4.8 / 2.4 / 1.8 / 3.0 / 5.8 / 11.8 e-3 (max 3.2 / 1.5 / 1.1 / 2.1 / 3.6 / 6.9 e-2):
#: below 8 the weights are too coarse, above it the inputs. (The float64 portable path: RMS 8e-7.)
F32_W_BITS = 8

_TWO24 = 2.0 ** 24
_R_FLOOR = 2.0 ** -1000


class F32Weights:
    """A weight matrix ``W`` (K, N) as float32 integers ``q`` (K, N) times a float64 scale per column (N,).

    ``limit``: the largest input magnitude (in integer units) for which no partial sum of any column
    can pass 2^24: ``floor(2^24 / max_n sum_k |q[k, n]|)``.
    """

    __slots__ = ("q", "scale", "limit", "shape")

    def __init__(self, w: np.ndarray, w_bits: int = F32_W_BITS):
        w = np.asarray(w, dtype=np.float64)
        if w.ndim != 2 or not np.all(np.isfinite(w)):
            raise ValueError(f"weights must be a finite (K, N) matrix, got shape {w.shape}")
        if not 1 <= int(w_bits) <= 16:
            raise ValueError(f"w_bits must be an integer from 1 to 16 (float32 leaves the rest to the inputs), "
                             f"got {w_bits!r}")
        qmax = float(2 ** int(w_bits) - 1)
        top = np.max(np.abs(w), axis=0) if w.size else np.zeros(w.shape[1])
        self.scale = np.where(top > 0, top / qmax, 1.0)
        # |w / scale| <= qmax (1 + 2^-52): rint gives at most qmax; the clip only states it.
        q = np.clip(np.rint(w / self.scale), -qmax, qmax)
        self.q = q.astype(np.float32)  # integers below 2^16: exact
        colsum = float(np.max(np.sum(np.abs(q), axis=0))) if w.size else 0.0
        if colsum > _TWO24:
            raise ValueError(f"weights of shape {w.shape} at {w_bits} bits sum to {colsum:.0f} > 2^24 in a column: "
                             "no input bit is left for an exact float32 product; lower w_bits")
        self.limit = math.floor(_TWO24 / colsum) if colsum > 0 else _TWO24
        self.shape = w.shape


def f32_matmul(x: np.ndarray, w: F32Weights) -> np.ndarray:
    """``x @ W`` for ``x`` (..., K), an exact float32 product of the quantised operands -> (..., N) float64.

    Each row is scaled by ``r = max|row| / w.limit`` and rounded to integers (so ``|x_q| <= limit``
    and every partial sum is an integer of at most 2^24, exact in float32 in any order); the result
    is ``((x_q @ q) * scale) * r``, elementwise in float64. ``r`` depends only on the row, so a row's
    result is the same in any batch and on every machine.
    """
    x = np.asarray(x, dtype=np.float64)
    if not x.shape[-1]:
        return np.zeros(x.shape[:-1] + (w.shape[1],))
    top = _row_tops(x, "f32_matmul")
    if isinstance(top, float):
        # One row (the planner's batch 1): the scaling in Python floats, the same IEEE operations
        # as the array form below, without array calls.
        # |x / r| <= limit (1 + 2^-51) < limit + 1/2, so rint stays within the limit; the floor keeps
        # r normal (a subnormal quotient could be far below top / limit) and takes all-zero rows.
        r = max(top / w.limit, _R_FLOOR)
        xq = x / r
        y = np.multiply(np.rint(xq, out=xq).astype(np.float32) @ w.q, w.scale)
        y *= r
        return y
    r = np.maximum(top / w.limit, _R_FLOOR)
    xq = x / r
    y = np.multiply(np.rint(xq, out=xq).astype(np.float32) @ w.q, w.scale)
    y *= r
    return y


class F32Linear(_Linear):
    """``y = x @ W + b`` with :func:`f32_matmul` (numerics ``"portable-f32"``); ``weight`` in torch's (N, K)
    layout, ``bias`` (N,) or None."""

    __slots__ = ()
    _weights = F32Weights
    _product = staticmethod(f32_matmul)
