"""The study's analysis on the committed results: fusion through the command line, the tables beside
the paper's, the ablation from the same files, homotopy classes. Nothing here plans.

The committed factorial pool of Narrow (``results/study/factorial/Narrow``, 15 candidates planned
by ``ditree-gym study factorial``) is the fixture: real candidates of the shipped sampler, which the
analysis reloads by replaying their actions in a fresh environment.
"""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from ditree_gym.cli import main
from ditree_gym.envs.planning import replay
from ditree_gym.envs.scenarios import get_scenario
from ditree_gym.hybrid.result import HybridResult
from ditree_gym.metrics import h_signature, obstacle_anchors
from ditree_gym.planners.results import PlanResult
from ditree_gym.study import analysis

RESULTS = Path(__file__).resolve().parent.parent / "results" / "study"
NARROW = RESULTS / "factorial" / "Narrow"


@pytest.fixture(scope="module")
def study_copy(tmp_path_factory):
    """The committed Narrow factorial pool, without its fused results, in a scratch study folder."""
    if not (NARROW / "seed42-dgb0.85-rs1.json").is_file():
        pytest.fail(f"the committed study results are missing ({NARROW}); they are part of the repository")
    root = tmp_path_factory.mktemp("study")
    (root / "factorial").mkdir()
    shutil.copy(RESULTS / "factorial" / "study.json", root / "factorial" / "study.json")
    shutil.copytree(NARROW, root / "factorial" / "Narrow", ignore=shutil.ignore_patterns("hgraph*"))
    return root


def test_study_from_saved_results_fuses_through_the_cli_and_the_output_replays(study_copy, capsys):
    # Every scenario (the folder holds Narrow's only): a --scenarios subset would need --out (issue 30, W8).
    code = main(["study", "ablation", "--from", str(study_copy), "--no-progress"])
    assert code == 0
    capsys.readouterr()
    code = main(["study", "factorial", "--from", str(study_copy), "--no-progress"])
    assert code == 0
    digest = json.loads(capsys.readouterr().out)
    scenario = get_scenario("Narrow")
    rows = json.loads((study_copy / "tables" / "table1_factorial.json").read_text())["rows"]
    row = next(r for r in rows if r["env_name"] == "Narrow")
    cands = [PlanResult.load(study_copy / "factorial" / "Narrow" / f"{c}", replay=False)
             for c in analysis.pool_labels("factorial")[0]]
    ok = [c for c in cands if c.success]
    assert row["successes"] == len(ok) >= 2 and row["best_ind"] == round(min(c.length for c in ok), 2)
    assert row["pool_mean"] == round(float(np.mean([c.length for c in ok])), 2)
    fused = HybridResult.load(study_copy / "factorial" / "Narrow" / "hgraph", scenario=scenario)
    # Never worse than the best candidate, and the fused actions replay to the goal in a fresh env.
    assert fused.length <= min(c.length for c in ok) + 1e-9
    rep = replay(scenario, fused.actions)
    assert rep.status == "goal" and rep.length == pytest.approx(fused.length, abs=1e-12)
    # This committed pool is one where fusion happens (bridges verified and kept): that is why it is the fixture.
    assert not fused.fallback and fused.source == "hgraph" and row["bridges_verified"] >= 1
    best = min(c.length for c in ok)
    assert row["vs_best_pct"] == pytest.approx(100 * (best - fused.length) / best, abs=0.006)
    assert digest["factorial"]["pools_formed"] == 1
    # The table carries the paper's numbers beside ours.
    header = (study_copy / "tables" / "table1_factorial.csv").read_text().splitlines()[0].split(",")
    assert {"best_ind", "hgraph", "paper_best_ind", "paper_vs_best_pct", "geodesic_bound", "bridges_found"} <= set(header)
    assert f"| Narrow | {len(ok)}/15 |" in (study_copy / "tables" / "table1_factorial.md").read_text()


def test_a_fused_result_is_reused_only_while_its_inputs_are_unchanged(study_copy):
    scenario = get_scenario("Narrow")
    first = analysis.fuse(study_copy, "factorial", scenario)
    stamp = (study_copy / "factorial" / "Narrow" / "hgraph.json").stat().st_mtime_ns
    again = analysis.fuse(study_copy, "factorial", scenario)
    assert (study_copy / "factorial" / "Narrow" / "hgraph.json").stat().st_mtime_ns == stamp  # reused
    assert np.array_equal(first.actions, again.actions)
    saved = json.loads((study_copy / "factorial" / "Narrow" / "hgraph.json").read_text())
    assert set(saved["inputs"]) == {c.label for c in analysis.load_study_pool(study_copy, "factorial", scenario).successes}


def test_a_fused_result_is_not_reused_after_a_code_or_mujoco_change(study_copy, monkeypatch):
    """The inputs' checksums are not enough: new fusion code (its revision) or another MuJoCo would
    make another result from the same candidates, so the saved one is made again."""
    import mujoco

    from ditree_gym.hybrid import params as P

    scenario = get_scenario("Narrow")
    analysis.fuse(study_copy, "factorial", scenario)
    side = study_copy / "factorial" / "Narrow" / "hgraph.json"
    saved = json.loads(side.read_text())
    assert saved["made_with"]["revision"] == P.POSTPROCESS_REVISION and saved["made_with"]["mujoco"] == mujoco.__version__
    assert saved["made_with"]["config"]["delta"] is None and saved["made_with"]["kind"] == "HybridConfig"
    stamp = side.stat().st_mtime_ns
    with monkeypatch.context() as m:
        m.setattr(mujoco, "__version__", "0.0.1")
        analysis.fuse(study_copy, "factorial", scenario)
    assert side.stat().st_mtime_ns != stamp  # fused again
    from ditree_gym.hybrid import HybridConfig
    from ditree_gym.hybrid.core import made_with

    key = made_with(HybridConfig())
    monkeypatch.setattr(P, "POSTPROCESS_REVISION", P.POSTPROCESS_REVISION + 1)
    assert made_with(HybridConfig()) != key  # new code: another key, so no reuse either
    assert made_with(HybridConfig(max_rounds=3)) != made_with(HybridConfig())


def test_the_ablation_uses_subsets_of_the_same_files(study_copy):
    scenario = get_scenario("Narrow")
    seed_only = analysis.load_study_pool(study_copy, "seed-only", scenario)
    dgb_only = analysis.load_study_pool(study_copy, "dgb-only", scenario)
    assert seed_only.labels == [f"seed{s}-dgb0.85-rs1" for s in (42, 142, 242, 342, 442)]
    assert dgb_only.labels == [f"seed42-dgb{d}-rs1" for d in ("0.15", "0.5", "0.85")]
    assert seed_only.folder == dgb_only.folder == study_copy / "factorial" / "Narrow"


def test_homotopy_signatures_of_real_candidates_close_at_the_goal(study_copy):
    scenario = get_scenario("Narrow")
    row = analysis.homotopy_row(study_copy, "factorial", scenario, gain=1.0)
    anchors = obstacle_anchors(scenario.maze)
    assert row["obstacles"] == len(anchors)
    pool = analysis.load_study_pool(study_copy, "factorial", scenario, replay=True)  # xy from the replay
    for c in pool.successes:
        assert row["signatures"][c.label] == list(h_signature(c.xy, anchors, scenario.goal_xy))
    assert row["classes"] == len({tuple(s) for s in row["signatures"].values()})


def test_bad_study_inputs_are_refused_before_anything_runs(tmp_path, capsys):
    assert main(["study", "factorial", "--from", str(tmp_path / "nowhere")]) == 2
    assert "no such study folder" in capsys.readouterr().err
    assert main(["study", "factorial", "--scenarios", "Narrow", "Narrow", "--out", str(tmp_path)]) == 2
    assert "more than once" in capsys.readouterr().err
    assert main(["study", "factorial", "--scenarios", "Nowhere", "--out", str(tmp_path)]) == 2
    assert "unknown scenario" in capsys.readouterr().err
    assert main(["study", "factorial", "--budget", "-5", "--scenarios", "Narrow", "--out", str(tmp_path)]) == 2
    assert "budget" in capsys.readouterr().err
    assert main(["study", "factorial", "--backend", "slurm", "--scenarios", "Narrow", "--out", str(tmp_path)]) == 2
    assert "unknown backend" in capsys.readouterr().err
    assert not list(tmp_path.rglob("*.npz"))
