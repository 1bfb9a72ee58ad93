"""The committed study, from scratch, on the machine running the suite (issue 33).

The committed candidates of ``results/study`` were planned with the portable sampler, so a seed
fixes each of them on any machine. Here Narrow's factorial study is planned from nothing, exactly
as a researcher would (``ditree-gym study factorial --scenarios Narrow --out X``, under the study's
own 120 CPU-s budget: Narrow's candidates need 5 to 20, far from any cut), and every candidate and
the fused result are compared bit for bit with the committed ones. Then ``ditree-gym study verify``
plans a random sample of the committed candidates of both studies again, to their recorded cut, and
fuses a pool again: the small sample CI runs.
"""

import json
import os
from pathlib import Path

from ditree_gym.cli import main
from ditree_gym.study import verify
from ditree_gym.study.catalogue import MANIFEST

COMMITTED = Path(__file__).resolve().parent.parent / "results" / "study"
WORKERS = str(min(2, os.cpu_count() or 1))


def test_narrow_factorial_from_scratch_is_the_committed_one_bit_for_bit(tmp_path, capsys):
    out = tmp_path / "mine"
    assert main(["study", "factorial", "--scenarios", "Narrow", "--out", str(out), "--workers", WORKERS,
                 "--no-progress"]) == 0
    capsys.readouterr()
    mine, ref = out / "factorial", COMMITTED / "factorial"
    assert json.loads((mine / MANIFEST).read_text()) == json.loads((ref / MANIFEST).read_text())
    labels = json.loads((ref / MANIFEST).read_text())["candidates"]
    assert len(labels) == 15
    differ = {label: verify.compare_candidate(mine / "Narrow" / label, ref / "Narrow" / label) for label in labels}
    assert {k: v for k, v in differ.items() if v} == {}
    assert verify.compare_fused(mine / "Narrow" / "hgraph", ref / "Narrow" / "hgraph") == []


def test_study_verify_on_a_sample_of_the_committed_study(tmp_path, capsys):
    out = tmp_path / "verify"
    # Candidates of at most 25 CPU-s, so that the sample stays a few minutes of CI.
    code = main(["study", "verify", "--sample", "3", "--max-cpu", "25", "--pools", "1", "--sample-seed", "3",
                 "--out", str(out), "--workers", WORKERS, "--no-progress"])
    report = json.loads(capsys.readouterr().out)
    assert code == 0 and report["identical"], verify.summary_lines(report)
    assert len(report["candidates"]) == 3 and len(report["pools"]) == 1
    assert {r["key"].split("/")[0] for r in report["candidates"]} <= {"factorial", "rs"}
