# Set-up is part of every target: the virtual environment is created and filled when missing or
# when pyproject.toml changed. torch is installed first and pinned, because a bare `torch`
# requirement resolved by pip pulls a multi-GB CUDA build; override with TORCH_SPEC=... elsewhere.
PYTHON ?= python3
VENV ?= .venv
TORCH_SPEC ?= torch==2.13.0
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: run test benchmark scenarios

$(STAMP): pyproject.toml
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install -q --upgrade pip
	$(VENV)/bin/python -m pip install -q "$(TORCH_SPEC)"
	$(VENV)/bin/python -m pip install -q -e ".[test]"
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/ditree-gym rollout --scenario Shapes2 --out runs/rollout

test: $(STAMP)
	$(VENV)/bin/python -m pytest -q

scenarios: $(STAMP)
	$(VENV)/bin/ditree-gym scenarios

benchmark: $(STAMP)
	$(VENV)/bin/python benchmarks/propagation.py
