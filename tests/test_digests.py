"""The committed digest table: short plans and fusions re-made here must have the bits they had where the table was written.

A failure here on another machine is the finding the table exists for: a seed no longer gives the
same trajectory everywhere. The message names each entry that differs and the machine that made the
table (``results/digests/digests.json``); ``docs/reproduction.md`` ("Across machines") says what is
portable and what is not.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ditree_gym import digests

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def table():
    return digests.read_table()


def test_the_table_covers_every_scenario_for_both_robots_and_three_fusions(table):
    assert {k for k in table if k.startswith("plan:")} == {f"plan:{s}" for s in digests.scenarios()}
    assert {k for k in table if k.startswith("car-plan:")} == {f"car-plan:{s}" for s in digests.scenarios()}
    assert {k for k in table if k.startswith("fusion:")} == {f"fusion:{s}" for s in digests.FUSIONS}
    # every plan grew a tree; every fusion reached the goal with a trajectory of its own
    assert all(e.steps > 0 for k, e in table.items() if k.startswith("fusion:"))
    assert len({e.sha256 for e in table.values()}) == len(table)


def test_this_machine_replans_and_refuses_every_digest(table):
    made = digests.make_all()
    bad = digests.compare(made, table)
    where = json.loads((digests.TABLE).read_text())["made_on"]
    assert not bad, f"this machine ({digests.platform_record()['cpu']}) differs from the table made on {where['cpu']}:\n" + "\n".join(bad)


def test_other_kernel_paths_give_the_same_digests(table):
    """What can be emulated of another x86-64 here: torch's and numpy's baseline kernels, OpenBLAS's
    Sandybridge kernels and two BLAS threads. (glibc's non-FMA libm cannot be: MuJoCo itself then
    integrates differently; see docs/reproduction.md.)"""
    env = dict(os.environ, ATEN_CPU_CAPABILITY="default", NPY_DISABLE_CPU_FEATURES="AVX2 FMA3 AVX F16C X86_V3",
               OPENBLAS_CORETYPE="Sandybridge", OPENBLAS_NUM_THREADS="2")
    out = subprocess.run([sys.executable, "-m", "ditree_gym.digests", "--plans", "Narrow", "Boxes3", "RandHugeEasy",
                          "--car-plans", "Narrow", "RaceTrack", "--fusions", "Narrow"], env=env, cwd=ROOT,
                         capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    report = json.loads(out.stdout)
    assert report["checked"] == 6 and report["differ"] == []


def test_the_committed_fused_results_are_the_fusions_of_the_table(table):
    """A re-fused length compared with a committed one: the table's fusions are made here (the test
    above) and must be the study's committed fused trajectories, bit for bit."""
    import numpy as np

    for scenario in digests.FUSIONS:
        stem = digests.POOL_ROOT / scenario / "hgraph"
        committed = json.loads(stem.with_suffix(".json").read_text())
        with np.load(stem.with_suffix(".npz")) as data:
            actions = data["actions"].astype(np.float64)
        entry = table[f"fusion:{scenario}"]
        assert digests.actions_digest(actions) == entry.sha256, scenario
        assert round(committed["length"], 9) == entry.length and len(actions) == entry.steps


def test_a_changed_digest_is_named(table):
    e = table["plan:Narrow"]
    other = digests.Entry(e.kind, e.scenario, "0" * 64, e.steps, e.length)
    bad = digests.compare([other, digests.Entry("plan", "Nowhere", "1" * 64, 1, 1.0)], table)
    car = table["car-plan:Narrow"]
    assert digests.compare([digests.Entry(car.kind, car.scenario, "2" * 64, car.steps, car.length)], table)[0].startswith(
        "car-plan:Narrow: actions 2222")
    assert len(bad) == 2 and bad[0].startswith("plan:Narrow: actions 0000") and "not in the table" in bad[1]
