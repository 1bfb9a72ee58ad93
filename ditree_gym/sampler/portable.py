"""The flow network evaluated with portable arithmetic (:mod:`ditree_gym.numerics`): same bits on every machine.

:class:`PortableFlowNet` is :class:`~ditree_gym.sampler.model.FlowNet` re-expressed in numpy from
the same checkpoint tensors: every matrix product (the linear layers and both convolutions, as
products of image patches) is :func:`~ditree_gym.numerics.exact_matmul`, every reduction a
:func:`~ditree_gym.numerics.tree_sum`, every SiLU, exponential and sinusoid a polynomial of
elementwise operations. It agrees with the torch network to float32 precision (the equivalence test
pins it) and, unlike it, gives the same bits under any CPU, BLAS kernel or thread count.

It costs more: 1.8x the torch network's CPU time per call at the planner's batch of 16, mostly the
float64 products (``benchmarks/numerics.py``, ``results/numerics/numerics.md``). Two things keep it
down: the four blocks' FiLM layers are one product, and the map encoder's first convolution is a
table lookup over the 512 binary 3 x 3 neighbourhoods, with encoded maps cached.

Under the compiled kernel (:func:`~ditree_gym.numerics.kernel`, the default where numba is installed)
and on one thread, batches of up to ``COMPILED_MAX_ROWS`` run on fused layers (:mod:`ditree_gym._kernel`:
a linear layer with its SiLU or residual add, a layer norm with its FiLM, one compiled call each, instead
of about 600 numpy calls per network call): the same operations in the same order, so the same bits
(``tests/test_kernel.py``): a batch-1 one-step sampler call with a cached map took 0.62 ms against 1.58
ms on the compiled product alone and 2.26 ms on numpy (one thread, a shared AMD EPYC). The numpy kernel
runs the code below as it always has.

The same class evaluates the opt-in ``"portable-f32"`` numerics when built with
``linear=F32Linear`` (exact float32 products of 8-bit weights, :func:`~ditree_gym.numerics.f32_matmul`)
and ``out_linear=ExactLinear``: half the weight bytes per call, as portable, within about 1e-2 of torch.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from ditree_gym import numerics as nx

#: Map-encoder outputs kept per network, keyed by the map's bytes. A tree's edges see the same
#: local maps over and over (open floor, a corridor at the same heading); the encoder is a pure
#: function of the map, so a hit returns the same bits it would compute.
MAP_CACHE_SIZE = 4096

#: The layer norms' epsilon in the fused layers: :func:`~ditree_gym.numerics.layer_norm`'s default
#: (torch's LayerNorm's), which the numpy path uses.
LAYER_NORM_EPS = 1e-5


def _np(t) -> np.ndarray:
    return t.detach().cpu().numpy().astype(np.float64) if hasattr(t, "detach") else np.asarray(t, dtype=np.float64)


def _conv3x3(x: np.ndarray, layer, out: int) -> np.ndarray:
    """Same-padded 3x3 convolution of ``x`` (B, H, W, C), channels last -> (B, H, W, out), as one
    exact product of patches. ``layer``'s weight is torch's (out, C, 3, 3) reordered to (out, 3, 3, C)
    (:func:`_patch_weight`), so that a patch is the 9 neighbours' channel vectors side by side and
    needs no transpose."""
    b, h, w, c = x.shape
    p = np.zeros((b, h + 2, w + 2, c))  # zero padding (np.pad's result, at a fraction of its cost)
    p[:, 1:-1, 1:-1] = x
    cols = np.empty((b, h, w, 9, c))
    for dy in range(3):
        for dx in range(3):
            cols[:, :, :, 3 * dy + dx] = p[:, dy:dy + h, dx:dx + w]
    return layer(cols.reshape(b * h * w, 9 * c)).reshape(b, h, w, out)


def _patch_weight(weight: np.ndarray) -> np.ndarray:
    """torch's conv weight (out, C, 3, 3) as (out, 9 C) in :func:`_conv3x3`'s patch order (dy, dx, c)."""
    return weight.transpose(0, 2, 3, 1).reshape(len(weight), -1)


def _maxpool2(x: np.ndarray) -> np.ndarray:
    """2 x 2 max pooling of (B, H, W, C)."""
    b, h, w, c = x.shape
    return x.reshape(b, h // 2, 2, w // 2, 2, c).max(axis=(2, 4))


class PortableFlowNet:
    """:class:`~ditree_gym.sampler.model.FlowNet`'s forward pass in portable numpy; built with :meth:`from_torch`.

    ``linear``: the class of every linear layer and convolution, built as ``linear(weight (N, K),
    bias (N,) or None)`` and called on (B, K) float64 -> (B, N) float64: :class:`~ditree_gym.numerics.ExactLinear`
    (numerics ``"portable"``, exact float64 products of 20-bit weights) or
    :class:`~ditree_gym.numerics.F32Linear` (``"portable-f32"``, exact float32 products of 8-bit
    weights: half the bytes, less precision). ``out_linear``: the class of the output layer (default:
    ``linear``). Everything else is the same elementwise arithmetic.
    """

    def __init__(self, tensors: dict, config: dict, linear=nx.ExactLinear, out_linear=None):
        t = {k: _np(v) for k, v in tensors.items()}
        lin = lambda name: linear(t[f"{name}.weight"], t.get(f"{name}.bias"))  # noqa: E731
        self.linear, self.out_linear = linear, linear if out_linear is None else out_linear
        self.config = dict(config)
        self.chunk, self.action_dim = int(config["chunk"]), int(config["action_dim"])
        self.time_features = int(config["time_features"])
        self.conv1_out, self.conv2_out = t["map_encoder.net.0.weight"].shape[0], t["map_encoder.net.3.weight"].shape[0]
        self.conv1 = linear(_patch_weight(t["map_encoder.net.0.weight"]), t["map_encoder.net.0.bias"])
        self.conv2 = linear(_patch_weight(t["map_encoder.net.3.weight"]), t["map_encoder.net.3.bias"])
        self.map_fc = lin("map_encoder.net.7")
        self.cond1, self.cond2 = lin("cond_encoder.0"), lin("cond_encoder.2")
        self.embed1, self.embed2 = lin("embed.0"), lin("embed.2")
        self.inp = lin("inp")
        self.out = self.out_linear(t["out.weight"], t["out.bias"])
        n_blocks = int(config["blocks"])
        self.blocks = [(lin(f"blocks.{i}.fc1"), lin(f"blocks.{i}.fc2")) for i in range(n_blocks)]
        # Every block's FiLM reads the same embedding: one product for all of them (one large BLAS
        # call is cheaper than four small ones at the planner's batch sizes).
        self.films = linear(np.concatenate([t[f"blocks.{i}.film.weight"] for i in range(n_blocks)]),
                                    np.concatenate([t[f"blocks.{i}.film.bias"] for i in range(n_blocks)]))
        self.out_scale, self.out_shift = t["out_norm.weight"], t["out_norm.bias"]
        # Frequencies of the sinusoidal time features: exp(k * -ln(1000) / (half - 1)), portably.
        half = self.time_features // 2
        self.freqs = nx.exp(np.arange(half, dtype=np.float64) * (-6.907755278982137 / max(1, half - 1)))
        self._map_cache: OrderedDict[bytes, np.ndarray] = OrderedDict()
        self._time_rows: dict[float, np.ndarray] = {}
        self._conv1_table = None
        self._table_poolable = None  # whether the compiled kernel may pool the table's values (see _encode_maps)
        # The compiled kernel's fused layers (:meth:`_fused`) reproduce ExactLinear's bits only.
        self._fusable = linear is nx.ExactLinear and self.out_linear is nx.ExactLinear

    @classmethod
    def from_torch(cls, net, linear=nx.ExactLinear, out_linear=None) -> "PortableFlowNet":
        """The portable twin of a torch :class:`~ditree_gym.sampler.model.FlowNet` (same weights;
        ``linear`` and ``out_linear`` as in the class)."""
        return cls(net.state_dict(), net.config, linear=linear, out_linear=out_linear)

    # ----- the pieces of FlowNet, one for one ------------------------------------------------------
    def _conv1_silu(self, maps: np.ndarray) -> np.ndarray:
        """SiLU of the first convolution, (B, 20, 20) -> (B, 20, 20, 16). An occupancy map is binary,
        so each output is one of 512 values per channel, one per 3 x 3 neighbourhood: looked up.
        The table is :func:`_conv3x3`'s own arithmetic on each pattern (an exact product of a 0/1
        patch is the same sum of quantised weights in any batch), so a lookup has the bits the
        convolution would have; a map that is not binary is convolved."""
        if not np.all((maps == 0) | (maps == 1)):
            return nx.silu(_conv3x3(maps[..., None], self.conv1, self.conv1_out))
        table = self._conv1_lookup()
        b, h, w = maps.shape
        p = np.zeros((b, h + 2, w + 2), dtype=np.int64)
        p[:, 1:-1, 1:-1] = maps
        code = p[:, :h, :w].copy()  # the neighbourhood's 9 bits, bit 3 dy + dx for neighbour (dy, dx)
        for dy in range(3):
            for dx in range(3):
                if dy or dx:
                    code |= p[:, dy:dy + h, dx:dx + w] << (3 * dy + dx)
        return table[code]

    def _conv1_lookup(self) -> np.ndarray:
        """:meth:`_conv1_silu`'s table (512, conv1_out): the SiLU of the convolution of each binary 3 x 3 pattern."""
        if self._conv1_table is None:
            patterns = ((np.arange(512)[:, None] >> np.arange(9)[None]) & 1).astype(np.float64)  # (512, 9)
            self._conv1_table = nx.silu(self.conv1(patterns))  # (512, 16)
        return self._conv1_table

    def _encode_maps(self, maps: np.ndarray) -> np.ndarray:
        fused = self._fused(len(maps))
        if fused is not None:
            return self._encode_maps_fused(fused, maps)
        x = _maxpool2(self._conv1_silu(maps))
        x = _maxpool2(nx.silu(_conv3x3(x, self.conv2, self.conv2_out)))
        # torch flattens (C, H, W): the linear layer's columns are in that order
        return nx.silu(self.map_fc(x.transpose(0, 3, 1, 2).reshape(len(x), -1)))

    def _encode_maps_fused(self, fused, maps: np.ndarray) -> np.ndarray:
        """:meth:`_encode_maps` on the compiled kernel: the first convolution's lookup and pooling, the
        second convolution with its SiLU (as one fused layer up to ``FUSED_CONV_MAX_ROWS`` patch rows,
        else numpy's BLAS product and a compiled SiLU) and the map layer compiled."""
        table = self._conv1_lookup()
        if self._table_poolable is None:
            # A 2 x 2 maximum is one value in any comparison order unless it ties +0 with -0 or meets a NaN.
            self._table_poolable = not (np.isnan(table).any() or np.signbit(table[table == 0]).any())
        x = None
        if self._table_poolable:
            x = fused.binary_conv_pool(np.ascontiguousarray(maps, dtype=np.float64), table)
        if x is None:  # a map that is not binary (or a table the compiled pooling cannot take)
            x = _maxpool2(self._conv1_silu(maps))
        if x.shape[0] * x.shape[1] * x.shape[2] <= nx.FUSED_CONV_MAX_ROWS:
            x = _conv3x3(x, lambda cols: fused.linear(cols, self.conv2, fused.SILU), self.conv2_out)
        else:
            x = _conv3x3(x, self.conv2, self.conv2_out)
            fused.silu_into(x.reshape(-1), x.reshape(-1))
        x = np.ascontiguousarray(_maxpool2(x).transpose(0, 3, 1, 2)).reshape(len(x), -1)
        return fused.linear(x, self.map_fc, fused.SILU)

    def map_features(self, maps: np.ndarray) -> np.ndarray:
        """(B, 20, 20) occupancy -> (B, map_features), through the cache of maps seen before (the
        :data:`MAP_CACHE_SIZE` most recently used; a row's encoding never depends on the batch, so a
        cached one has the bits a fresh one would)."""
        maps = np.ascontiguousarray(maps, dtype=np.float64)
        keys = [m.tobytes() for m in maps]
        cache, found = self._map_cache, {}
        for k in keys:
            if k in cache and k not in found:
                cache.move_to_end(k)
                found[k] = cache[k]
        first = {}
        for i, k in enumerate(keys):  # a batch may hold the same new map twice: encode it once
            if k not in found:
                first.setdefault(k, i)
        if first:
            for k, f in zip(first, self._encode_maps(maps[list(first.values())])):
                found[k] = cache[k] = f
            while len(cache) > MAP_CACHE_SIZE:
                cache.popitem(last=False)
        return np.stack([found[k] for k in keys])

    def context(self, cond: np.ndarray, maps: np.ndarray) -> np.ndarray:
        """The flow-time-independent embedding of normalised ``cond`` (B, C) and ``maps`` (B, 20, 20)."""
        fused = self._fused(len(cond))
        if fused is None:
            c = nx.silu(self.cond2(nx.silu(self.cond1(cond))))
        else:
            c = fused.linear(fused.linear(np.asarray(cond, dtype=np.float64), self.cond1, fused.SILU), self.cond2,
                             fused.SILU)
        return np.concatenate([c, self.map_features(maps)], axis=1)

    def time_embedding(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        if len(t) and np.all(t == t[0]):
            # One flow time for the whole batch (every Euler step of the sampler): a row is a pure
            # function of it, computed once per value (the same few per plan) and repeated.
            key = float(t[0])
            row = self._time_rows.get(key)
            if row is None:
                sin, cos = nx.sin_cos(100.0 * t[:1, None] * self.freqs[None])
                row = self._time_rows.setdefault(key, np.concatenate([sin, cos], axis=1))
            return np.repeat(row, len(t), axis=0)
        sin, cos = nx.sin_cos(100.0 * t[:, None] * self.freqs[None])
        return np.concatenate([sin, cos], axis=1)

    def _fused(self, rows: int):
        """The compiled kernel's module (:mod:`ditree_gym._kernel`) when its fused layers serve a batch
        of ``rows`` here, else None (numpy's code). They do under the ``"compiled"`` kernel, on one
        thread, for ExactLinear layers and batches of at most ``COMPILED_MAX_ROWS`` (the rows that
        exact_matmul gives the compiled product), and give the same bits as the numpy code."""
        if (self._fusable and nx.kernel() == "compiled" and nx.kernel_threads() == 1
                and 0 < rows <= nx.COMPILED_MAX_ROWS):
            return nx._compiled()
        return None

    def _denoise_fused(self, fused, u: np.ndarray, t: np.ndarray, context: np.ndarray) -> np.ndarray:
        """:meth:`denoise` on the fused layers: the same operations in the same order, a layer per call."""
        x = np.concatenate([context, self.time_embedding(t)], axis=1)
        e = fused.linear(fused.linear(x, self.embed1, fused.SILU), self.embed2)
        h = fused.linear(np.asarray(u, dtype=np.float64).reshape(len(u), -1), self.inp)
        width = h.shape[1]
        films = fused.linear(e, self.films)
        for i, (fc1, fc2) in enumerate(self.blocks):
            y = fused.fused_norm(h, films, films, 2 * i * width, (2 * i + 1) * width, True, True, True, LAYER_NORM_EPS)
            fused.linear(fused.linear(y, fc1, fused.SILU), fc2, fused.RESIDUAL, h)
        h = fused.fused_norm(h, self.out_scale[None], self.out_shift[None], 0, 0, False, False, False, LAYER_NORM_EPS)
        return fused.linear(h, self.out).reshape(len(u), self.chunk, self.action_dim)

    def denoise(self, u: np.ndarray, t: np.ndarray, context: np.ndarray) -> np.ndarray:
        """The predicted clean chunk (B, chunk, 8) from normalised ``u`` (B, chunk, 8) at flow times ``t`` (B,)."""
        fused = self._fused(len(u))
        if fused is not None:
            return self._denoise_fused(fused, u, t, context)
        e = self.embed2(nx.silu(self.embed1(np.concatenate([context, self.time_embedding(t)], axis=1))))
        h = self.inp(u.reshape(len(u), -1))
        width = h.shape[1]
        films = self.films(e)
        # In place where an operand is this function's own temporary: the same elementwise
        # operations, in the same order, as ``layer_norm(h) * (1 + scale) + shift`` and ``h + fc2(...)``.
        for i, (fc1, fc2) in enumerate(self.blocks):
            scale, shift = films[:, 2 * i * width:(2 * i + 1) * width], films[:, (2 * i + 1) * width:(2 * i + 2) * width]
            y = nx.layer_norm(h)
            y *= 1.0 + scale
            y += shift
            h += fc2(nx.silu(fc1(nx.silu(y))))
        h = nx.layer_norm(h)
        h *= self.out_scale
        h += self.out_shift
        return self.out(h).reshape(len(u), self.chunk, self.action_dim)

    def velocity(self, u: np.ndarray, t: np.ndarray, context: np.ndarray) -> np.ndarray:
        """``du/dt`` toward the predicted chunk, as :meth:`FlowNet.velocity`."""
        return (self.denoise(u, t, context) - u) / np.maximum(1.0 - t, 1e-3)[:, None, None]
