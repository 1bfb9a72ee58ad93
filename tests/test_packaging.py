"""The wheel carries the scenario data and presets, and an installed (non-editable) package finds them."""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(out), str(ROOT)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    (path,) = out.glob("ditree_gym-*.whl")
    return path


def test_wheel_contains_the_data(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "ditree_gym/_data/envs/scenarios.csv" in names
    assert "ditree_gym/_data/envs/mazes/shapes.csv" in names
    assert "ditree_gym/_data/planners/README.md" in names
    assert "ditree_gym/assets/expert/policy.pt" in names and "ditree_gym/assets/expert/expert.json" in names
    assert {f"ditree_gym/assets/sampler/{f}" for f in ("flow.pt", "flow.json", "steering.npz")} <= names
    assert "ditree_gym/_data/planners/baseline.toml" in names and "ditree_gym/_data/planners/hgraph-rs.toml" in names
    assert not any(n.startswith(("tests/", "envs/", "planners/")) for n in names)


def test_installed_wheel_finds_its_data(wheel, tmp_path):
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); import ditree_gym, gymnasium as gym; "
        "from ditree_gym._resources import data_dir; "
        "assert ditree_gym.__file__.startswith(sys.argv[1]), ditree_gym.__file__; "
        "assert str(data_dir('envs')).startswith(sys.argv[1]); "
        "assert str(data_dir('planners')).startswith(sys.argv[1]); "
        "assert len(ditree_gym.load_scenarios()) == 15; "
        "env = gym.make('DiTreeAntMaze-Shapes2'); env.reset(seed=0); "
        "from ditree_gym.expert import ExpertPolicy; import ditree_gym.expert.policy as p; "
        "assert p.__file__.startswith(sys.argv[1]); ExpertPolicy.load(); "
        "from ditree_gym.sampler import FlowSampler; import ditree_gym.sampler.sampler as fs; "
        "assert fs.__file__.startswith(sys.argv[1]); assert FlowSampler.load().steering is not None; "
        "from ditree_gym.agents import make_agent; make_agent('baseline'); print('ok')"
    )
    proc = subprocess.run([sys.executable, "-c", code, str(site)], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "ok"


def test_wheel_is_typed_licensed_and_described(wheel):
    archive = zipfile.ZipFile(wheel)
    names = set(archive.namelist())
    assert "ditree_gym/py.typed" in names
    (metadata,) = [n for n in names if n.endswith(".dist-info/METADATA")]
    assert any(n.endswith(".dist-info/licenses/LICENSE") or n.endswith(".dist-info/LICENSE") for n in names), names
    meta = archive.read(metadata).decode()
    for field in ("Author: ditree-gym contributors", "Keywords:", "Classifier: Typing :: Typed",
                  "Provides-Extra: reproduce", "Requires-Dist: mujoco<5,>=4.0.1"):
        assert field in meta, field
