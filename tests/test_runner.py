"""The generic runner (ditree_gym.runner): local backends, resume, the reuse rule, killed workers, byte identity.

The job functions are in ditree_gym/_testing.py, importable by spawned workers. Fast: no planning.
"""

import json
import os
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from ditree_gym import runner, store
from ditree_gym._io import content_check, npz_bytes, sha256_file
from ditree_gym.runner import Job

PRODUCT = "ditree_gym._testing:product"


def jobs(seeds, **kwargs):
    return [Job(f"Sc{s % 2}/s{s}", PRODUCT, {"seed": s, **kwargs}, {"seed": s, "tag": kwargs.get("tag", "t")})
            for s in seeds]


def files(folder: Path) -> dict:
    """relative path -> bytes of every product file (the progress log left out: it records times)."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != runner.PROGRESS_LOG}


def test_one_worker_in_process_writes_pairs_the_log_and_yields_each_job(tmp_path):
    out = tmp_path / "out"
    done = list(runner.run(jobs(range(3)), out, progress=False, describe=lambda job, sc: {"seed": sc["seed"]}))
    assert [d.job.key for d in done] == ["Sc0/s0", "Sc1/s1", "Sc0/s2"] and not any(d.reused for d in done)
    assert {d.info["pid"] for d in done} == {os.getpid()}
    for d in done:
        meta = json.loads((out / f"{d.job.key}.json").read_text())
        assert meta == d.sidecar and content_check(meta) is True
        assert meta["arrays"]["sha256"] == sha256_file(out / f"{d.job.key}.npz")
        assert meta["arrays"]["shapes"] == {"x": [5, 3], "i": [5]} and meta["arrays"]["file"] == f"s{d.job.kwargs['seed']}.npz"
        with np.load(out / f"{d.job.key}.npz", allow_pickle=False) as z:
            x = np.random.default_rng(d.job.kwargs["seed"]).standard_normal((5, 3))
            assert np.array_equal(z["x"], x) and meta["sum"] == float(x.sum())
    log = [json.loads(line) for line in (out / runner.PROGRESS_LOG).read_text().splitlines()]
    assert [r["key"] for r in log] == ["Sc0/s0", "Sc1/s1", "Sc0/s2"] and [r["seed"] for r in log] == [0, 1, 2]


def test_two_workers_write_the_same_bytes_as_one(tmp_path):
    one = runner.run_all(jobs(range(6)), tmp_path / "one", progress=False)
    time.sleep(1.1)  # another second: a zip timestamp of the time of writing would show
    two = runner.run_all(jobs(range(6)), tmp_path / "two", workers=2, progress=False)
    assert one["made"] == two["made"] == 6
    assert {d.info["pid"] for d in two["done"]} - {os.getpid()}, "the 2-worker run ran in this process"
    a, b = files(tmp_path / "one"), files(tmp_path / "two")
    assert len(a) == 12 and a == b


def test_npz_bytes_are_deterministic_and_numpy_reads_them():
    arrays = {"a": np.arange(7.0), "b": np.eye(3, dtype=np.float32)}
    first = npz_bytes(arrays)
    time.sleep(1.1)
    assert npz_bytes(arrays) == first
    import io

    with np.load(io.BytesIO(first), allow_pickle=False) as z:
        assert z.files == ["a", "b"] and np.array_equal(z["b"], arrays["b"]) and z["b"].dtype == np.float32
    with pytest.raises(ValueError):
        npz_bytes({"o": np.array([{}], dtype=object)})  # never pickles


def test_resume_reuses_what_is_saved_and_makes_only_the_rest(tmp_path):
    out = tmp_path / "out"
    runner.run_all(jobs(range(3)), out, progress=False)
    before = {k: (v, (out / k).stat().st_mtime_ns) for k, v in files(out).items()}
    res = runner.run_all(jobs(range(5)), out, progress=False)
    assert res["made"] == 2 and res["reused"] == 3 and res["total"] == 5
    assert [d.job.key for d in res["done"] if d.reused] == ["Sc0/s0", "Sc1/s1", "Sc0/s2"]  # reused first
    assert all(d.sidecar["seed"] == d.job.kwargs["seed"] for d in res["done"])
    assert {k: (v, (out / k).stat().st_mtime_ns) for k, v in files(out).items() if k in before} == before
    assert runner.run_all(jobs(range(5)), out, progress=False)["made"] == 0


def test_json_only_products_are_written_and_reused(tmp_path):
    rows = [Job(f"rows/r{s}", "ditree_gym._testing:row", {"seed": s}, {"seed": s}) for s in range(3)]
    assert runner.run_all(rows, tmp_path, progress=False)["made"] == 3
    assert sorted(p.name for p in (tmp_path / "rows").iterdir()) == ["r0.json", "r1.json", "r2.json"]
    again = runner.run_all(rows, tmp_path, progress=False)
    assert again["reused"] == 3 and again["done"][2].sidecar["value"] == 1.0


def test_damaged_products_are_named_and_made_again(tmp_path):
    out = tmp_path / "out"
    runner.run_all(jobs(range(4)), out, progress=False)
    good = files(out)
    meta = json.loads((out / "Sc0/s0.json").read_text())
    (out / "Sc0/s0.json").write_text(json.dumps(dict(meta, sum=1.0)))  # edited: its checksum differs
    (out / "Sc1/s1.npz").write_bytes(b"not an npz")  # mixed pair: the recorded SHA-256 differs
    (out / "Sc0/s2.json").unlink()  # a lone npz: an interrupted save
    (out / "Sc1/s3.json").write_text("{not json")
    (out / "Sc1/.s3.ditree-tmp-abc.json").write_text("a killed write's temporary")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = runner.run_all(jobs(range(4)), out, progress=False)
    text = " | ".join(str(w.message) for w in caught)
    assert res["made"] == 4, text
    for what in ("edited after it was saved", "checksum differs", "interrupted save", "not valid JSON"):
        assert what in text, (what, text)
    assert files(out) == good  # made again, byte for byte; the temporary removed


def test_another_identity_is_refused_before_anything_runs_or_redone_when_stale(tmp_path):
    out = tmp_path / "out"
    runner.run_all(jobs(range(2)), out, progress=False)
    other = jobs(range(3), tag="other")
    with pytest.raises(runner.ProductClash, match=r"Sc0/s0.json is another job's product \(tag: saved 't', now 'other'\)"):
        runner.run(other, out, progress=False)
    assert not (out / "Sc0/s2.json").exists()  # refused before anything ran
    res = runner.run_all(other, out, progress=False, stale="redo")
    assert res["made"] == 3 and json.loads((out / "Sc0/s0.json").read_text())["tag"] == "other"


def test_identity_is_a_nested_subset_and_none_matches_absent():
    sc = {"params": {"seed": 1, "rs": None, "x": [1, 2]}, "f": 2}
    assert store.mismatch({"params": {"seed": 1, "x": (1, 2), "anytime": None}}, sc) == {}
    assert store.mismatch({"params": {"seed": 2}, "g": None}, sc) == {"params.seed": (1, 2)}
    # exact: a dict under an identity key must be equal whole (a saved row of more inputs is another row)
    inputs = {"inputs": {"a": "1"}}
    assert store.mismatch(inputs, {"inputs": {"a": "1", "b": "2"}}) == {}
    assert store.mismatch(inputs, {"inputs": {"a": "1", "b": "2"}}, exact=True) == {
        "inputs": ({"a": "1", "b": "2"}, {"a": "1"})}
    assert store.mismatch(inputs, {"inputs": {"a": "1"}, "row": 3}, exact=True) == {}


def test_a_product_without_its_jobs_identity_is_refused(tmp_path):
    job = Job("a", "ditree_gym._testing:no_identity", {"seed": 1}, {"seed": 1})
    with pytest.raises(runner.RunnerError, match="does not record its identity"):
        runner.run_all([job], tmp_path, progress=False)
    assert not (tmp_path / "a.json").exists()


@pytest.mark.parametrize("bad, match", [
    ([Job("../x", PRODUCT, {"seed": 1})], "inside the output folder"),
    ([Job("/abs", PRODUCT, {"seed": 1})], "inside the output folder"),
    ([Job("a/.hidden", PRODUCT, {"seed": 1})], "starting with a dot"),
    ([Job("a", PRODUCT, {"seed": 1}), Job("a", PRODUCT, {"seed": 2})], "two jobs have the key 'a'"),
    ([Job("a", "ditree_gym._testing:nope", {})], "has no 'nope'"),
    ([Job("a", "no_such_module_xyz:f", {})], "cannot import"),
    ([Job("a", "ditree_gym._testing.product", {})], "'module:function'"),
])
def test_bad_jobs_are_refused_before_anything_is_written(tmp_path, bad, match):
    with pytest.raises(runner.RunnerError, match=match):
        runner.run(bad, tmp_path / "out")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("options, match", [
    ({"workers": 0}, "positive integer"), ({"workers": 10**4}, "CPUs"), ({"backend": "mpi"}, "unknown backend"),
    ({"address": "127.0.0.1:1"}, "only used with the ray backend"), ({"stale": "maybe"}, "stale"),
])
def test_bad_settings_are_refused(tmp_path, options, match):
    with pytest.raises(runner.RunnerError, match=match):
        runner.run(jobs([1]), tmp_path / "out", **options)


def test_a_jobs_own_error_is_raised_as_itself_naming_the_job_and_earlier_ones_are_kept(tmp_path):
    js = jobs([0]) + [Job("bad", "ditree_gym._testing:fails", {"seed": 7})] + jobs([2])
    with pytest.raises(ValueError, match="job 7 fails on purpose") as info:
        runner.run_all(js, tmp_path, progress=False)
    assert any("'bad'" in note for note in getattr(info.value, "__notes__", []))
    assert (tmp_path / "Sc0/s0.json").exists() and not (tmp_path / "Sc0/s2.json").exists()


def test_ctrl_c_stops_keeping_every_finished_job(tmp_path):
    js = jobs([0, 1]) + [Job("stop", "ditree_gym._testing:interrupt", {"seed": 0})] + jobs([3])
    res = runner.run_all(js, tmp_path, progress=False)
    assert res["interrupted"] and res["made"] == 2 and res["total"] == 4
    assert (tmp_path / "Sc1/s1.json").exists() and not (tmp_path / "Sc1/s3.json").exists()
    assert runner.run_all(js[:2] + js[3:], tmp_path, progress=False)["made"] == 1  # a rerun resumes


def test_shared_blobs_are_loaded_once_per_process(tmp_path):
    blob = tmp_path / "checkpoint.bin"
    blob.write_bytes(b"three small words")
    res = runner.run_all(jobs(range(4), blob="ckpt"), tmp_path / "one", shared={"ckpt": blob}, progress=False)
    assert [d.info["fetched"] for d in res["done"]] == [["ckpt"], [], [], []]
    assert {d.sidecar["blob_words"] for d in res["done"]} == {3}
    two = runner.run_all(jobs(range(6), blob="ckpt"), tmp_path / "two", shared={"ckpt": b"three small words"},
                         workers=2, progress=False)
    per_pid: dict = {}
    for d in two["done"]:
        per_pid.setdefault(d.info["pid"], []).extend(d.info["fetched"])
    assert all(v == ["ckpt"] for v in per_pid.values()), per_pid  # once per worker process, not per job
    assert files(tmp_path / "one") == {k: v for k, v in files(tmp_path / "two").items() if k in files(tmp_path / "one")}
    with pytest.raises(runner.RunnerError, match="no shared blob 'ckpt'"):
        runner.run_all(jobs([9], blob="ckpt"), tmp_path / "three", progress=False)


def test_no_pool_is_started_when_everything_is_saved(tmp_path, monkeypatch):
    runner.run_all(jobs(range(2)), tmp_path, progress=False)
    import multiprocessing.process

    def no_process(self):
        raise AssertionError("a worker process was started for nothing")

    monkeypatch.setattr(multiprocessing.process.BaseProcess, "start", no_process)
    assert runner.run_all(jobs(range(2)), tmp_path, workers=2, progress=False)["reused"] == 2


# ----- a worker killed mid-job (a subprocess, with a timeout: a hang fails instead of hanging) ------------

_DRIVER = '''
import json, sys, warnings
from ditree_gym import runner
from ditree_gym.runner import Job
scratch, out, always = sys.argv[1], sys.argv[2], sys.argv[3] == "1"
jobs = [Job(f"ok{s}", "ditree_gym._testing:product", {"seed": s}, {"seed": s}) for s in (1, 2)]
jobs.insert(1, Job("victim", "ditree_gym._testing:die_once", {"seed": 5, "marker": scratch + "/tried", "always": always},
                   {"seed": 5}))
jobs.append(Job("ok3", "ditree_gym._testing:product", {"seed": 3}, {"seed": 3}))
done, error = [], None
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    try:
        for d in runner.run(jobs, out, workers=2, progress=False):
            done.append(d.job.key)
    except runner.RunnerError as err:
        error = str(err)
print(json.dumps({"done": done, "error": error, "warnings": [str(w.message) for w in caught]}))
'''


def _killer(tmp_path: Path, always: bool) -> dict:
    out = tmp_path / "out"
    t0 = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, "-c", _DRIVER, str(tmp_path), str(out), "1" if always else "0"],
                              capture_output=True, text=True, timeout=120, env=dict(os.environ, OMP_NUM_THREADS="1"))
    except subprocess.TimeoutExpired:
        pytest.fail("the local pool hung after its worker was killed")
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    res["took"], res["out"] = time.perf_counter() - t0, out
    return res


def test_a_killed_worker_loses_nothing_its_job_runs_again(tmp_path):
    res = _killer(tmp_path, always=False)
    assert res["error"] is None and sorted(res["done"]) == ["ok1", "ok2", "ok3", "victim"]  # each once
    assert any("victim" in w and "fresh pool" in w for w in res["warnings"]), res["warnings"]
    assert sorted(p.name for p in res["out"].glob("*.json")) == ["ok1.json", "ok2.json", "ok3.json", "victim.json"]
    print(f"killed worker, job run again: {res['took']:.1f} s")


def test_a_job_that_always_kills_its_worker_is_named_after_bounded_restarts(tmp_path):
    res = _killer(tmp_path, always=True)
    assert sorted(res["done"]) == ["ok1", "ok2", "ok3"]
    assert f"died (killed, or out of memory?) {runner.POOL_RESTARTS + 1} times" in res["error"]
    assert "victim" in res["error"] and "ok1" not in res["error"] and "rerun" in res["error"]
    assert not (res["out"] / "victim.json").exists() and (res["out"] / "ok3.json").exists()
    print(f"always-killed worker, named: {res['took']:.1f} s")
