"""Every number a table shows is recomputed from arrays whose checksum matches (issue 20: W1-W3 and the
unclear ``--from`` cases). An edited sidecar, a candidate of another budget, a lone npz, a folder that
is no study: each is named and refused or rebuilt, never shown, and nothing is written where nothing
can be right. Each test fails on the code before issue 20 (the "before" of its docstring)."""

import json
import pathlib
import shutil
from pathlib import Path

import pytest
from conftest import SMALL_MAP

from ditree_gym import store
from ditree_gym._io import SIDECAR_SHA256, SaveError, content_sha256
from ditree_gym.cli import main
from ditree_gym.envs.scenarios import get_scenario, make_scenario
from ditree_gym.hybrid.result import HybridResult, HybridResultError
from ditree_gym.agents import Baseline, ResultClash
from ditree_gym.planners import PlanResult, ResultLoadError
from ditree_gym.store import Stem
from ditree_gym.study import analysis

RESULTS = Path(__file__).resolve().parent.parent / "results" / "study"
TINY = make_scenario(SMALL_MAP, (1, 1), (1, 2), name="Tiny")
REF = "seed42-dgb0.85-rs1"  # Shapes2: 39.84 units, in the seed-only, DGB-only and factorial pools


@pytest.fixture
def shapes2(tmp_path):
    """A study folder with the committed Shapes2 factorial candidates (no fused results) and its study.json."""
    root = tmp_path / "study"
    (root / "factorial").mkdir(parents=True)
    shutil.copy(RESULTS / "factorial" / "study.json", root / "factorial" / "study.json")
    shutil.copytree(RESULTS / "factorial" / "Shapes2", root / "factorial" / "Shapes2",
                    ignore=shutil.ignore_patterns("hgraph*"))
    return root


def _edit(path: Path, **changes) -> None:
    meta = json.loads(path.read_text())
    meta.update(changes)
    path.write_text(json.dumps(meta, indent=2))


def _tiny(tmp_path, compact=True, name="c"):
    res = Baseline(proposer="uniform", seed=1).plan(TINY, iterations=40)
    assert res.success
    res.save(tmp_path / name, compact=compact)
    return res, tmp_path / name


# ----- W2: an edited candidate length -------------------------------------------------------------

def test_w2_an_edited_committed_length_is_refused_even_without_a_replay(shapes2):
    """Before: PlanResult.load(replay=False) returned the sidecar's 35.0. (The committed files are
    sealed now: without a replay the edit is named by the content checksum, with one by the length.)"""
    stem = shapes2 / "factorial" / "Shapes2" / REF
    assert PlanResult.load(stem, replay=False).length == PlanResult.load(stem).length > 39.4  # the replay's, above the bound
    _edit(Stem.of(stem).json, length=35.0)
    with pytest.raises(ResultLoadError, match=rf"{REF}\.json: edited after it was saved"):
        PlanResult.load(stem, replay=False)
    with pytest.raises(ResultLoadError, match=rf"{REF}\.json.*length"):
        PlanResult.load(stem)


def test_w2_an_edited_length_never_reaches_the_ablation(shapes2, tmp_path, capsys):
    """Before: `study ablation --from` showed Best ind. and Baseline 35.0 (below the bound 39.4), exit 0."""
    _edit(Stem.of(shapes2 / "factorial" / "Shapes2" / REF).json, length=35.0)
    out = tmp_path / "out"  # a --scenarios subset's tables need --out (issue 30, W8)
    with pytest.warns(UserWarning, match=rf"{REF}\.json.*left out"):
        code = main(["study", "ablation", "--from", str(shapes2), "--scenarios", "Shapes2", "--out", str(out),
                     "--no-progress"])
    assert code == 0
    for arm in ("seed-only", "dgb-only"):
        row = json.loads((out / "tables" / f"ablation_{arm}.json").read_text())["rows"][0]
        assert not row["complete"] and not row["pool_formed"] and row["planned"] == row["candidates"] - 1
        assert row["best_ind"] is None and row["baseline_len"] is None and row["hgraph"] is None
    assert "35.0" not in (out / "tables" / "ablation_seed-only.md").read_text()


def test_w2_a_new_sidecar_records_its_content_checksum_and_an_edit_is_refused(tmp_path):
    """Before: nothing checksummed a sidecar; replay=False returned an edited length as it was."""
    res, stem = _tiny(tmp_path)
    js = Stem.of(stem).json
    assert isinstance(json.loads(js.read_text())[SIDECAR_SHA256], str)
    assert PlanResult.load(stem, replay=False).length == res.length  # no replay needed: the checksum holds
    js.write_text(json.dumps(json.loads(js.read_text())))  # another layout, the same content: still good
    assert PlanResult.load(stem, replay=False, scenario=TINY).length == res.length
    _edit(js, length=res.length * 0.5)
    with pytest.raises(ResultLoadError, match="edited after it was saved"):
        PlanResult.load(stem, replay=False)
    with pytest.raises(ResultLoadError, match="replay"):
        PlanResult.load(stem, scenario=TINY)
    _edit(js, length=res.length, wall_time=0.001)  # a number no replay gives: the checksum catches it
    with pytest.raises(ResultLoadError, match="edited after it was saved"):
        PlanResult.load(stem, scenario=TINY)


def test_w2_a_full_file_length_is_recomputed_from_its_states(tmp_path):
    """Before: a full (non-compact) file's length was the sidecar's, never compared with its states."""
    res, stem = _tiny(tmp_path, compact=False)
    assert PlanResult.load(stem, scenario=TINY).length == res.length  # a full success is checked at its goal
    meta = json.loads(Stem.of(stem).json.read_text())
    meta["length"] = 1.0
    meta[SIDECAR_SHA256] = content_sha256(meta)  # forged: only the recomputation can tell
    Stem.of(stem).json.write_text(json.dumps(meta))
    with pytest.raises(ResultLoadError, match="its states have length"):
        PlanResult.load(stem, scenario=TINY)


@pytest.mark.parametrize("changes", [{"success": False}, {"status": "time"}, {"length": -1.0}, {"steps": 2.5}])
def test_a_summary_that_contradicts_itself_is_refused(tmp_path, changes):
    """Before: a success with status "time", a negative length or a fractional step count loaded."""
    _, stem = _tiny(tmp_path)
    meta = json.loads(Stem.of(stem).json.read_text())
    meta.update(changes)
    meta[SIDECAR_SHA256] = content_sha256(meta)  # forged, as anyone can
    Stem.of(stem).json.write_text(json.dumps(meta))
    with pytest.raises(ResultLoadError, match="(contradicts itself|do not match)"):
        PlanResult.load(stem, replay=False)


# ----- W1: an edited fused sidecar ------------------------------------------------------------------

def test_w1_an_edited_fused_result_is_refused_on_load(tmp_path):
    """Before: HybridResult.load replayed the actions but took length and bridge counts from the sidecar."""
    res, _ = _tiny(tmp_path)
    fused = HybridResult(actions=res.actions, snapshots=res.snapshots, length=res.length, status="goal",
                         fallback=False, fallback_reason="", source="hgraph", scenario="Tiny", candidate_bridges=5)
    side = fused.save(tmp_path / "hg", compact=True)
    assert HybridResult.load(side, scenario=TINY).candidate_bridges == 5
    assert store.read(side).content is True  # its content checksum is recorded and holds
    good = side.read_text()
    _edit(side, length=res.length - 1.0)
    with pytest.raises(HybridResultError, match="length"):
        HybridResult.load(side, scenario=TINY)
    side.write_text(good)
    _edit(side, candidate_bridges=99999)
    with pytest.raises(HybridResultError, match="edited after it was saved"):
        HybridResult.load(side, scenario=TINY)


def test_w1_an_edited_fused_sidecar_never_reaches_a_table(shapes2):
    """Before: length 30.0 and 99999 bridges in a fused sidecar (its arrays beside it) went into the row."""
    sc = get_scenario("Shapes2")
    first = analysis.pool_row(shapes2, "dgb-only", sc)
    assert first["pool_formed"] and first["hgraph"] is not None
    side = shapes2 / "factorial" / "Shapes2" / "hgraph-dgb-only.json"
    assert (shapes2 / "factorial" / "Shapes2" / "hgraph-dgb-only.npz").is_file()
    _edit(side, length=30.0, candidate_bridges=99999)
    with pytest.warns(UserWarning, match=r"hgraph-dgb-only\.json: edited after it was saved.*made again"):
        again = analysis.pool_row(shapes2, "dgb-only", sc)
    assert again["hgraph"] == first["hgraph"] != 30.0 and again["bridges_found"] == first["bridges_found"] != 99999
    assert json.loads(side.read_text())["length"] != 30.0  # the sidecar was made again
    # Only the bridge count edited (the length still replays): the sidecar's content checksum catches it.
    _edit(side, candidate_bridges=99999)
    with pytest.warns(UserWarning, match="content checksum"):
        assert analysis.pool_row(shapes2, "dgb-only", sc)["bridges_found"] == first["bridges_found"]
    # A sidecar whose arrays are absent (as committed, hgraph.npz is git-ignored) is fused again, and
    # a saved length that fusion does not give here is named.
    (shapes2 / "factorial" / "Shapes2" / "hgraph-dgb-only.npz").unlink()
    _edit(side, length=30.0)
    with pytest.warns(UserWarning, match=r"saved length 30\.0 is not what fusing"):
        assert analysis.pool_row(shapes2, "dgb-only", sc)["hgraph"] == first["hgraph"]


# ----- W3: a candidate of another budget ----------------------------------------------------------

@pytest.mark.parametrize("change", [{"budget_seconds": None, "budget_iterations": 100}, {"budget_clock": "wall"},
                                    {"proposer_identity": {"name": "flow", "checkpoint": "0123456789abcdef",
                                                           "rs": 1.0, "euler_steps": 2}}])
def test_w3_a_candidate_of_another_budget_or_proposer_is_named_and_left_out(shapes2, change):
    """Before: a 100-iteration candidate copied over a 120 CPU-s one of the same label was used silently."""
    sc = get_scenario("Shapes2")
    stem = shapes2 / "factorial" / "Shapes2" / REF
    other = PlanResult.load(stem)  # the same trajectory, saved (correctly) as a run of another budget
    other.params = dict(other.params, **change)
    other.save(stem, compact=True)
    assert PlanResult.load(stem, replay=False).params["budget_clock"] == other.params["budget_clock"]  # a valid file
    with pytest.warns(UserWarning, match=rf"{REF}\.json is not a candidate of the study.*"
                                         rf"({'|'.join(k.replace('_', ' ') if k == 'proposer_identity' else k for k in change)})"):
        data = analysis.load_study_pool(shapes2, "dgb-only", sc)
    assert REF not in data.results and not data.complete
    with pytest.warns(UserWarning, match="not a candidate of the study"):
        row = analysis.pool_row(shapes2, "dgb-only", sc, fuse_now=False)
    assert not row["pool_formed"] and row["best_ind"] is None


# ----- --from: clear errors, nothing written ----------------------------------------------------------

def _files(folder: Path) -> set:
    return {p.relative_to(folder) for p in folder.rglob("*")}


def test_from_a_folder_that_is_no_study_or_a_study_subfolder_is_refused(shapes2, tmp_path, capsys):
    """Before: exit 0, a tables/ folder written into it with 0 pools."""
    empty = tmp_path / "nothing"
    (empty / "Shapes2").mkdir(parents=True)
    assert main(["study", "factorial", "--from", str(empty), "--scenarios", "Shapes2"]) == 2
    assert "is not a study folder" in capsys.readouterr().err and not (empty / "tables").exists()
    sub = shapes2 / "factorial"
    before = _files(sub)
    assert main(["study", "factorial", "--from", str(sub), "--scenarios", "Shapes2"]) == 2
    err = capsys.readouterr().err
    assert "one study's own folder" in err and str(shapes2.resolve()) in err and _files(sub) == before
    # `all` needs both studies: the RS study is missing here.
    assert main(["study", "all", "--from", str(shapes2), "--scenarios", "Shapes2"]) == 2
    assert "rs/study.json" in capsys.readouterr().err and not (shapes2 / "tables").exists()


@pytest.mark.parametrize("flags", [["--budget", "5"], ["--clock", "wall"], ["--iterations", "100"]])
def test_from_with_planning_settings_is_refused(shapes2, capsys, flags):
    """Before: --budget / --clock with --from were silently ignored."""
    assert main(["study", "factorial", "--from", str(shapes2), "--scenarios", "Shapes2", *flags]) == 2
    assert f"{flags[0]} would plan" in capsys.readouterr().err and not (shapes2 / "tables").exists()


def test_from_with_a_truncated_study_json_is_refused(shapes2, capsys):
    """Before: study.json was never read by --from."""
    path = shapes2 / "factorial" / "study.json"
    path.write_text(path.read_text()[:50])
    assert main(["study", "factorial", "--from", str(shapes2), "--scenarios", "Shapes2"]) == 2
    assert "study.json: damaged study manifest, not valid JSON" in capsys.readouterr().err
    assert not (shapes2 / "tables").exists()


def test_from_a_folder_that_cannot_be_written_is_refused(shapes2, capsys, monkeypatch):
    """Before: a raw PermissionError traceback (simulated here: the tests may run as root)."""
    import tempfile

    real = tempfile.mkstemp

    def read_only(*args, dir=None, **kwargs):
        if dir is not None and Path(dir).resolve().is_relative_to(shapes2.resolve()):
            raise PermissionError(13, "Permission denied", str(dir))
        return real(*args, dir=dir, **kwargs)

    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    before = _files(shapes2)
    assert main(["study", "factorial", "--from", str(shapes2)]) == 2  # every scenario: it writes into shapes2
    assert "cannot be written (Permission denied)" in capsys.readouterr().err
    assert _files(shapes2) - before <= {Path("tables")}


# ----- saving and reading files --------------------------------------------------------------------

def test_a_full_disk_while_saving_leaves_the_previous_pair_intact_and_no_lone_npz(tmp_path, monkeypatch):
    """Before: the npz was renamed into place, then the sidecar's write raised a raw OSError: one npz
    without (or with another run's) sidecar."""
    res, stem = _tiny(tmp_path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    real = pathlib.Path.write_text

    def full(self, *args, **kwargs):
        if self.suffix == ".json":
            raise OSError(28, "No space left on device", str(self))
        return real(self, *args, **kwargs)

    monkeypatch.setattr(pathlib.Path, "write_text", full)
    res.actions = res.actions.copy()
    with pytest.raises(SaveError, match="No space left on device"):
        res.save(stem, compact=False)  # another npz than the one on disk
    with pytest.raises(SaveError, match="No space left on device"):
        res.save(tmp_path / "new", compact=True)
    monkeypatch.undo()
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before  # nothing replaced, no temporaries
    assert PlanResult.load(stem, scenario=TINY).length == res.length


def test_a_lone_npz_is_named_as_an_interrupted_save(tmp_path):
    _, stem = _tiny(tmp_path)
    Stem.of(stem).json.unlink()
    with pytest.raises(ResultLoadError, match=r"c\.npz has no c\.json beside it: an interrupted save"):
        PlanResult.load(stem)


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity"])
def test_sidecars_with_nan_or_infinity_tokens_are_refused(tmp_path, token):
    """Before: json.loads accepted them, so a wall time of NaN loaded (write_json never writes them)."""
    _, stem = _tiny(tmp_path)
    js = Stem.of(stem).json
    text = js.read_text()
    key = '"wall_time": '
    start = text.index(key) + len(key)
    js.write_text(text[:start] + token + text[text.index(",", start):])
    with pytest.raises(ResultLoadError, match=f"non-standard JSON token {token}"):
        PlanResult.load(stem, scenario=TINY)


def test_a_run_of_another_mujoco_is_refused_not_planned_again(tmp_path):
    """README said such a run "is planned again"; the code refuses it (and so does the README now)."""
    res = Baseline(proposer="uniform", seed=1).plan(TINY, iterations=3, out=tmp_path)
    stem = tmp_path / "Tiny" / res.label
    other = PlanResult.load(stem, scenario=TINY)
    other.params = dict(other.params, mujoco="0.0.1")
    other.save(stem, compact=True)
    with pytest.raises(ResultClash, match=r"mujoco: saved '0\.0\.1'"):
        Baseline(proposer="uniform", seed=1).plan(TINY, iterations=3, out=tmp_path)
    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    assert "is planned again rather than reused" not in readme
