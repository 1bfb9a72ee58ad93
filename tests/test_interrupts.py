"""Real interrupts of the command line: Ctrl-C (SIGINT) and SIGTERM stop `ditree-gym study` and
`ditree-gym plan` with exit status 130, keep every finished candidate, and a rerun completes the
run without touching those files or planning anything twice.

Each test starts the CLI in a subprocess, waits until two candidates are saved, signals it, then
reruns it to completion (the factorial pool on Narrow at 3 edges: 15 candidates).
"""

import hashlib
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ditree_gym.agents import make_agent

SCENARIO = "Narrow"
ITERATIONS = "3"
LABELS = sorted(c.label for c in make_agent("factorial").candidates())
SIDECARS = ("summary.json", "study.json")  # json files in a result folder that are not candidates

pytestmark = pytest.mark.skipif(not hasattr(os, "killpg"), reason="POSIX signals")


def _env() -> dict:
    # One torch thread (the CLI's default too), so that beside other load the runs stay quick.
    return dict(os.environ, MUJOCO_GL="egl", OMP_NUM_THREADS="1")


def _interruptible() -> None:
    # A test run started in the background (`cmd &`, nohup, some CI runners) inherits SIGINT ignored,
    # and Python then never turns Ctrl-C into KeyboardInterrupt: give the CLI a terminal's default.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(args: list[str], tmp: Path, tag: str) -> tuple[subprocess.Popen, Path]:
    """The CLI in its own process group (so that a Ctrl-C can reach it and its workers, as a terminal's does)."""
    log = tmp / f"{tag}.log"
    proc = subprocess.Popen([sys.executable, "-m", "ditree_gym", *args, "--no-progress"], cwd=tmp, env=_env(),
                            stdout=open(log, "w"), stderr=subprocess.STDOUT, start_new_session=True,
                            preexec_fn=_interruptible)
    return proc, log


def finished(folder: Path) -> dict[str, str]:
    """sha256 of each saved candidate file (a candidate is finished once its .json sidecar exists)."""
    labels = [p.name[:-5] for p in folder.glob("*.json") if p.name not in SIDECARS and not p.name.startswith(".")]
    out = {}
    for label in labels:
        for ext in (".npz", ".json"):
            p = folder / (label + ext)
            out[p.name] = hashlib.sha256(p.read_bytes()).hexdigest()  # a sidecar without its arrays fails here
    return out


def n_finished(folder: Path) -> int:
    return sum(1 for p in folder.glob("*.json") if p.name not in SIDECARS and not p.name.startswith("."))


def kill_group(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def interrupt_after_two(args: list[str], folder: Path, tmp: Path, sig: int, group: bool) -> tuple[dict, str]:
    """Run the CLI, signal it once two candidates are saved; the finished files' checksums and its output."""
    proc, log = start(args, tmp, "first")
    try:
        deadline = time.monotonic() + 60
        while n_finished(folder) < 2:
            assert proc.poll() is None, f"exited with {proc.returncode} before two candidates:\n{log.read_text()}"
            assert time.monotonic() < deadline, f"no two candidates within 60 s:\n{log.read_text()}"
            time.sleep(0.02)
        (os.killpg if group else os.kill)(proc.pid, sig)
        t0 = time.monotonic()
        rc = proc.wait(timeout=30)
        stop = time.monotonic() - t0
    finally:
        kill_group(proc)
    text = log.read_text()
    assert rc == 130, f"exit status {rc} after {signal.Signals(sig).name}:\n{text}"
    assert "interrupted" in text
    assert stop < 20, f"took {stop:.1f} s to stop"
    done = finished(folder)
    assert 2 <= len(done) // 2 < len(LABELS), text  # interrupted part-way, both files of each kept
    return done, text


def complete(args: list[str], tmp: Path) -> str:
    proc, log = start(args, tmp, "second")
    try:
        rc = proc.wait(timeout=120)
    finally:
        kill_group(proc)
    text = log.read_text()
    assert rc == 0, f"rerun exit status {rc}:\n{text}"
    return text


def assert_complete_and_kept(folder: Path, before: dict) -> None:
    after = finished(folder)
    assert {k: after.get(k) for k in before} == before  # the earlier files are byte for byte the same
    names = sorted(p.name for p in folder.iterdir() if p.suffix in (".npz", ".json") and p.name not in SIDECARS)
    assert names == sorted([f"{label}.json" for label in LABELS] + [f"{label}.npz" for label in LABELS])
    assert not [p.name for p in folder.iterdir() if p.name.startswith(".")]  # no temporaries left behind


def study_row(text: str) -> dict:
    rows = [json.loads(line) for line in text.splitlines() if line.startswith('{"folder"')]
    assert len(rows) == 1, text
    return rows[0]


NO_RAY = pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="needs ray (the test extra has it)")


@pytest.mark.parametrize("sig, group, workers, backend", [
    (signal.SIGINT, True, "1", "local"),    # Ctrl-C in a terminal: the whole process group gets it
    (signal.SIGTERM, False, "2", "local"),  # a scheduler's / `kill`'s SIGTERM: the parent only, which stops its pool
    # Ray: ray.init replaced the CLI's SIGTERM handler by sys.exit (exit status 15, or -6 when Ray
    # aborted on the way out), and cancelling the dying tasks of a local instance crashed Ray's task
    # manager on Ctrl-C (exit status 1, Ray's processes left running).
    pytest.param(signal.SIGTERM, False, "2", "ray", marks=NO_RAY),
    pytest.param(signal.SIGINT, True, "2", "ray", marks=NO_RAY),
], ids=["sigint-1-worker", "sigterm-2-workers", "sigterm-ray", "sigint-ray"])
def test_study_interrupted_then_resumed(tmp_path, sig, group, workers, backend):
    args = ["study", "factorial", "--scenarios", SCENARIO, "--iterations", ITERATIONS, "--workers", workers,
            "--backend", backend, "--out", str(tmp_path / "out")]
    folder = tmp_path / "out" / "factorial" / SCENARIO
    before, text = interrupt_after_two(args, folder, tmp_path, sig, group)
    first = study_row(text)
    assert first["interrupted"] is True and first["planned"] <= len(before) // 2
    second = study_row(complete(args, tmp_path))
    # Nothing finished is planned again, everything else is planned once.
    assert (second["reused"], second["planned"]) == (len(before) // 2, len(LABELS) - len(before) // 2)
    assert second["interrupted"] is False
    assert_complete_and_kept(folder, before)


@pytest.mark.parametrize("sig, group", [(signal.SIGINT, True), (signal.SIGTERM, False)], ids=["sigint", "sigterm"])
def test_plan_interrupted_writes_its_summary_then_resumes(tmp_path, sig, group):
    out = tmp_path / "out"
    args = ["plan", "--scenario", SCENARIO, "--agent", "factorial", "--iterations", ITERATIONS, "--no-video",
            "--out", str(out)]
    folder = out / SCENARIO
    before, _ = interrupt_after_two(args, folder, tmp_path, sig, group)
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["agent"] == "factorial"
    listed = [r["label"] for r in summary["results"]]
    saved = {name[:-5] for name in before if name.endswith(".json")}
    assert summary["candidates"] == len(listed) and len(listed) == len(set(listed))
    # Every listed candidate is saved; a candidate saved in the instant before the signal may be unlisted.
    assert set(listed) <= saved and len(listed) >= len(saved) - 1
    complete(args, tmp_path)
    assert_complete_and_kept(folder, before)
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["interrupted"] is False and summary["candidates"] == len(LABELS)
    assert sorted(r["label"] for r in summary["results"]) == LABELS
    for r in summary["results"]:  # the summary is the files' results
        side = json.loads((folder / f"{r['label']}.json").read_text())
        assert (r["length"], r["status"], r["steps"], r["params"]) == (side["length"], side["status"], side["steps"],
                                                                         side["params"])
