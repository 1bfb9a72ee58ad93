"""The notebooks run, cell by cell, in a real Jupyter kernel (nbclient + ipykernel), and are kept in
git without outputs.

Each notebook is executed as a user would run it, from ``notebooks/``, with its files written into
a temporary folder (``DITREE_NOTEBOOK_OUT``). Each notebook's time is printed (``pytest -s``), never
asserted: speed targets live in benchmarks, and a busy machine may be slow.
"""

import json
import os
import time
from pathlib import Path

import pytest

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
NAMES = ["01_quickstart", "02_agents", "03_hgraph_anatomy", "04_study", "05_custom_maze", "06_car"]


def test_the_notebooks_are_the_listed_ones():
    assert sorted(p.stem for p in NOTEBOOKS.glob("*.ipynb")) == NAMES


@pytest.mark.parametrize("name", NAMES)
def test_notebook_is_stored_without_outputs(name):
    """Outputs (images, embedded videos) and execution counts never go into git."""
    nb = json.loads((NOTEBOOKS / f"{name}.ipynb").read_text())
    assert nb["nbformat"] == 4
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert code
    dirty = [i for i, c in enumerate(code) if c.get("outputs") or c.get("execution_count") is not None]
    assert not dirty, f"{name}.ipynb has outputs in code cells {dirty}: clear them before committing"


def _execute(name, tmp_path, **env):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    saved = dict(os.environ)
    os.environ.update(MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), DITREE_NOTEBOOK_OUT=str(tmp_path), **env)
    try:  # the kernel inherits this environment
        client = nbclient.NotebookClient(nb, timeout=900, kernel_name="python3",
                                         resources={"metadata": {"path": str(NOTEBOOKS)}})
        t0 = time.perf_counter()
        client.execute()
        seconds = time.perf_counter() - t0
    finally:
        os.environ.clear()
        os.environ.update(saved)
    nbformat.write(nb, tmp_path / f"{name}.executed.ipynb")  # to look at when a check fails
    print(f"{name}: {seconds:.1f} s")
    return nb


def _outputs(nb, kind):
    return [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if kind in o.get("data", {})]


@pytest.mark.parametrize("name", ["01_quickstart", "02_agents", "03_hgraph_anatomy", "05_custom_maze", "06_car"])
def test_notebook_runs_in_a_kernel(name, tmp_path):
    nb = _execute(name, tmp_path)
    assert _outputs(nb, "image/png"), "no figure shown"
    videos = [o for o in _outputs(nb, "text/html") if "<video" in o["data"]["text/html"]]
    assert videos, "no inline video"
    assert list(tmp_path.rglob("*.mp4"))


def test_study_notebook_says_when_there_are_no_tables(tmp_path):
    nb = _execute("04_study", tmp_path, DITREE_STUDY_TABLES=str(tmp_path / "no-tables-here"))
    text = json.dumps([c.get("outputs", []) for c in nb.cells])
    assert "No study tables yet" in text and "ditree-gym study all" in text
    assert "paper" in text and "headline" in text  # the paper's numbers are shown regardless


def test_study_notebook_shows_the_committed_tables(tmp_path):
    nb = _execute("04_study", tmp_path)
    tables = NOTEBOOKS.parent / "results" / "study" / "tables"
    text = json.dumps([c.get("outputs", []) for c in nb.cells])
    if (tables / "table1_factorial.md").is_file():
        assert "Table I (seed x DGB factorial pools): ours beside" in text
    else:
        assert "No study tables yet" in text
