"""The sampling loop: Euler integration of the learned velocity field, from noise or from a warm start.

Flow time runs from noise (t = 0) to data (t = 1). A full generation (refinement strength RS = 1)
starts from ``eps ~ N(0, I)`` at t = 0. Editing a warm start ``u_prior`` with strength ``lam``
follows SDEdit as ``docs/design.md`` settles it: start at ``t0 = 1 - lam`` from
``(1 - lam) u_prior + lam eps`` (the point the straight probability path passes through at t0)
and integrate to t = 1. ``lam = 0`` returns the warm start exactly; ``lam = 1`` ignores it.

The shipped artifact is a folder (``ditree_gym/assets/sampler``) holding ``flow.pt`` (network
and normaliser tensors, read with ``torch.load(weights_only=True)`` so that a checkpoint cannot
run code), ``flow.json`` (architecture, feature layout and training record) and ``steering.npz``
(the least-squares steering map and proxy model of the warm start, see ``steering.py``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import torch

from ditree_gym import numerics as nx
from ditree_gym._io import atomic_path, write_json
from ditree_gym.sampler.features import AntConditioning
from ditree_gym.sampler.model import FlowNet, Normalizer

FORMAT = "ditree-gym-flow-v1"

#: How a sampler evaluates its network. ``"portable"`` (the default): numpy with exact float64
#: matrix products and elementwise elementary functions, the same bits on every machine and under
#: any thread setting. ``"portable-f32"`` (opt-in): the same, with exact *float32* products of 8-bit
#: weights (:func:`ditree_gym.numerics.f32_matmul`): as portable, half the bytes per call, within
#: about 1e-2 of the torch network instead of 1e-4 (its own trajectories, its own identity).
#: ``"torch"``: the float32 torch network the model was trained as, whose kernels follow the CPU;
#: every result committed before the portable path existed was planned with it (their proposer
#: identity has no ``numerics`` entry).
NUMERICS = (*nx.NUMERICS, nx.F32_NUMERICS)
DEFAULT_NUMERICS = "portable"


def check_numerics(numerics) -> str:
    """``numerics`` when it is one of :data:`NUMERICS` (the sampler's, ``"portable-f32"`` among them), else
    a ValueError naming the choices."""
    return nx.check_numerics(numerics, NUMERICS)


def numerics_identity(numerics: str) -> dict:
    """What a result records of the numerics that made it: nothing for ``"torch"`` (the identity
    every committed result already has), the revision of the portable numerics otherwise."""
    numerics = check_numerics(numerics)
    if numerics == "torch":
        return {}
    if numerics == nx.F32_NUMERICS:
        return {"numerics": f"{nx.F32_NUMERICS}-{nx.F32_REVISION}"}
    return {"numerics": f"portable-{nx.PORTABLE_REVISION}"}


ASSET_DIR = Path(__file__).resolve().parent.parent / "assets" / "sampler"


def conditioning_for(robot: str):
    """The conditioning of a sampler trained for ``robot`` (its ``flow.json``'s ``robot``, ``"ant"``
    when absent), or a ValueError naming the robots that have one."""
    if robot == "ant":
        return AntConditioning()
    if robot == "car":
        from ditree_gym.sampler.car import CarConditioning  # the car's loads when a car sampler does

        return CarConditioning()
    raise ValueError(f"no flow-sampler conditioning for robot {robot!r}; known: ant, car")


class SamplerLoadError(RuntimeError):
    """A sampler artifact that is missing, corrupted or does not match this code."""


def export(folder, net: FlowNet, norm: Normalizer, training: dict, robot: str = "ant") -> Path:
    """Write ``net`` and ``norm`` as a sampler artifact into ``folder`` (atomically, file by file);
    ``robot``: whose (recorded in ``flow.json`` for any robot but the Ant, whose artifacts never had it)."""
    cond = conditioning_for(robot)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    tensors = {f"net.{k}": v.detach().clone().contiguous() for k, v in net.state_dict().items()}
    tensors.update({f"normalizer.{k}": v.detach().clone() for k, v in norm.state_dict().items()})
    with atomic_path(folder / "flow.pt") as tmp:
        torch.save({"format": FORMAT, "config": dict(net.config), "tensors": tensors}, tmp)
    meta = {"format": FORMAT, "architecture": dict(net.config), "history": cond.history,
            "parameters": int(sum(p.numel() for p in net.parameters())), "training": training}
    if robot != "ant":
        meta.update(robot=robot, action_horizon=cond.action_horizon, euler_steps=cond.euler_steps,
                    action_low=np.broadcast_to(cond.action_low, cond.action_dim).tolist(),
                    action_high=np.broadcast_to(cond.action_high, cond.action_dim).tolist())
    write_json(folder / "flow.json", meta)
    return folder


def _generator_normal(generator, shape) -> torch.Tensor:
    """Standard normal noise from a numpy or torch generator (the planner passes its numpy one)."""
    if isinstance(generator, np.random.Generator):
        return torch.from_numpy(generator.standard_normal(shape, dtype=np.float32))
    if isinstance(generator, torch.Generator):
        return torch.randn(shape, generator=generator)
    raise TypeError(f"generator must be a numpy.random.Generator or a torch.Generator, got {type(generator).__name__}")


def _read_meta(path: Path) -> dict:
    """The artifact's ``flow.json`` record ({} when absent); a SamplerLoadError naming it when damaged."""
    if not path.is_file():
        return {}
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise SamplerLoadError(f"{path} is damaged, not a readable JSON record ({type(err).__name__}: {err}); "
                               "re-export the artifact or restore the file") from None
    if not isinstance(meta, dict):
        raise SamplerLoadError(f"{path} is damaged: expected a JSON object, found {type(meta).__name__}")
    # The checkpoint's conditioning size is checked against the robot's history; a record saying
    # otherwise would make the planner feed the network histories of another length.
    try:
        cond = conditioning_for(meta.get("robot", "ant"))
    except ValueError as err:
        raise SamplerLoadError(f"{path}: {err}") from None
    if meta.get("history", cond.history) != cond.history:
        raise SamplerLoadError(f"{path}: history {meta.get('history')!r}, this code conditions the {cond.robot}'s "
                               f"sampler on {cond.history} states")
    return meta


def _euler_schedule(lam: float, steps: int) -> list[tuple[float, float]]:
    """``(t, dt)`` of each Euler step over the flow-time interval ``[1 - lam, 1]``: ``ceil(lam * steps)``
    equal steps (at least one), so a full generation (lam = 1) takes ``steps`` of them."""
    n = max(1, math.ceil(lam * steps))
    dt = lam / n
    return [(1.0 - lam + i * dt, dt) for i in range(n)]


def check_refinement(rs) -> float:
    """``rs`` as a float in [0, 1], else a ValueError naming it."""
    try:
        value = float(rs)
    except (TypeError, ValueError):
        raise ValueError(f"refinement strength (RS) must be a number in [0, 1], got {rs!r}") from None
    if not 0.0 <= value <= 1.0:  # also rejects NaN
        raise ValueError(f"refinement strength (RS) must lie in [0, 1], got {rs!r}")
    return value


class FlowSampler:
    """Batched sampler of action chunks. Load the shipped one with :meth:`load`.

    ``history`` states, ``chunk`` actions per sample; :meth:`sample` takes conditioning features
    and local maps (``conditioning.features``) and returns (B, chunk, A) actions in the robot's
    bounds (the Ant's: 8 torques in [-1, 1]). ``conditioning``: the robot's side
    (:func:`conditioning_for` of ``flow.json``'s ``robot``, the Ant when
    absent): its features, warm start, bounds, action horizon and Euler steps. ``numerics``
    (:data:`NUMERICS`) says how the network is evaluated; :meth:`with_numerics` gives the other.
    """

    def __init__(self, net: FlowNet, normalizer: Normalizer, meta: dict, steering=None, steering_file=None,
                 numerics: str = DEFAULT_NUMERICS):
        self.net = net.eval().requires_grad_(False)
        self.normalizer = normalizer
        self.numerics = check_numerics(numerics)
        self._portable = None  # the PortableFlowNet twin and the normaliser as float64 arrays,
        self._norm_arrays = None  # both built on first portable use
        self.meta = meta
        self._steering = steering
        # Read on first use (see `steering`): only RS < 1 needs the warm start, so a damaged
        # steering.npz must not stop the agents that never use it.
        self._steering_file = None if steering is not None or steering_file is None else Path(steering_file)
        self.conditioning = conditioning_for(meta.get("robot", "ant"))
        self.robot = self.conditioning.robot
        self.history = int(meta.get("history", self.conditioning.history))
        self.chunk = int(net.config["chunk"])
        self.action_horizon = int(meta.get("action_horizon", self.conditioning.action_horizon))
        self.euler_steps = int(meta.get("euler_steps", self.conditioning.euler_steps))
        self.action_low = np.broadcast_to(np.asarray(meta.get("action_low", self.conditioning.action_low), dtype=np.float64),
                                          (int(net.config["action_dim"]),))
        self.action_high = np.broadcast_to(np.asarray(meta.get("action_high", self.conditioning.action_high),
                                                      dtype=np.float64), (int(net.config["action_dim"]),))

    @property
    def steering(self):
        """The warm start's :class:`~ditree_gym.sampler.steering.LinearSteering`, or None when the
        artifact has none. Read from ``steering.npz`` on first access; a damaged file raises
        :class:`SamplerLoadError` naming it (every access, until it is repaired)."""
        if self._steering is None and self._steering_file is not None:
            from ditree_gym.sampler.steering import LinearSteering

            try:
                self._steering = LinearSteering.load(self._steering_file)
            except ValueError as err:
                raise SamplerLoadError(f"{self._steering_file} cannot be read, and the warm start (RS < 1) needs it: "
                                       f"{err}") from None
            self._steering_file = None
        return self._steering

    @steering.setter
    def steering(self, value) -> None:
        self._steering, self._steering_file = value, None

    # ----- loading -----------------------------------------------------------------------------
    @classmethod
    def load(cls, folder=None, numerics: str = DEFAULT_NUMERICS) -> "FlowSampler":
        """The artifact in ``folder`` (default: the one shipped in the package), evaluated with
        ``numerics`` (see :data:`NUMERICS`).

        ``flow.pt`` and ``flow.json`` are read now, ``steering.npz`` when the warm start is first
        needed (see :attr:`steering`). A missing, damaged or mismatched file raises
        :class:`SamplerLoadError` naming it.
        """
        folder = Path(folder) if folder is not None else ASSET_DIR
        weights = folder / "flow.pt"
        if not weights.is_file():
            raise SamplerLoadError(f"no sampler checkpoint at {weights}; train one with `make sampler` "
                                   "(python -m ditree_gym.sampler.train --export <folder>)")
        try:
            blob = torch.load(weights, map_location="cpu", weights_only=True)
        except Exception as err:
            raise SamplerLoadError(f"{weights} is not a readable weights-only checkpoint ({type(err).__name__}: {err})") from None
        if not isinstance(blob, dict) or blob.get("format") != FORMAT:
            raise SamplerLoadError(f"{weights} is not a {FORMAT} checkpoint (format {blob.get('format') if isinstance(blob, dict) else type(blob).__name__!r})")
        config, tensors = blob.get("config"), blob.get("tensors")
        if not isinstance(config, dict) or not isinstance(tensors, dict):
            raise SamplerLoadError(f"{weights} lacks its config or tensors")
        meta = _read_meta(folder / "flow.json")
        want = conditioning_for(meta.get("robot", "ant")).cond_dim
        if config.get("cond_dim") != want:
            raise SamplerLoadError(f"{weights} expects {config.get('cond_dim')} conditioning features, this code makes "
                                   f"{want}: the checkpoint belongs to another version of the features")
        try:
            net = FlowNet(**config)
            net.load_state_dict({k[4:]: v for k, v in tensors.items() if k.startswith("net.")})
            norm = Normalizer(config["cond_dim"], config["action_dim"])
            norm.load_state_dict({k[11:]: v for k, v in tensors.items() if k.startswith("normalizer.")})
        except (TypeError, RuntimeError, KeyError) as err:
            raise SamplerLoadError(f"{weights} does not match the network it declares: {err}") from None
        steering_file = folder / "steering.npz"
        return cls(net, norm, meta, steering_file=steering_file if steering_file.is_file() else None,
                   numerics=check_numerics(numerics))

    def with_numerics(self, numerics: str) -> "FlowSampler":
        """This sampler (same network, normaliser and steering) evaluated with ``numerics``."""
        if check_numerics(numerics) == self.numerics:
            return self
        twin = FlowSampler(self.net, self.normalizer, self.meta, numerics=numerics)
        twin._steering, twin._steering_file = self._steering, self._steering_file
        return twin

    @property
    def portable_net(self):
        """The network as a :class:`~ditree_gym.sampler.portable.PortableFlowNet` (built once), with
        the linear layers of this sampler's numerics (exact float32 ones for ``"portable-f32"``,
        exact float64 ones otherwise, and for the output layer)."""
        if self._portable is None:
            from ditree_gym.sampler.portable import PortableFlowNet

            if self.numerics == nx.F32_NUMERICS:
                # The output layer writes the chunk itself: in float32 it carried most of the error
                # against torch (RMS 1.84e-3 -> 7.2e-4 in float64 on recorded planner queries, for 7%
                # of the weights), so it stays exact float64.
                self._portable = PortableFlowNet.from_torch(self.net, linear=nx.F32Linear, out_linear=nx.ExactLinear)
            else:
                self._portable = PortableFlowNet.from_torch(self.net)
        return self._portable

    # ----- sampling ----------------------------------------------------------------------------
    def sample(self, cond, maps, generator, warm_start=None, rs: float = 1.0, steps: int | None = None) -> np.ndarray:
        """Action chunks for a batch of queries.

        ``cond``: (B, C) from the robot's ``conditioning.features`` (the Ant's
        :func:`~ditree_gym.sampler.features.condition_features`); ``maps``: (B, 20, 20) local
        occupancy; ``generator``: numpy or torch generator for the noise; ``warm_start``: None or
        (B, chunk, A) actions; ``rs``: refinement strength in [0, 1] (must
        be 1 without a warm start); ``steps``: Euler steps for the full interval [0, 1] (None: the
        artifact's, :attr:`euler_steps`). Returns (B, chunk, A) float64 actions clipped to the bounds.
        """
        lam = check_refinement(rs)
        steps = self.euler_steps if steps is None else steps
        if int(steps) != steps or steps < 1:
            raise ValueError(f"steps must be a positive integer, got {steps!r}")
        # Checked as numpy arrays: the portable path (the planner's, once per round) never builds a tensor.
        c = np.asarray(cond, dtype=np.float32)
        m = np.asarray(maps, dtype=np.float32)
        b, cfg = len(c), self.net.config
        if c.shape != (b, cfg["cond_dim"]) or m.shape != (b, cfg["map_size"], cfg["map_size"]):
            raise ValueError(f"cond must be (B, {cfg['cond_dim']}) and maps (B, {cfg['map_size']}, "
                             f"{cfg['map_size']}), got {tuple(c.shape)} and {tuple(m.shape)}")
        shape = (b, self.chunk, cfg["action_dim"])
        if warm_start is None:
            if lam != 1.0:
                raise ValueError(f"RS = {lam} edits a warm start, but none was given (without one RS must be 1)")
            warm = None
        else:
            warm = np.asarray(warm_start, dtype=np.float64)
            if warm.shape != shape:
                raise ValueError(f"warm_start must have shape {shape}, got {warm.shape}")
            if lam == 0.0:
                return warm.copy()  # nothing to integrate: the warm start, exactly
        if self.numerics != "torch":
            return self._sample_portable(c, m, generator, warm, lam, steps, shape)
        with torch.no_grad():
            return self._sample_torch(torch.as_tensor(c), torch.as_tensor(m), generator, warm, lam, steps, shape)

    def _sample_torch(self, c, m, generator, warm, lam, steps, shape) -> np.ndarray:
        """:meth:`sample`'s loop in float32 torch (the network as trained; its kernels follow the CPU)."""
        b = len(c)
        eps = _generator_normal(generator, shape)
        if warm is None:
            u = eps
        else:
            prior = self.normalizer.actions(torch.as_tensor(warm, dtype=torch.float32))
            u = (1 - lam) * prior + lam * eps
        context = self.net.context(self.normalizer.cond(c), m)
        for t, dt in _euler_schedule(lam, steps):
            u = u + dt * self.net.velocity(u, torch.full((b,), t), context)
        u = self.normalizer.unactions(u)
        if self.robot == "ant":  # the clamp every committed torch result was made with
            return u.clamp(-1.0, 1.0).double().numpy()
        return np.clip(u.double().numpy(), self.action_low, self.action_high)

    def _sample_portable(self, cond, maps, generator, warm, lam, steps, shape) -> np.ndarray:
        """:meth:`sample`'s loop in portable arithmetic: the same steps as the torch loop, in float64
        on the float32 inputs, every operation elementwise or an exact product."""
        if not isinstance(generator, np.random.Generator):
            raise TypeError(f"generator must be a numpy.random.Generator (portable sampling draws its noise from one), "
                            f"got {type(generator).__name__}")
        net, norm = self.portable_net, self._normalizer_arrays()
        eps = generator.standard_normal(shape, dtype=np.float32).astype(np.float64)
        u = eps if warm is None else (1 - lam) * ((warm - norm["action_mean"]) / norm["action_std"]) + lam * eps
        context = net.context((cond.astype(np.float64) - norm["cond_mean"]) / norm["cond_std"], maps)
        for t, dt in _euler_schedule(lam, steps):
            u = u + dt * net.velocity(u, np.full(len(u), t), context)
        # Rounded to float32, as the torch loop's output is: a correctly rounded (portable) step, and
        # compact result files keep float32 actions when that is exact (half the bytes).
        low, high = (-1.0, 1.0) if self.robot == "ant" else (self.action_low, self.action_high)
        return np.clip(u * norm["action_std"] + norm["action_mean"], low, high).astype(np.float32).astype(np.float64)

    def _normalizer_arrays(self) -> dict:
        if self._norm_arrays is None:
            self._norm_arrays = {k: v.detach().double().numpy() for k, v in self.normalizer.state_dict().items()}
        return self._norm_arrays
