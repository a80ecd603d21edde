# Thin targets over `python -m sapi_sumo ...`. Every target sets up .venv first.
# Variables (defaults in brackets) are the contract the README and tests rely on.

PYTHON_BOOT ?= python3
VENV        ?= .venv
PY          := $(VENV)/bin/python
# A CPU build of torch is the default; override for a GPU machine, e.g. TORCH_SPEC=torch.
TORCH_SPEC  ?= torch==2.13.0

SCENARIO ?= all
DENSITY  ?=
NET      ?=
PROFILE  ?= default
DATA     ?= data/$(PROFILE)
MODEL    ?= sapi
RUN      ?= runs/$(MODEL)-$(PROFILE)
RUNS     ?= runs/*
REPORT   ?=
WORKERS  ?=

comma := ,
density_args  = $(foreach d,$(subst $(comma), ,$(DENSITY)),--density $(d))
scenario_args = $(if $(NET),--net $(NET),$(foreach s,$(subst $(comma), ,$(SCENARIO)),--scenario $(s)))
worker_args   = $(if $(WORKERS),--workers $(WORKERS))

.PHONY: setup networks simulate demo test lint bench clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	$(PYTHON_BOOT) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet "$(TORCH_SPEC)"
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $@

networks: setup
	$(PY) -m sapi_sumo networks --png

simulate: setup
	$(PY) -m sapi_sumo simulate $(scenario_args) $(density_args) $(worker_args)

# The whole chain at a small size (grows with the pipeline: networks and simulation so far).
demo: setup
	$(PY) -m sapi_sumo networks --png
	$(PY) -m sapi_sumo simulate --scenario four_leg_signalised --scenario t_priority --density medium --runs 1 --duration-s 120 --out tracks/demo

test: setup
	$(PY) -m ruff check sapi_sumo tests
	$(PY) -m pytest

lint: setup
	$(PY) -m ruff check sapi_sumo tests
	$(PY) -m ruff format --check sapi_sumo tests

bench: setup
	$(PY) -m sapi_sumo bench

clean:
	rm -rf tracks data runs reports networks/*/*.net.xml networks/*/*.sha256
