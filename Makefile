# Set-up is part of every target: the virtual environment is created and filled when missing or
# when pyproject.toml changed. torch is installed first and pinned, because a bare `torch`
# requirement resolved by pip pulls a multi-GB CUDA build; override with TORCH_SPEC=... elsewhere.
PYTHON ?= python3
VENV ?= .venv
TORCH_SPEC ?= torch==2.13.0
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: run test benchmark benchmark-planner scenarios expert dataset navigator-eval sampler sampler-eval car-dataset car-sampler car-sampler-eval ompl-legacy

$(STAMP): pyproject.toml
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install -q --upgrade pip
	$(VENV)/bin/python -m pip install -q "$(TORCH_SPEC)"
	$(VENV)/bin/python -m pip install -q -e ".[test]"
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/ditree-gym plan --scenario Shapes2 --agent baseline --budget 120 --out runs/plan

test: $(STAMP)
	$(VENV)/bin/python -m pytest -q

scenarios: $(STAMP)
	$(VENV)/bin/ditree-gym scenarios

benchmark: $(STAMP)
	$(VENV)/bin/python benchmarks/propagation.py

# Baseline DiTree on 15 scenarios x 3 seeds at 120 s each (two runs side by side: about 45 min at most).
benchmark-planner: $(STAMP)
	$(VENV)/bin/python benchmarks/planner.py --workers 2 --out runs/benchmarks/planner

# The training chain (see README, "Training chain"). Each is one command that reproduces a shipped
# artifact or regenerable data; none is needed to use the package.
# Two phases (about 37 + 22 minutes here), then the phase-2 checkpoint chosen on held-out seeds
# (1.6M steps) is exported as the shipped artifact; see ditree_gym/assets/expert/expert.json.
expert: $(STAMP)
	$(VENV)/bin/python -m ditree_gym.expert.train --seed 0 --steps 4000000 --vec dummy --out runs/expert/seed0 --eval-every 200000 --eval-episodes 30 --checkpoint-every 400000 --max-minutes 45
	$(VENV)/bin/python -m ditree_gym.expert.train --seed 0 --steps 2000000 --vec dummy --out runs/expert/seed0_ft --init-from runs/expert/seed0/best --flip-penalty 200 --speed-cap 1.3 --lr 1e-4 --eval-every 200000 --eval-episodes 100 --checkpoint-every 200000 --max-minutes 22
	$(VENV)/bin/python -m ditree_gym.expert.train --export runs/expert/seed0_ft/checkpoints/ppo_ant_goal_1600000_steps.zip runs/expert/seed0_ft/checkpoints/ppo_ant_goal_vecnormalize_1600000_steps.pkl runs/expert/seed0_ft/eval_history.json --ship ditree_gym/assets/expert

navigator-eval: $(STAMP)
	$(VENV)/bin/python -m ditree_gym.datasets.evaluate --pairs 100 --seed 2026 --out runs/eval/navigator.json

dataset: $(STAMP)
	$(VENV)/bin/python -m ditree_gym.datasets.record --transitions 1000000 --workers 2 --out runs/dataset --card docs/dataset_card.md

# Flow-matching sampler on the demonstrations (about 26,000 steps of batch 256, under an hour on
# 2 threads; resumable from runs/sampler/train_state.pt), then the warm start's least-squares fits.
sampler: $(STAMP)
	$(VENV)/bin/python -m ditree_gym.sampler.train --out runs/sampler --steps 26000 --minutes 58 --export ditree_gym/assets/sampler
	$(VENV)/bin/python -m ditree_gym.sampler.steering --export ditree_gym/assets/sampler

# DiTree's car: demonstrations (the pure-pursuit tracker on generated mazes, about 8 minutes with
# 2 workers), its flow sampler (resumable from runs/car_sampler/train_state.pt; under an hour on
# 2 threads) and its closed-loop card.
car-dataset: $(STAMP)
	$(VENV)/bin/python -m ditree_gym.datasets.record --robot car --transitions 500000 --workers 2 --out runs/car_dataset --card docs/car_dataset_card.md

car-sampler: $(STAMP)
	$(VENV)/bin/python -m ditree_gym.sampler.train --robot car --out runs/car_sampler --steps 24000 --threads 2 --minutes 55 --export ditree_gym/assets/car_sampler

car-sampler-eval: $(STAMP)
	$(VENV)/bin/python -m ditree_gym.sampler.evaluate --robot car --episodes 100 --out runs/car_sampler_eval --card docs/car_sampler_card.md

# The sampler alone as a receding-horizon policy (open floor, corridor mazes, RS sweep, latency).
sampler-eval: $(STAMP)
	$(VENV)/bin/python -m ditree_gym.sampler.evaluate --episodes 100 --out runs/sampler_eval --card docs/sampler_card.md

# The side environment the peers benchmark plans its Syclop rows in (docs/peers.md, "Syclop on two
# wheels"): ompl 1.7.0, whose GridDecomposition.project override reaches C++ (2.0.1's does not), in a
# venv of its own, since one environment cannot hold both wheels. Its wheel is for CPython 3.11 only.
# CI does not build it; the tests that need it skip and say so.
OMPL_LEGACY_PYTHON ?= python3.11
OMPL_LEGACY_VENV ?= .venv-ompl17
OMPL_LEGACY_STAMP := $(OMPL_LEGACY_VENV)/.installed

$(OMPL_LEGACY_STAMP): pyproject.toml
	test -x $(OMPL_LEGACY_VENV)/bin/python || $(OMPL_LEGACY_PYTHON) -m venv $(OMPL_LEGACY_VENV)
	$(OMPL_LEGACY_VENV)/bin/python -m pip install -q --upgrade pip
	$(OMPL_LEGACY_VENV)/bin/python -m pip install -q "$(TORCH_SPEC)"
	$(OMPL_LEGACY_VENV)/bin/python -m pip install -q "ompl==1.7.0"
	$(OMPL_LEGACY_VENV)/bin/python -m pip install -q -e ".[reproduce]"
	touch $(OMPL_LEGACY_STAMP)

ompl-legacy: $(OMPL_LEGACY_STAMP)
