"""The benchmarks' own logic (:mod:`ditree_gym.bench`; benchmarks/*.py are thin scripts over it):
the peers benchmark's per-planner seeds, its clock, its compact resumable runs."""

import importlib.util
import json
from pathlib import Path

import pytest
from conftest import SMALL_MAP

from ditree_gym import store
from ditree_gym._io import SIDECAR_SHA256, content_sha256
from ditree_gym.bench import ompl_steps, peer_pools, peers
from ditree_gym.envs.scenarios import make_scenario
from ditree_gym.planners import Budget, KinodynamicRRT, UniformControlProposer

TINY = make_scenario(SMALL_MAP, (1, 1), (1, 2), name="Tiny")


def test_planner_seeds_are_parsed_and_bad_ones_named():
    planners = ["ditree", "ompl-rrt"]
    assert peers.parse_planner_seeds(["ompl-rrt=42", "ditree=1,2"], planners) == {"ompl-rrt": [42], "ditree": [1, 2]}
    for bad, message in ((["ompl-kpiece=42"], "PLANNER one of"), (["ompl-rrt"], "expected PLANNER=SEED"),
                         (["ompl-rrt=x"], "integers"), (["ompl-rrt=1,1"], "distinct"),
                         (["ompl-rrt=1", "ompl-rrt=2"], "twice")):
        with pytest.raises(ValueError, match=message):
            peers.parse_planner_seeds(bad, planners)


def test_times_are_read_on_the_budgets_clock():
    res = KinodynamicRRT(TINY, UniformControlProposer(), seed=1).plan(Budget(60, 400, "cpu"))
    assert res.success
    cpu_tts, cpu_search = res.clock_times("cpu")
    wall_tts, _ = res.clock_times("wall")
    assert cpu_tts == res.stats["cpu_time_to_solution"] and 0 < cpu_tts <= res.stats["cpu_time"]
    assert wall_tts == res.time_to_solution and 0 < cpu_search <= res.stats["cpu_time"]
    # A run saved before the CPU time to solution was recorded has none: an error, never a wall time.
    res.stats.pop("cpu_time_to_solution")
    with pytest.raises(ValueError, match="CPU time"):
        res.clock_times("cpu")


def test_the_peers_benchmark_saves_compact_runs_and_resumes_them(tmp_path, capsys):
    out = tmp_path / "peers"
    args = ["--planners", "rrt", "--scenarios", "Shapes2", "--seeds", "5", "--budget", "1", "--clock", "cpu",
            "--workers", "1", "--out", str(out)]
    assert peers.main(args) == 0
    capsys.readouterr()
    side = json.loads((out / "runs" / "rrt" / "Shapes2" / "seed5-dgb0.05.json").read_text())
    assert side["arrays"]["compact"] is True and side["params"]["budget_clock"] == "cpu"
    row = json.loads((out / "peers.json").read_text())["runs"][0]
    assert row["clock"] == "cpu" and row["planner"] == "rrt" and row["seed"] == 5
    assert (out / "profile.png").is_file() and (out / "ompl" / "Shapes2.log").is_file()
    assert peers.main(args) == 0  # resumed: nothing planned again
    assert "1 runs already in" in capsys.readouterr().err
    assert peers.main(args + ["--planner-seeds", "rrt=5,6"]) == 0  # seed 6 is new, seed 5 resumed
    assert "1 runs already in" in capsys.readouterr().err
    assert (out / "runs" / "rrt" / "Shapes2" / "seed6-dgb0.05.json").is_file()
    summary = (out / "summary.md").read_text()
    assert "rrt: seeds [5, 6] only" in summary and "CPU seconds" in summary


def test_the_ompl_log_is_read_by_ompls_own_benchmark_reader(tmp_path):
    """The ``ompl/<scenario>.log`` files are for OMPL's tools: its reader must load them into the Planner
    Arena database with every run and the values we wrote, a success's time being its time to solution."""
    import sqlite3

    from ompl import tools  # in the test extra, so CI reads the log as a user would

    def row(planner, seed, success):
        return {"planner": planner, "scenario": "Tiny", "seed": seed, "success": success, "status": "solved" if success
                else "budget", "time_to_solution": 3.5 if success else None, "search_s": 9.0, "wall_time": 10.0,
                "length": 12.25 if success else None, "length_over_bound": 1.5 if success else None,
                "iterations": 100 + seed, "tree_size": 50, "env_steps": 4000, "env_steps_per_s": 444.4}

    rows = [row("ditree", 1, True), row("ditree", 2, False), row("ompl-est", 1, False)]
    log = tmp_path / "Tiny.log"
    log.write_text(peers.ompl_log("Tiny", rows, ["ditree", "rrt", "ompl-est"], {"clock": "cpu", "workers": 2,
                                                                                "budget": 120}))
    db = tmp_path / "peers.db"
    tools.readBenchmarkLog(str(db), [str(log)], False)
    with sqlite3.connect(db) as con:
        got = con.execute("SELECT p.name, r.seed, r.solved, r.time, r.solution_length, r.iterations, r.status "
                          "FROM runs r JOIN plannerConfigs p ON r.plannerid = p.id ORDER BY p.name, r.seed").fetchall()
        experiment = con.execute("SELECT name, timelimit, totaltime, runcount, budgetclock FROM experiments").fetchall()
    assert got == [("control_EST", 1, 0, 9.0, None, 101, "budget"),  # an unsolved run's time is its search time
                   ("ditree_flow", 1, 1, 3.5, 12.25, 101, "solved"),
                   ("ditree_flow", 2, 0, 9.0, None, 102, "budget")]  # rrt had no runs: not in the log
    assert experiment == [("Tiny", 120.0, 30.0, 2, "cpu")]  # total: the runs' elapsed seconds


def test_peer_pools_fuse_committed_runs_and_reuse_a_row_only_while_it_is_current(tmp_path, monkeypatch, capsys):
    import shutil

    import ditree_gym.hybrid

    committed = Path(__file__).resolve().parent.parent / "results" / "peers" / "runs" / "ditree" / "Shapes2"
    peers_dir = tmp_path / "peers"
    shutil.copytree(committed, peers_dir / "runs" / "ditree" / "Shapes2")
    args = ["--peers", str(peers_dir), "--planners", "ditree", "--out", str(tmp_path / "pools")]
    assert peer_pools.main(args) == 0
    saved = tmp_path / "pools" / "rows" / "ditree-Shapes2.json"
    row = json.loads(saved.read_text())["row"]
    assert row["candidates"] == 3 and row["hgraph_over_bound"] <= row["best_over_bound"]
    assert row["fallback"] == bool(row["fallback_reason"])
    # Shortcutting never lengthens what it is given (it keeps the input when no shortcut verifies).
    assert row["shortcut_over_bound"] <= row["best_over_bound"] and row["hgraph_shortcut_over_bound"] <= row["hgraph_over_bound"]
    csv_header = (tmp_path / "pools" / "peer_pools.csv").read_text().splitlines()[0]
    assert csv_header.split(",") == peer_pools.COLUMNS

    def no_fusion(*a, **k):
        raise AssertionError("fused again")

    monkeypatch.setattr(ditree_gym.hybrid, "hybridize", no_fusion)
    assert peer_pools.main(args) == 0  # current: read back, not fused again
    capsys.readouterr()
    older = json.loads(saved.read_text())
    older.pop(SIDECAR_SHA256)  # written as the committed rows were, before sidecars had a checksum: unsealed
    saved.write_text(json.dumps(older))
    with pytest.raises(store.Unsealed, match=r"ditree-gym seal"):  # refused, not made again over it
        peer_pools.main(args)
    older["format"] = peer_pools.ROW_FORMAT - 1  # a (sealed) row written before a field was added is made again
    saved.write_text(json.dumps(dict(older, **{SIDECAR_SHA256: content_sha256(older)})))
    with pytest.raises(AssertionError, match="fused again"):
        peer_pools.main(args)
    with pytest.raises(SystemExit):  # no peers benchmark there: a clear error, not a traceback
        peer_pools.main(["--peers", str(tmp_path / "nothing"), "--out", str(tmp_path / "pools")])
    assert "no runs/ folder" in capsys.readouterr().err


def test_the_ompl_steps_benchmark_accounts_for_every_simulated_step(tmp_path, capsys):
    out = tmp_path / "steps"
    assert ompl_steps.main(["--planners", "rrt", "kpiece", "--scenarios", "Narrow", "--budget", "2", "--workers", "1",
                       "--out", str(out)]) == 0
    rows = _read_csv(out / "ompl_steps.csv")
    assert [r["planner"] for r in rows] == ["rrt", "kpiece"]
    for r in rows:
        served, simulated = int(r["served_steps"]), int(r["simulated_steps"])
        assert 0 < served <= simulated and float(r["served_share"]) == round(served / simulated, 3)
        assert 0.0 <= float(r["first_step_failure_share"]) <= 1.0 and int(r["lookaheads"]) > 0
    assert "served / simulated" in (out / "ompl_steps.md").read_text()
    capsys.readouterr()
    with pytest.raises(SystemExit):
        ompl_steps.main(["--budget", "0", "--out", str(out)])
    assert "--budget must be positive" in capsys.readouterr().err
    with pytest.raises(ValueError, match="SST cannot be constructed"):  # named before any planning
        ompl_steps.main(["--planners", "sst", "--out", str(out)])


def _read_csv(path):
    import csv

    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _peer_row(planner, scenario, seed, tts):
    return {"planner": planner, "scenario": scenario, "seed": seed, "success": tts is not None, "time_to_solution": tts,
            "length_over_bound": 1.2 if tts is not None else None, "env_steps_per_s": 1000.0}


def test_the_peers_summary_compares_with_each_reference_and_keeps_unseen_mazes_apart():
    rows = [_peer_row("ditree", "Narrow", 1, 10.0), _peer_row("guided", "Narrow", 1, 2.0),
            _peer_row("ompl-est", "Narrow", 1, 40.0), _peer_row("ompl-est", "Narrow", 2, None),
            _peer_row("guided", "Unseen0-corridors", 1, 3.0), _peer_row("ditree", "Unseen0-corridors", 1, None)]
    planners = ["ditree", "guided", "ompl-est"]
    s = peers.summaries(rows, planners)
    assert s["planners"]["ditree"]["runs"] == 1 and s["planners"]["ompl-est"]["runs"] == 2  # unseen rows left out
    assert s["ditree_vs"]["guided"]["median_tts_ratio_peer_over_ditree"] == pytest.approx(0.2)
    assert s["guided_vs"]["ompl-est"]["median_tts_ratio_peer_over_guided"] == pytest.approx(20.0)
    assert s["guided_vs"]["ompl-est"]["success_pp_guided_minus_peer"] == pytest.approx(0.0)  # 1 of 1 paired run each
    assert s["unseen"]["planners"]["guided"]["solved"] == 1 and s["unseen"]["planners"]["ditree"]["solved"] == 0
    config = {"budget": 120.0, "scenarios": ["Narrow"], "seeds": [1, 2], "clock": "cpu", "workers": 1, "unseen": 1,
              "planners": planners, "unseen_planners": ["ditree", "guided"]}
    md = peers.summary_markdown(s, config)
    assert "| guided vs |" in md and "| DiTree vs |" in md and "**Unseen generated mazes** (1 mazes" in md
    assert "planners ditree, guided)" in md


def test_problem_names_resolve_to_registered_and_generated_mazes():
    from ditree_gym.bench import postprocess, speed

    assert peers.problem_scenario("Narrow").name == "Narrow"
    unseen = peers.problem_scenario("Unseen1")
    assert unseen.name == postprocess.unseen_scenario(1).name and unseen.name.startswith("Unseen1-")
    assert speed.problem_scenario("Unseen1").identity() == unseen.identity() and speed.problem_scenario("Narrow") == "Narrow"
    assert postprocess.problem_scenario(unseen.name).identity() == unseen.identity()  # its folder name resolves too
    for bad in ("UnseenX", "Unseen1-nostyle"):
        with pytest.raises(KeyError):
            peers.problem_scenario(bad)


def test_the_speed_table_summarises_unseen_mazes_apart():
    from ditree_gym.bench import speed

    def row(arm, sc, tts):
        return {"arm": arm, "scenario": sc, "seed": 1, "success": tts is not None, "tts_cpu": tts, "tts_wall": tts,
                "search_cpu": 5.0, "env_steps": 100, "rounds": 10, "length": 40.0}

    text = speed.table([row("rev1", "Narrow", 4.0), row("guided", "Narrow", 1.0), row("guided", "Unseen0", None)], 120)
    head, unseen = text.split("**unseen generated mazes**")
    assert "| guided | 1 | 1 | 1.0 | 1.0 | 1.0 |" in head
    assert "| guided | 1 | 0 | >120 | >120 | >120 |" in unseen and "| rev1 |" not in unseen.split("| scenario |")[0]


def test_bad_unseen_settings_are_named_before_anything_runs(tmp_path, capsys):
    for args, message in ((["--unseen", "1", "--unseen-planners", "ditree"], "--unseen-planners must be among --planners"),
                          (["--unseen", "99"], "--unseen must be between 0 and")):
        with pytest.raises(SystemExit):
            peers.main(["--planners", "rrt", "--out", str(tmp_path / "p"), *args])
        assert message in capsys.readouterr().err
    assert not (tmp_path / "p").exists()


def test_the_generated_mazes_are_planned_from_their_run_configuration(tmp_path, capsys):
    """Before: the peers' and the post-processing benchmark's unseen-maze jobs passed the scenario to the plan
    job a second time, which it no longer takes (TypeError in the first job); the RunConfig carries it."""
    from ditree_gym import runner
    from ditree_gym.bench import postprocess

    job = postprocess.pool_jobs(0, 0.5)[0]
    done = runner.run_all([job], tmp_path / "pp", workers=1, progress=False)["done"]
    assert [d.job.key for d in done] == [job.key] and done[0].sidecar["params"]["scenario"] == "Unseen0-corridors"
    assert peers.main(["--planners", "rrt", "--scenarios", "Narrow", "--seeds", "42", "--budget", "0.5", "--unseen",
                       "1", "--unseen-planners", "rrt", "--workers", "1", "--out", str(tmp_path / "p")]) == 0
    assert (tmp_path / "p" / "runs" / "rrt" / "Unseen0-corridors" / "seed42-dgb0.05.json").is_file()
    capsys.readouterr()


# ----- issue 30 (helper B): speed rows vouched for by a replan; settings named before any work -----

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


def _script(name: str):
    """``benchmarks/<name>.py`` as a module, so that its ``main`` runs in this process."""
    spec = importlib.util.spec_from_file_location(f"benchmark_script_{name}", BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_speed_row_records_its_actions_digest_and_verify_replans_it(tmp_path, capsys):
    """W7: a speed row stores no arrays; it records its actions' digest, and ``--verify`` replans it to
    where its clock stopped it, so that an edited number is caught whether or not a checksum is left."""
    from ditree_gym.bench import speed

    out = tmp_path / "speed"
    select = ["--arms", "rev2", "--scenarios", "Narrow", "--seeds", "42", "--unseen", "0", "--budget", "1",
              "--out", str(out)]
    assert speed.main(["--compare", *select]) == 0  # 1 CPU-s: stopped by its clock, an edge in flight
    path = out / "runs" / "rev2" / "Narrow" / "seed42.json"
    saved = json.loads(path.read_text())
    row = saved["row"]
    assert len(row["actions_sha256"]) == 64 and int(row["actions_sha256"], 16) >= 0
    capsys.readouterr()

    def verify_edited(checksum: bool, **edits) -> str:
        edited = json.loads(json.dumps(saved))
        edited["row"].update(edits)
        if not checksum:
            edited.pop(SIDECAR_SHA256)
        path.write_text(json.dumps(edited))
        assert speed.main(["--verify", "1", *select]) == 1
        return capsys.readouterr().out

    # The edit: a short solved path found at once. Refused on its face, before any replan.
    assert "edited after it was saved" in verify_edited(True, length=5.0)
    assert "a solved run's TTS 0.0 is not within" in verify_edited(False, success=True, tts_cpu=0.0, length=5.0)
    # A plausible length alone: the replan gives every other field again (its digest included), not this one.
    text = verify_edited(False, length=5.0)
    failure = next(line for line in text.splitlines() if line.startswith("FAIL runs/rev2/Narrow/seed42"))
    assert f"the replan differs: length 5.0 in the row, {row['length']!r} replanned; no content checksum" in failure
    assert "1 rows replanned" in text and "1 failed" in text


def test_the_numerics_benchmark_refuses_a_run_without_timings(tmp_path, capsys):
    """W9: ``--repeats 0`` made a table of NaN timings, exit 0, by default in the committed results/."""
    numerics = _script("numerics")
    out = tmp_path / "numerics"
    with pytest.raises(SystemExit) as exc:
        numerics.main(["--repeats", "0", "--scenarios", "Narrow", "--iterations", "1", "--out", str(out)])
    assert exc.value.code == 2 and "argument --repeats: must be an integer of at least 1" in capsys.readouterr().err
    assert not out.exists()
    with pytest.raises(SystemExit):
        numerics.main(["--help"])
    assert "(default: runs/benchmarks/numerics;" in capsys.readouterr().out  # results/numerics only when named


@pytest.mark.parametrize("script, args, message", [
    ("planner", ["--workers", "{many}", "--scenarios", "Narrow", "--seeds", "42", "--out", "{out}"],
     "--workers {many}: workers={many} is more than this machine's"),
    ("planner", ["--scenarios", "Narrow", "--seeds", "42", "--out", "{file}"],
     "--out {file}: the output folder '{file}' exists and is not a folder"),
    ("planner", ["--scenarios", "Nope", "--out", "{out}"], "--scenarios: unknown scenario 'Nope'"),
    ("equal_compute", ["--study", "{study}", "--scenarios", "Narrow", "--workers", "{many}", "--out", "{out}"],
     "--workers {many}: workers={many} is more than this machine's"),
    ("equal_compute", ["--study", "{study}", "--scenarios", "Narrow", "--out", "{file}"],
     "--out {file}: the output folder '{file}' exists and is not a folder"),
    ("speed", ["--compare", "--scenarios", "Nope", "--seeds", "42", "--out", "{out}"],
     "--scenarios: unknown scenario 'Nope'"),
    ("speed", ["--compare", "--scenarios", "Narrow", "--seeds", "42", "--budget", "-1", "--out", "{out}"],
     "--budget must be a positive number of CPU seconds, got -1.0"),
    ("speed", ["--compare", "--scenarios", "Narrow", "--seeds", "42", "--dgb", "2", "--out", "{out}"],
     "--dgb must be a number in [0, 1], got 2.0"),
    ("hybrid", ["--pools", "{out}", "--out", "{out}"], "--pools: no such folder {out}"),
    ("memory", ["--rs", "2", "--iterations", "5"], "--rs must be a number in [0, 1], got 2.0"),
], ids=["planner-workers", "planner-out-file", "planner-scenario", "equal-compute-workers", "equal-compute-out-file",
        "speed-scenario", "speed-budget", "speed-dgb", "hybrid-pools", "memory-rs"])
def test_a_benchmarks_bad_setting_is_named_before_any_work(tmp_path, capsys, script, args, message):
    """The issue's unclear cases: each a usage error naming the flag (exit 2), not a traceback from
    the runner or from inside the first job, and nothing written."""
    from ditree_gym import runner
    from ditree_gym.bench import equal_compute, speed

    (tmp_path / "file").write_text("not a folder")
    fill = {"many": str(runner.max_workers() + 1), "out": str(tmp_path / "out"), "file": str(tmp_path / "file"),
            "study": str(Path(__file__).resolve().parent.parent / "results" / "study")}
    main = {"speed": speed.main, "equal_compute": equal_compute.main}.get(script) or _script(script).main
    with pytest.raises(SystemExit) as exc:
        main([a.format(**fill) for a in args])
    assert exc.value.code == 2 and message.format(**fill) in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
