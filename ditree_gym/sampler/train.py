"""Train the flow-matching sampler on the demonstration dataset, checkpointing as it goes.

    python -m ditree_gym.sampler.train --out runs/sampler --steps 24000 --export ditree_gym/assets/sampler
    python -m ditree_gym.sampler.train --robot car --out runs/car_sampler --export ditree_gym/assets/car_sampler

``--robot`` says whose sampler: the Ant's (demonstrations of ``datasets/record.py``, features of
``features.py``) or the car's (``datasets/car.py``, ``sampler/car.py``); the network, the loss and
the loop are shared, and the artifact's ``flow.json`` records the robot.

Conditional flow matching (Lipman et al. 2022) with the straight path: for a data chunk ``u1``
and noise ``eps``, ``u_t = (1 - t) eps + t u1`` at a uniformly drawn ``t``; the network
regresses ``u1`` and its velocity is ``(u1_hat - u_t) / (1 - t)`` (see ``model.py``). The training state (weights, their exponential moving
average, optimiser, step, random generators) is written atomically to ``<out>/train_state.pt``
every ``--checkpoint-every`` steps, and a rerun with the same ``--out`` resumes from it. The EMA
weights are what is exported, with the normaliser, by :func:`ditree_gym.sampler.sampler.export`.
``--minutes`` stops early (checkpointed and exported as usual) if the machine is slower than
planned; the learning-rate schedule follows steps, so a run that finishes is reproducible.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

from ditree_gym._io import atomic_path
from ditree_gym.datasets.car import DEFAULT_DATASET_ID as CAR_DATASET_ID
from ditree_gym.datasets.record import DEFAULT_DATASET_ID
from ditree_gym.sampler.model import FlowNet, Normalizer
from ditree_gym.sampler.sampler import conditioning_for

#: Per robot: its dataset id and the network's defaults. The car's network is smaller (2 actions
#: per step instead of 8, 8 conditioning numbers instead of 98) so that it trains within the hour on
#: two cores and samples fast (the car plans many more, shorter proposals: action horizon 8).
ROBOT_DEFAULTS = {
    "ant": {"dataset_id": DEFAULT_DATASET_ID, "width": 384, "blocks": 4, "embed": 256, "map_features": 128, "steps": 24000},
    "car": {"dataset_id": CAR_DATASET_ID, "width": 256, "blocks": 3, "embed": 128, "map_features": 64, "steps": 24000},
}


def load_examples(robot: str, dataset_id: str, max_episodes: int | None):
    """The robot's demonstrations as training examples (an object with ``split()`` and ``batch(idx, rng)``)."""
    if robot == "car":
        from ditree_gym.sampler.car import load_car_demonstrations

        return load_car_demonstrations(dataset_id, max_episodes=max_episodes)
    from ditree_gym.sampler.data import load_demonstrations

    return load_demonstrations(dataset_id, max_episodes=max_episodes)


def flow_matching_loss(net: FlowNet, norm: Normalizer, batch: dict[str, torch.Tensor], generator: torch.Generator) -> torch.Tensor:
    """Mean squared error of the predicted clean chunk on one batch (normalised action units): the
    flow-matching loss ``|v - (u1 - eps)|^2`` weighted by ``(1 - t)^2``, see ``model.py``."""
    u1 = norm.actions(batch["actions"])
    eps = torch.randn(u1.shape, generator=generator)
    t = torch.rand(len(u1), generator=generator)
    ut = (1 - t)[:, None, None] * eps + t[:, None, None] * u1
    return (net(ut, t, norm.cond(batch["cond"]), batch["maps"]) - u1).pow(2).mean()


def _tensors(batch: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(v) for k, v in batch.items()}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", default="ant", choices=sorted(ROBOT_DEFAULTS), help="whose sampler (default: ant)")
    parser.add_argument("--dataset-id", default=None, help="Minari id (default: the robot's)")
    parser.add_argument("--out", default="runs/sampler")
    parser.add_argument("--steps", type=int, default=None, help="training steps (default: the robot's)")
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--lr", type=float, default=5e-4)
    parser.add_argument("--warmup", type=int, default=500)
    parser.add_argument("--ema", type=float, default=0.999)
    parser.add_argument("--width", type=int, default=None, help="residual MLP width (default: the robot's)")
    parser.add_argument("--blocks", type=int, default=None, help="residual blocks (default: the robot's)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--minutes", type=float, default=60.0, help="stop (and export) after this much wall time")
    parser.add_argument("--checkpoint-every", type=int, default=1000)
    parser.add_argument("--max-episodes", type=int, default=None, help="use only the first N episodes (smoke tests)")
    parser.add_argument("--export", default=None, help="write the shipped artifact (EMA weights + normaliser) here")
    args = parser.parse_args(argv)
    defaults = ROBOT_DEFAULTS[args.robot]
    for name in ("dataset_id", "steps", "width", "blocks"):
        if getattr(args, name) is None:
            setattr(args, name, defaults[name])
    for name in ("steps", "batch", "threads", "checkpoint_every"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be at least 1")
    if not 0 < args.ema < 1:
        parser.error("--ema must lie in (0, 1)")
    from ditree_gym.sampler.sampler import export

    threads = torch.get_num_threads()
    torch.set_num_threads(args.threads)
    # Tiny gradients and Adam moments underflow into subnormal floats, which the CPU handles
    # microcode-slow: measured 2.5x per step without the flush. The flush is process-wide (the
    # CPU's denormals-are-zero flags): everything else in this process, numpy and MuJoCo included,
    # would compute with it too, so it is undone on the way out, as the thread count is.
    torch.set_flush_denormal(True)
    try:
        return _train(args, argv, export)
    finally:
        torch.set_flush_denormal(False)
        torch.set_num_threads(threads)


def _train(args, argv, export) -> int:
    """:func:`main`'s training loop (flush-denormal set by the caller)."""
    defaults = ROBOT_DEFAULTS[args.robot]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    demos = load_examples(args.robot, args.dataset_id, args.max_episodes)
    train_idx, val_idx = demos.split()
    print(f"{len(train_idx):,} training chunks, {len(val_idx):,} validation chunks "
          f"(loaded in {time.perf_counter() - started:.0f} s)", flush=True)

    cond = conditioning_for(args.robot)
    cond_dim = cond.cond_dim
    net = FlowNet(cond_dim, chunk=cond.chunk, action_dim=cond.action_dim, width=args.width, blocks=args.blocks,
                  embed=defaults["embed"], map_features=defaults["map_features"])
    norm = Normalizer(cond_dim, cond.action_dim)
    stats_rng = np.random.default_rng([args.seed, 1])
    sample = _tensors(demos.batch(stats_rng.choice(train_idx, min(len(train_idx), 50_000), replace=False), stats_rng))
    norm.fit(sample["cond"], sample["actions"])
    val_rng = np.random.default_rng([args.seed, 2])
    val_batches = [_tensors(demos.batch(val_rng.choice(val_idx, args.batch), val_rng)) for _ in range(8)]
    ema = copy.deepcopy(net).requires_grad_(False)
    opt = torch.optim.AdamW(net.parameters(), lr=args.lr, weight_decay=1e-4)
    data_rng = np.random.default_rng([args.seed, 0])
    gen = torch.Generator().manual_seed(args.seed)
    step, log, prior_seconds = 0, [], 0.0

    state_path = out / "train_state.pt"
    if state_path.is_file():
        state = torch.load(state_path, weights_only=False)  # our own training state (optimiser, RNG objects)
        if state["config"] != net.config:
            raise SystemExit(f"{state_path} was trained with {state['config']}, not {net.config}: use another --out")
        net.load_state_dict(state["net"])
        ema.load_state_dict(state["ema"])
        norm.load_state_dict(state["normalizer"])
        opt.load_state_dict(state["opt"])
        data_rng.bit_generator.state = state["data_rng"]
        gen.set_state(state["gen"])
        step, log, prior_seconds = state["step"], state["log"], state["seconds"]
        print(f"resumed at step {step}", flush=True)

    def checkpoint() -> None:
        with atomic_path(state_path) as tmp:
            torch.save({"config": net.config, "net": net.state_dict(), "ema": ema.state_dict(), "normalizer": norm.state_dict(),
                        "opt": opt.state_dict(), "data_rng": data_rng.bit_generator.state, "gen": gen.get_state(),
                        "step": step, "log": log, "seconds": prior_seconds + time.perf_counter() - started}, tmp)

    def val_loss() -> float:
        g = torch.Generator().manual_seed(12345)
        with torch.no_grad():
            return float(np.mean([flow_matching_loss(ema, norm, b, g).item() for b in val_batches]))

    from tqdm import tqdm

    bar = tqdm(total=args.steps, initial=step, desc="flow matching", unit="step")
    running, stopped_early = [], False
    while step < args.steps:
        lr = args.lr * min(1.0, (step + 1) / args.warmup) * 0.5 * (1 + math.cos(math.pi * step / args.steps))
        for group in opt.param_groups:
            group["lr"] = lr
        batch = _tensors(demos.batch(data_rng.choice(train_idx, args.batch), data_rng))
        loss = flow_matching_loss(net, norm, batch, gen)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()
        with torch.no_grad():
            for pe, pn in zip(ema.parameters(), net.parameters()):
                pe.lerp_(pn, 1 - args.ema)
        step += 1
        running.append(loss.item())
        bar.update(1)
        elapsed = prior_seconds + time.perf_counter() - started
        if step % args.checkpoint_every == 0 or step == args.steps or elapsed > 60 * args.minutes:
            entry = {"step": step, "train_loss": float(np.mean(running)), "val_loss": val_loss(), "lr": lr,
                     "seconds": round(elapsed, 1)}
            running = []
            log.append(entry)
            bar.set_postfix(train=f"{entry['train_loss']:.4f}", val=f"{entry['val_loss']:.4f}")
            print(json.dumps(entry), flush=True)
            checkpoint()
            if elapsed > 60 * args.minutes and step < args.steps:
                stopped_early = True
                print(f"stopping at step {step}: --minutes {args.minutes} reached", flush=True)
                break
    bar.close()
    seconds = prior_seconds + time.perf_counter() - started
    record = {"dataset_id": args.dataset_id, "steps": step, "planned_steps": args.steps, "stopped_early": stopped_early,
              "batch": args.batch, "lr": args.lr, "ema": args.ema, "seed": args.seed, "threads": args.threads,
              "train_chunks": int(len(train_idx)), "val_chunks": int(len(val_idx)), "wall_seconds": round(seconds, 1),
              "log": log, "command": "python -m ditree_gym.sampler.train " + " ".join(argv if argv is not None else sys.argv[1:])}
    if args.export:
        export(args.export, ema, norm, record, robot=args.robot)
        print(f"exported to {args.export}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
