"""The compiled integer product of :func:`ditree_gym.numerics.exact_matmul`, and the portable flow network's
fused layers built on it (numba, compiled on first use).

What it computes. ``xq @ wq`` for an input ``xq`` (B, K) float64 and weights ``wq`` (K, N) whose
entries are integers (the quantised operands of ``exact_matmul``), with the weights held as float32
when they fit its 24-bit significand (the committed 20-bit weights do: half the bytes of float64, and
at the planner's batch 1 the product streams the weights from memory, so bytes are time) and as
float64 otherwise; every product is formed and added in float64.

Why the bits cannot depend on how. ``exact_matmul`` quantises every input row so that
``max|row| * colsum(|wq|) < 2^53``: each product, and each partial sum of any subset of a column's
products, is then an integer that float64 holds exactly. So the grouping of the additions below (four
``k`` at a time, in pairs), LLVM's vectorisation of the ``j`` loop, an FMA where the compiler chose one,
and the split of the columns across threads all give the same exact sums, and so the same bits as
numpy's BLAS product. An exact zero sum is +0 here (the accumulators start at +0, and +0 + -0 = +0),
as in OpenBLAS, whose accumulators also start at +0. ``tests/test_kernel.py`` compares the two paths
bit for bit, signed zeros included. Nothing here is compiled with fast-math.

The fused layers (the second half of this module) are another matter: their elementwise steps round, and
they give numpy's bits because they make the same IEEE operations in the same order (see there).

Compilation: lazily, on the first product, with numba's on-disk cache (``cache=True``: a later process
loads the machine code instead of compiling it). Importing this module imports numba, and the first
product loads that code: about 1 CPU-s together (0.5 each, measured on a shared AMD EPYC; the fused layers
add 0.02 CPU-s to load, about 6 CPU-s to compile into an empty cache), which is why
:mod:`ditree_gym.numerics` imports it only when the compiled path is first used.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ditree_gym import numerics as _nx

#: The column chunks of a threaded product are multiples of this many columns: 16 float32 weights
#: are one 64-byte cache line, so two threads never write the same line of the output's rows either.
CHUNK_ALIGN = 16


def compact(q: np.ndarray) -> np.ndarray:
    """The weights ``q`` (K, N) (integers stored as float64) in the kernel's storage: float32 when every
    entry is exactly representable there (checked by the round trip, never assumed), else float64."""
    small = q.astype(np.float32)
    if np.array_equal(small.astype(np.float64), q):
        return np.ascontiguousarray(small)
    return np.ascontiguousarray(q, dtype=np.float64)


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _row1(xq, w, out, i, j0, j1):
    """``out[i, j0:j1] += xq[i] @ w[:, j0:j1]``, four ``k`` per pass over the row (a quarter of the
    output loads and stores). The views start at ``j0`` so that the ``j`` loop runs from 0: numba's
    negative-index handling then drops out and LLVM vectorises it."""
    k_dim = xq.shape[1]
    o = out[i, j0:j1]
    n = j1 - j0
    k = 0
    while k + 4 <= k_dim:
        x0, x1, x2, x3 = xq[i, k], xq[i, k + 1], xq[i, k + 2], xq[i, k + 3]
        w0, w1, w2, w3 = w[k, j0:j1], w[k + 1, j0:j1], w[k + 2, j0:j1], w[k + 3, j0:j1]
        for j in range(n):
            v0, v1, v2, v3 = np.float64(w0[j]), np.float64(w1[j]), np.float64(w2[j]), np.float64(w3[j])
            o[j] += (x0 * v0 + x1 * v1) + (x2 * v2 + x3 * v3)
        k += 4
    while k < k_dim:
        x0 = xq[i, k]
        w0 = w[k, j0:j1]
        for j in range(n):
            o[j] += x0 * np.float64(w0[j])
        k += 1


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _row4(xq, w, out, i, j0, j1):
    """:func:`_row1` for rows ``i .. i+3`` at once: each weight is loaded and widened once for four rows."""
    k_dim = xq.shape[1]
    o0, o1, o2, o3 = out[i, j0:j1], out[i + 1, j0:j1], out[i + 2, j0:j1], out[i + 3, j0:j1]
    n = j1 - j0
    k = 0
    while k + 4 <= k_dim:
        a0, a1, a2, a3 = xq[i, k], xq[i, k + 1], xq[i, k + 2], xq[i, k + 3]
        b0, b1, b2, b3 = xq[i + 1, k], xq[i + 1, k + 1], xq[i + 1, k + 2], xq[i + 1, k + 3]
        c0, c1, c2, c3 = xq[i + 2, k], xq[i + 2, k + 1], xq[i + 2, k + 2], xq[i + 2, k + 3]
        d0, d1, d2, d3 = xq[i + 3, k], xq[i + 3, k + 1], xq[i + 3, k + 2], xq[i + 3, k + 3]
        w0, w1, w2, w3 = w[k, j0:j1], w[k + 1, j0:j1], w[k + 2, j0:j1], w[k + 3, j0:j1]
        for j in range(n):
            v0, v1, v2, v3 = np.float64(w0[j]), np.float64(w1[j]), np.float64(w2[j]), np.float64(w3[j])
            o0[j] += (a0 * v0 + a1 * v1) + (a2 * v2 + a3 * v3)
            o1[j] += (b0 * v0 + b1 * v1) + (b2 * v2 + b3 * v3)
            o2[j] += (c0 * v0 + c1 * v1) + (c2 * v2 + c3 * v3)
            o3[j] += (d0 * v0 + d1 * v1) + (d2 * v2 + d3 * v3)
        k += 4
    while k < k_dim:
        a0, b0, c0, d0 = xq[i, k], xq[i + 1, k], xq[i + 2, k], xq[i + 3, k]
        w0 = w[k, j0:j1]
        for j in range(n):
            v0 = np.float64(w0[j])
            o0[j] += a0 * v0
            o1[j] += b0 * v0
            o2[j] += c0 * v0
            o3[j] += d0 * v0
        k += 1


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _columns(xq, w, out, j0, j1):
    """``out[:, j0:j1] = xq @ w[:, j0:j1]`` (``out`` zeroed there first), four rows at a time."""
    b = xq.shape[0]
    for r in range(b):
        out[r, j0:j1] = 0.0
    i = 0
    while i + 4 <= b:
        _row4(xq, w, out, i, j0, j1)
        i += 4
    while i < b:
        _row1(xq, w, out, i, j0, j1)
        i += 1


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _product(xq, w):
    out = np.empty((xq.shape[0], w.shape[1]))
    _columns(xq, w, out, 0, w.shape[1])
    return out


@numba.njit(cache=True, nogil=True, boundscheck=False, parallel=True)
def _product_threaded(xq, w, chunks):
    n = w.shape[1]
    out = np.empty((xq.shape[0], n))
    step = -(-n // chunks)
    step = -(-step // CHUNK_ALIGN) * CHUNK_ALIGN
    for c in numba.prange(chunks):
        j0 = min(n, c * step)
        j1 = min(n, j0 + step)
        if j1 > j0:
            _columns(xq, w, out, j0, j1)
    return out


def product(xq: np.ndarray, w: np.ndarray, threads: int = 1) -> np.ndarray:
    """``xq @ w`` -> (B, N) float64 for ``xq`` (B, K) float64 and ``w`` (K, N) from :func:`compact`, both
    C-contiguous, exact under ``exact_matmul``'s bound; the columns split into ``threads`` chunks, each
    computed whole by one thread (the same bits on any count: see the module's docstring)."""
    if threads > 1 and w.shape[1] > CHUNK_ALIGN:
        # numba's pool has NUMBA_NUM_THREADS workers (the machine's cores by default); more chunks than
        # workers would only queue.
        chunks = min(threads, numba.config.NUMBA_NUM_THREADS)
        if numba.get_num_threads() != chunks:
            numba.set_num_threads(chunks)
        return _product_threaded(xq, w, chunks)
    return _product(xq, w)


# ----- the fused layers of the portable flow network ---------------------------------------------------
# One network call at batch 1 made about 600 numpy calls, each costing more than its arithmetic (a SiLU
# of 384 values 57 us, a layer norm 96 us, on a shared AMD EPYC). The functions below do a whole layer
# per call: the input quantisation of exact_matmul, the product above, the rescale and bias, and the
# SiLU or residual add after it; the layer norm with its FiLM combine. Unlike the product, their
# elementwise steps are ordinary rounded float64 operations, so here the bits DO depend on the order:
# each is written as the same sequence of IEEE operations as the numpy code of ditree_gym.numerics,
# one operation per statement, and compiled without fast-math, under which LLVM neither reassociates
# nor contracts a * b + c into an FMA (tests/test_kernel.py compares them with numpy bit for bit and
# checks their machine code for FMA instructions).

#: 2^e for e = -1022 .. 1023, built from the exponent bits as exact_matmul and numerics.exp build them;
#: indexed by e + _POW2_BIAS.
_POW2 = ((np.arange(-1022, 1024, dtype=np.int64) + 1023) << 52).view(np.float64)
_POW2_BIAS = 1022
_TWO53 = 2.0 ** 53
_MAX_INPUT_BITS = _nx.MAX_INPUT_BITS
_LOG2E, _LN2_HI, _LN2_LO = _nx._LOG2E, _nx._LN2_HI, _nx._LN2_LO
_EXP_TOP = _nx._EXP_COEF[-1]
#: The Horner coefficients below the top one, highest first (numerics.exp's loop order).
_EXP_DOWN = tuple(reversed(_nx._EXP_COEF[:-1]))

#: What a fused linear layer does after its bias: nothing, the SiLU, or add into a residual.
PLAIN, SILU, RESIDUAL = 0, 1, 2
_NO_ROWS = np.zeros((0, 0))
_NO_BIAS = np.zeros(0)


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _exp1(x):
    """numerics.exp of one float64: the clip, the Cody-Waite reduction, Horner, the exponent-bit scaling."""
    if math.isnan(x):
        return x
    x = min(max(x, -708.0), 708.0)
    k = np.rint(x * _LOG2E)
    t = k * _LN2_HI
    r = x - t
    t = k * _LN2_LO
    r = r - t
    p = r * _EXP_TOP
    first = True
    for c in _EXP_DOWN:
        if not first:
            p = p * r
        p = p + c
        first = False
    return p * _POW2[np.int64(k) + _POW2_BIAS]


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _silu1(x):
    """numerics.silu of one float64: ``x * (1 / (exp(-x) + 1))``."""
    e = _exp1(-x)
    e = e + 1.0
    s = 1.0 / e
    return x * s


@numba.njit(cache=True, nogil=True, boundscheck=False)
def exp_into(x, out):
    """``out[:] = numerics.exp(x)`` for 1-D float64 ``x`` and ``out`` of its length."""
    for i in range(x.shape[0]):
        out[i] = _exp1(x[i])


@numba.njit(cache=True, nogil=True, boundscheck=False)
def silu_into(x, out):
    """``out[:] = numerics.silu(x)`` for 1-D float64 ``x`` and ``out`` of its length (may be ``x``)."""
    for i in range(x.shape[0]):
        out[i] = _silu1(x[i])


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _input_bits(t, colsum):
    """exact_matmul's ``a`` for a row whose largest |entry| is ``t``: the largest ``a <= MAX_INPUT_BITS``
    with ``2^a t colsum < 2^53``, one bit spare; MAX_INPUT_BITS for an all-zero row or all-zero weights."""
    a = _MAX_INPUT_BITS
    if colsum > 0.0:
        denom = t * colsum
        if denom > 0.0:
            q = _TWO53 / denom
            # frexp's exponent; numpy's and Python's frexp both give 0 for inf (denom below 2^-971)
            e = 0 if q == np.inf else math.frexp(q)[1]
            a = min(a, e - 2)
    return a


@numba.njit(cache=True, nogil=True, boundscheck=False)
def fused_linear(x, w, colsum, bits, bias, has_bias, mode, res):
    """One ExactLinear layer, then ``mode``'s step, for ``x`` (B, K) float64 C-contiguous -> (B, N) float64.

    ``w`` (K, N): the layer's compact integer weights; ``colsum``, ``bits``: its QuantizedWeights' bound
    and scale exponent; ``bias`` (N,) added when ``has_bias``. ``mode``: PLAIN returns the layer's
    output, SILU its SiLU, RESIDUAL adds it into ``res`` (B, N) in place and returns ``res``. The bits of
    ``numerics.exact_matmul`` (array and one-row forms alike), ``+ bias``, ``numerics.silu`` and ``res +=``.
    """
    b, k_dim = x.shape
    n = w.shape[1]
    xq = np.empty((b, k_dim))
    scales = np.empty(b)
    for i in range(b):
        t = 0.0
        for k in range(k_dim):
            v = abs(x[i, k])
            if v > t or math.isnan(v):
                t = v
        if not t < np.inf:
            raise ValueError("exact_matmul: the input holds NaN or inf")
        a = _input_bits(t, colsum)
        up, down = a + _POW2_BIAS, -(a + bits) + _POW2_BIAS
        if up < 0 or up >= _POW2.shape[0] or down < 0 or down >= _POW2.shape[0]:
            raise ValueError("fused_linear: a row's scale 2^a or 2^-(a + bits) lies outside the normal range")
        s = _POW2[up]
        for k in range(k_dim):
            xq[i, k] = np.rint(x[i, k] * s)
        scales[i] = _POW2[down]
    out = np.empty((b, n))
    _columns(xq, w, out, 0, n)
    for i in range(b):
        s = scales[i]
        for j in range(n):
            y = out[i, j] * s
            if has_bias:
                y = y + bias[j]
            if mode == 1:
                y = _silu1(y)
            elif mode == 2:
                y = res[i, j] + y
                res[i, j] = y
            out[i, j] = y
    return res if mode == 2 else out


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _tree_sum_row(buf, n):
    """numerics.tree_sum of ``buf[:n]``: ``buf`` (width,) holds the row and zeros up to its power-of-two
    width; halved in place level by level, as tree_sum does (its zero padding included)."""
    width = buf.shape[0]
    while width > 1:
        width //= 2
        for j in range(width):
            buf[j] = buf[j] + buf[j + width]
    return buf[0]


@numba.njit(cache=True, nogil=True, boundscheck=False)
def fused_norm(h, scale, shift, col_scale, col_shift, per_row, one_plus, silu, eps):
    """``numerics.layer_norm(h)`` of ``h`` (B, W) float64, then ``* (1 + s) + f`` (``one_plus``, FiLM) or
    ``* s + f`` (an affine norm), then the SiLU when ``silu`` -> (B, W) float64.

    ``s`` and ``f`` are ``scale[r, col_scale:col_scale + W]`` and ``shift[r, col_shift:col_shift + W]``,
    with ``r`` the row of ``h`` when ``per_row`` (FiLM: one of the films' product's blocks), else 0
    (the output norm's weight and bias as (1, W)).
    """
    b, n = h.shape
    width = 1
    while width < n:
        width *= 2
    buf = np.empty(width)
    d = np.empty(n)
    out = np.empty((b, n))
    for i in range(b):
        r = i if per_row else 0
        for j in range(n):
            buf[j] = h[i, j]
        for j in range(n, width):
            buf[j] = 0.0
        mean = _tree_sum_row(buf, n)
        mean = mean / n
        for j in range(n):
            d[j] = h[i, j] - mean
        for j in range(n):
            buf[j] = d[j] * d[j]
        for j in range(n, width):
            buf[j] = 0.0
        var = _tree_sum_row(buf, n)
        var = var / n
        var = var + eps
        var = math.sqrt(var)
        for j in range(n):
            y = d[j] / var
            s = scale[r, col_scale + j]
            if one_plus:
                s = 1.0 + s
            y = y * s
            y = y + shift[r, col_shift + j]
            if silu:
                y = _silu1(y)
            out[i, j] = y
    return out


def linear(x: np.ndarray, layer, mode: int = PLAIN, res: np.ndarray | None = None) -> np.ndarray:
    """:func:`fused_linear` of an :class:`~ditree_gym.numerics.ExactLinear` ``layer`` on ``x`` (B, K) float64:
    ``layer(x)`` (PLAIN), ``silu(layer(x))`` (SILU) or ``res += layer(x)`` (RESIDUAL, ``res`` (B, N)
    float64 C-contiguous, returned), with their bits."""
    if not x.flags.c_contiguous:
        x = np.ascontiguousarray(x)
    w, b = layer.w, layer.b
    return fused_linear(x, w.compact, w.colsum, w.bits, _NO_BIAS if b is None else b, b is not None, mode,
                        _NO_ROWS if res is None else res)


@numba.njit(cache=True, nogil=True, boundscheck=False)
def binary_conv_pool(maps, table):
    """The map encoder's first convolution by table lookup, then its 2 x 2 max pooling: ``maps`` (B, H, W)
    float64 of 0s and 1s -> (B, H/2, W/2, C) float64 from ``table`` (512, C), the SiLU of the convolution of
    each 3 x 3 neighbourhood (bit ``3 dy + dx`` for neighbour (dy, dx), zero outside the map). None when a
    map is not binary. The same bits as PortableFlowNet's numpy lookup and pooling when ``table`` holds no
    NaN and no -0.0 (the caller checks: then a maximum is the same value in any order of comparison)."""
    b, h, w = maps.shape
    for i in range(b):
        for y in range(h):
            for x in range(w):
                v = maps[i, y, x]
                if v != 0.0 and v != 1.0:
                    return None
    c = table.shape[1]
    out = np.empty((b, h // 2, w // 2, c))
    codes = np.empty(4, dtype=np.int64)
    for i in range(b):
        for y2 in range(h // 2):
            for x2 in range(w // 2):
                for q in range(4):
                    y, x = 2 * y2 + q // 2, 2 * x2 + q % 2
                    code = 0
                    for dy in range(3):
                        for dx in range(3):
                            yy, xx = y + dy - 1, x + dx - 1
                            if 0 <= yy < h and 0 <= xx < w and maps[i, yy, xx] != 0.0:
                                code |= 1 << (3 * dy + dx)
                    codes[q] = code
                for ch in range(c):
                    m = table[codes[0], ch]
                    for q in range(1, 4):
                        m = max(m, table[codes[q], ch])
                    out[i, y2, x2, ch] = m
    return out
