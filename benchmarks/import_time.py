"""Start-up time: ``import ditree_gym`` and ``gym.make`` in fresh interpreters (a benchmark, not a test).

    python benchmarks/import_time.py [--runs 7] [--env DiTreeAntMaze-Shapes2] [--out runs/benchmarks/import_time.json]

Each run is a new process executing ``import gymnasium as gym, ditree_gym; gym.make(ENV)``, timed
from outside (interpreter start included), next to the same number of bare interpreters (``python
-c pass``) for the start-up floor. It reports the median and range of both, the one-minute load
average (the target is stated for an idle machine), the heaviest imports of one ``python -X
importtime`` run (cumulative milliseconds per module, top-level packages first) and which optional
heavy packages the bare environment pulled in: none of torch, OMPL, matplotlib, networkx,
stable-baselines3, scipy, Minari or h5py should be there, they are imported by the code that needs
them (planning, training, figures). ``tests/test_packaging.py`` checks the torch part in a
subprocess; the time itself is only measured here.

Target: the median under 1.5 s on an idle machine. What remains is numpy, Gymnasium, MuJoCo and
gymnasium-robotics (the environment's base class); their own rendering modules (glfw, PyOpenGL,
``mujoco.rendering``, imageio) come with ``gymnasium.envs.mujoco`` and ``mujoco`` themselves and
cannot be deferred from here.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from ditree_gym._io import write_json  # noqa: E402

TARGET_S = 1.5
#: Packages the bare environment does not need; each is imported by the code that uses it.
OPTIONAL = ("torch", "ompl", "matplotlib", "networkx", "stable_baselines3", "scipy", "minari", "h5py", "ray", "tqdm",
            "moviepy", "numba", "llvmlite")


def snippet(env_id: str) -> str:
    return f"import gymnasium as gym, ditree_gym; gym.make({env_id!r})"


def _environ() -> dict:
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    return env


def timed_run(code: str) -> float:
    """Seconds for one fresh interpreter to run ``code``, measured from outside."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, env=_environ(), stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def import_breakdown(code: str, top: int = 25) -> tuple[list[dict], list[str]]:
    """The heaviest imports of one ``-X importtime`` run of ``code`` (cumulative ms, nesting depth) and
    which :data:`OPTIONAL` packages it imported."""
    probe = code + "; import sys; print(','.join(sorted({m.split('.')[0] for m in sys.modules})))"
    proc = subprocess.run([sys.executable, "-X", "importtime", "-c", probe], check=True, env=_environ(),
                          capture_output=True, text=True)
    rows = []
    for line in proc.stderr.splitlines():
        m = re.match(r"import time:\s+(\d+) \|\s+(\d+) \|( *)(\S+)", line)
        if m:
            rows.append({"module": m.group(4), "self_ms": int(m.group(1)) / 1000, "cumulative_ms": int(m.group(2)) / 1000,
                         "depth": (len(m.group(3)) - 1) // 2})
    loaded = set(proc.stdout.strip().splitlines()[-1].split(","))
    heaviest = sorted(rows, key=lambda r: -r["cumulative_ms"])[:top]
    return heaviest, sorted(p for p in OPTIONAL if p in loaded)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=7, help="fresh processes per measurement (default 7)")
    ap.add_argument("--env", default="DiTreeAntMaze-Shapes2", help="environment id to make (default DiTreeAntMaze-Shapes2)")
    ap.add_argument("--out", default="runs/benchmarks/import_time.json", help="JSON report (default %(default)s)")
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.error("--runs must be at least 1")
    code = snippet(args.env)
    load_before = os.getloadavg()[0]
    timed_run(code)  # warm the file cache: the first start after a change reads every file from disk
    bare, full = [], []
    for _ in range(args.runs):  # interleaved, so a change of load hits both alike
        bare.append(timed_run("pass"))
        full.append(timed_run(code))
    load_after = os.getloadavg()[0]
    heaviest, optional = import_breakdown(code)
    median = statistics.median(full)
    report = {
        "command": code, "runs": args.runs, "python": sys.version.split()[0], "cpus": os.cpu_count(),
        "load_average_1min": [round(load_before, 2), round(load_after, 2)],
        "median_s": round(median, 3), "min_s": round(min(full), 3), "max_s": round(max(full), 3),
        "bare_interpreter_median_s": round(statistics.median(bare), 3),
        "target_s": TARGET_S, "meets_target": median < TARGET_S,
        "optional_packages_imported": optional, "heaviest_imports": heaviest,
    }
    print(f"{code}\n  median {median:.2f} s over {args.runs} fresh processes (min {min(full):.2f}, max {max(full):.2f}); "
          f"bare interpreter {statistics.median(bare):.2f} s; load average {load_before:.2f} -> {load_after:.2f} "
          f"on {os.cpu_count()} CPUs")
    print(f"  target: under {TARGET_S} s on an idle machine: {'met' if median < TARGET_S else 'NOT met'}"
          + ("" if load_before < 0.5 else " (the machine was not idle)"))
    print(f"  optional heavy packages imported: {', '.join(optional) or 'none'}")
    print("  heaviest imports (cumulative ms, one -X importtime run):")
    for r in heaviest:
        print(f"    {r['cumulative_ms']:8.1f}  {'  ' * r['depth']}{r['module']}")
    write_json(Path(args.out), report)
    print(f"  written {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
