# The two quickstart commands: `make up` (train locally) and `make test` (the test suite).
# Both create the virtual environment from the repo's own files first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup up test lint bench clean image credentials test-deploy bench-peers

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

up: $(STAMP)
	$(BIN)/seasnake up $(ARGS)

# Static tools (lint-imports, mypy) read the package through a view of symlinks, where every
# module sits at its installed name ([tool.mypy] in pyproject.toml says why).
VIEW := $(VENV)/typecheck
PACKAGE_FOLDERS := common services cli deploy

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	mkdir -p $(VIEW)/seasnake
	ln -sfn ../../../package/__init__.py $(VIEW)/seasnake/__init__.py
	for folder in $(PACKAGE_FOLDERS); do ln -sfn ../../../$$folder $(VIEW)/seasnake/$$folder; done
	PYTHONPATH=$(VIEW) $(BIN)/lint-imports --no-cache  # the layering contract in pyproject.toml
	$(BIN)/mypy -p seasnake.common -p seasnake.services -p seasnake.cli > $(VENV)/mypy.out; \
		status=$$?; sed 's#^$(VIEW)/seasnake/##' $(VENV)/mypy.out; exit $$status

test: $(STAMP) lint
	$(BIN)/python -m pytest -q $(ARGS)

# The project's image (deploy/image.sh: python:3.11-slim + PyTorch's CPU index where Docker Hub
# answers, else a debootstrap base + a wheelhouse pip fills here). SEASNAKE_IMAGE names it.
image: $(STAMP)
	PYTHON=$(abspath $(BIN)/python) bash deploy/image.sh

# The compose deployment's credentials (mutual TLS + ACL; deploy/credentials.sh), once before
# `docker compose -f deploy/compose.yaml up`. ARGS: more `seasnake certs` options.
credentials: $(STAMP)
	PYTHON=$(abspath $(BIN)/python) bash deploy/credentials.sh deploy/credentials $(ARGS)

# The deployment tests (tests_deploy/): engine, image, compose up/scale/kill/down, two hosts.
test-deploy: $(STAMP)
	PYTHON=$(abspath $(BIN)/python) $(BIN)/python -m pytest -s -p no:cacheprovider \
		--rootdir=. tests_deploy $(ARGS)

# The peer comparison (bench/peers/run.py: seasnake vs SB3 A2C/PPO vs RLlib APPO, ~25 min). Its
# libraries live in their own .venv-peers (bench/peers/requirements.txt), not in the project's
# dependencies; ARGS go to run.py (e.g. ARGS="--envs cartpole --max-seconds 60").
PEERS := .venv-peers
$(PEERS)/.installed: bench/peers/requirements.txt pyproject.toml
	test -x $(PEERS)/bin/python || $(PYTHON) -m venv $(PEERS)
	$(PEERS)/bin/python -m pip install --quiet -r bench/peers/requirements.txt
	touch $(PEERS)/.installed

bench-peers: $(STAMP) $(PEERS)/.installed
	$(PEERS)/bin/python bench/peers/run.py $(ARGS)

clean:
	rm -rf $(VENV) $(PEERS) runs .pytest_cache .ruff_cache
