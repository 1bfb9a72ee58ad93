"""The study's planning (ditree_gym.study.planning): local and Ray backends plan the same candidates bit for
bit, a rerun plans nothing, a damaged candidate alone is replanned, and bad settings are refused
before anything is planned.

A tiny study: the factorial pool (15 candidates, learned sampler) on Narrow at 2 edges each.
"""

import hashlib
import shutil
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from ditree_gym.planners.results import PlanResult
from ditree_gym.study import StudyError, plan_study

SCENARIO = "Narrow"
ITERATIONS = 2
N_CANDIDATES = 15


@pytest.fixture(autouse=True)
def _keep_torch_threads():
    # workers=1 plans in this process with one torch thread; give the other tests theirs back.
    import torch

    n = torch.get_num_threads()
    yield
    torch.set_num_threads(n)


def candidate_stems(folder: Path) -> list[Path]:
    return sorted(p.with_suffix("") for p in (folder / SCENARIO).glob("*.npz") if not p.name.startswith("."))


def checksums(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted((folder / SCENARIO).iterdir()) if p.suffix in (".npz", ".json")}


def files_under(root: Path) -> set[Path]:
    return {p for p in Path(root).rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def local_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    t0 = time.perf_counter()
    res = plan_study("factorial", out, scenarios=[SCENARIO], iterations=ITERATIONS, workers=2, progress=False)
    print(f"local study: {time.perf_counter() - t0:.1f} s")
    return out, res


def test_local_study_plans_every_candidate_and_a_rerun_plans_none(local_study):
    out, res = local_study
    folder = Path(res["folder"])
    assert folder == out / "factorial"
    assert (res["planned"], res["reused"], res["total"], res["interrupted"]) == (N_CANDIDATES, 0, N_CANDIDATES, False)
    stems = candidate_stems(folder)
    assert len(stems) == N_CANDIDATES
    assert all(s.with_name(s.name + ".json").is_file() for s in stems)
    assert not [p for p in (folder / SCENARIO).iterdir() if p.name.startswith(".")]  # no temporaries left
    assert len((folder / "progress.jsonl").read_text().splitlines()) == N_CANDIDATES
    before = checksums(folder)
    again = plan_study("factorial", out, scenarios=[SCENARIO], iterations=ITERATIONS, workers=2, progress=False)
    assert (again["planned"], again["reused"], again["interrupted"]) == (0, N_CANDIDATES, False)
    assert checksums(folder) == before  # nothing rewritten


def test_ray_backend_plans_the_same_candidates_as_the_local_one(local_study, tmp_path):
    pytest.importorskip("ray")  # in the test extra: CI runs this
    out, _ = local_study
    t0 = time.perf_counter()
    res = plan_study("factorial", tmp_path, scenarios=[SCENARIO], iterations=ITERATIONS, workers=2, backend="ray",
                     progress=False)
    print(f"ray study: {time.perf_counter() - t0:.1f} s")
    assert (res["planned"], res["reused"], res["interrupted"]) == (N_CANDIDATES, 0, False)
    local, ray_stems = candidate_stems(out / "factorial"), candidate_stems(tmp_path / "factorial")
    assert [s.name for s in ray_stems] == [s.name for s in local] and len(local) == N_CANDIDATES
    for a, b in zip(local, ray_stems):
        ra, rb = PlanResult.load(a), PlanResult.load(b)  # states (and xy) rebuilt by replay
        assert np.array_equal(ra.actions, rb.actions), a.name
        assert np.array_equal(ra.snapshots, rb.snapshots), a.name
        assert ra.length == rb.length and ra.status == rb.status, a.name
    import ray

    assert not ray.is_initialized()  # the runner shut down the instance it started


def test_unreachable_ray_address_is_refused_quickly(tmp_path):
    pytest.importorskip("ray")
    with socket.socket() as s:  # a port where nothing listens
        s.bind(("127.0.0.1", 0))
        free_port = s.getsockname()[1]
    for address in ("127.0.0.1:1", f"127.0.0.1:{free_port}"):
        t0 = time.perf_counter()
        with pytest.raises(StudyError, match=f"cannot reach the Ray cluster at '{address}'"):
            plan_study("factorial", tmp_path, scenarios=[SCENARIO], iterations=ITERATIONS, backend="ray",
                       address=address, progress=False)
        assert time.perf_counter() - t0 < 15  # ray.init itself retries such an address for many minutes
    with pytest.raises(StudyError, match="bad Ray address 'nonsense'"):
        plan_study("factorial", tmp_path, scenarios=[SCENARIO], iterations=ITERATIONS, backend="ray",
                   address="nonsense", progress=False)
    assert files_under(tmp_path) == set()  # refused before the study folder was claimed


@pytest.mark.parametrize("kwargs, message", [
    ({"backend": "dask"}, "unknown backend 'dask'"),
    ({"study": "nope"}, "unknown planned study 'nope'"),
    ({"scenarios": ["Nowhere"]}, "unknown scenario 'Nowhere'"),
    ({"scenarios": [SCENARIO, SCENARIO]}, f"scenario '{SCENARIO}' given more than once"),
    ({"scenarios": []}, "no scenarios given"),
    ({"iterations": None, "budget": 0}, "time budget must be a positive number of seconds, got 0"),
    ({"iterations": None, "budget": -5.0}, "time budget must be a positive number of seconds, got -5"),
    ({"iterations": 0}, "iteration budget must be a positive integer, got 0"),
    ({"workers": 0}, "workers must be a positive integer, got 0"),
    ({"workers": -1}, "workers must be a positive integer"),
    ({"workers": 1.5}, "workers must be a positive integer"),
    ({"address": "127.0.0.1:6379"}, "only used with the ray backend"),
    ({"clock": "sundial"}, "budget clock must be one of .*, got 'sundial'"),
])
def test_bad_settings_are_refused_before_planning(tmp_path, kwargs, message):
    args = dict(study="factorial", scenarios=[SCENARIO], iterations=ITERATIONS, workers=1, backend="local")
    args.update(kwargs)
    study = args.pop("study")
    with pytest.raises(ValueError, match=message):  # StudyError is a ValueError
        plan_study(study, tmp_path, progress=False, **args)
    assert files_under(tmp_path) == set()  # refused before the study folder was even claimed


def test_folder_of_another_budget_is_refused_before_planning(local_study):
    out, _ = local_study
    before = {p: p.stat().st_mtime_ns for p in files_under(out)}
    with pytest.raises(StudyError, match=r"holds another study's results \(budget: folder has .*'iterations': 2"):
        plan_study("factorial", out, scenarios=[SCENARIO], iterations=ITERATIONS + 1, workers=1, progress=False)
    with pytest.raises(StudyError, match="holds another study's results"):
        plan_study("factorial", out, scenarios=[SCENARIO], budget=30, workers=1, progress=False)
    assert {p: p.stat().st_mtime_ns for p in files_under(out)} == before  # nothing written, nothing planned


def test_a_damaged_candidate_alone_is_replanned(local_study, tmp_path):
    src, _ = local_study
    out = tmp_path / "copy"
    shutil.copytree(src, out)
    folder = out / "factorial"
    stems = candidate_stems(folder)
    victim = stems[3]
    npz = victim.with_name(victim.name + ".npz")
    original = PlanResult.load(victim)
    before = checksums(folder)
    npz.write_bytes(npz.read_bytes()[:100])  # truncated, as a full disk or a killed copy leaves it
    with pytest.warns(UserWarning, match=victim.name):
        res = plan_study("factorial", out, scenarios=[SCENARIO], iterations=ITERATIONS, workers=1, progress=False)
    assert (res["planned"], res["reused"], res["interrupted"]) == (1, N_CANDIDATES - 1, False)
    after = checksums(folder)
    assert set(after) == set(before)
    changed = {k for k in before if after[k] != before[k]}
    assert changed <= {npz.name, victim.name + ".json"}  # every other candidate untouched
    again = PlanResult.load(victim)
    assert np.array_equal(again.actions, original.actions) and np.array_equal(again.snapshots, original.snapshots)
