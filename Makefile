# PDRL: `make demo` runs the main job on the embedded synthetic default, `make test` the tests.
# Every target installs what it needs, so each works from a clean clone.

PYTHON_BASE ?= python3.11
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
HIGHD_DIR ?=
SCENARIO ?= synthetic
STAMP := $(VENV)/.installed

.PHONY: setup net synth convert-highd convert-conditions stats predictor evaluate test test-all test-install lint typecheck check demo reproduce train-dense conditions bench clean

setup: $(STAMP)

# torch first and pinned (a CPU wheel on these machines); an unpinned torch pulls a CUDA build.
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON_BASE) -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q torch==2.13.0
	$(PIP) install -q -e ".[dev]"
	touch $(STAMP)

net: $(STAMP)
	$(PY) -m sumo_net

ifeq ($(strip $(HIGHD_DIR)),)
# SCENARIO=synthetic-dense or synthetic-congested: the other traffic conditions (docs/synthetic.md)
synth: $(STAMP)
	$(PY) -m highd2sumo.make_default synth --config $(SCENARIO)

convert-highd: $(STAMP)
	$(PY) -m highd2sumo.make_default convert --config $(SCENARIO)

# the default and the dense and congested conditions
convert-conditions: $(STAMP)
	for s in synthetic synthetic-dense synthetic-congested; do $(PY) -m highd2sumo.make_default convert --config $$s || exit 1; done
else
convert-highd: $(STAMP)
	$(PY) -m highd2sumo convert --highd "$(HIGHD_DIR)" --out data/scenarios/highd --skip-invalid
endif

stats: $(STAMP)
	$(PY) -m highd2sumo.make_default stats --config $(SCENARIO)

test: $(STAMP)
	$(PY) -m pytest -n 2

test-all: $(STAMP)
	$(PY) -m pytest -n 2 -m ""

# pip install . into a fresh venv outside the repo, then the commands from another folder (about 5 min)
test-install: $(STAMP)
	$(PY) -m pytest -m slow tests/test_install.py

lint: $(STAMP)
	$(VENV)/bin/ruff check .

# mypy over pdrl, highd2sumo and sumo_net (configured in pyproject.toml: strict for sim, envs, agents)
typecheck: $(STAMP)
	$(PY) -m mypy

# what CI runs besides the tests
check: lint typecheck

# the lane-change intention / TTLC predictor on the default dataset: train, then the test-split report
predictor: convert-highd
	$(PY) -m pdrl predictor train --config $(SCENARIO) --evaluate

# evaluate every run under runs/ (or RUNS="dir ...") beside the rule-based policies -> results/
RUNS ?= $(wildcard runs/*__*)
evaluate: $(STAMP)
	$(PY) -m pdrl evaluate $(RUNS) --out results

# the whole pipeline at a small budget (about 10 min on 2 cores), resumable
demo: $(STAMP)
	$(PY) -m pdrl demo --preset demo

# the paper's budget: 5 variants x 3 state modes x 3 seeds x 7000 episodes
reproduce: $(STAMP)
	$(PY) -m pdrl demo --preset reproduce

# issue 23: DQN in the three state modes, three seeds, trained on the dense condition (published, about 1 h)
train-dense: $(STAMP)
	$(PY) -m highd2sumo.make_default convert --config synthetic-dense
	$(PY) -m pdrl sweep --scenario synthetic-dense --variants dqn --states base,ground_truth,predicted \
		--seeds 1,2,3 --episodes 7000 --set eval_every=0 --predictor-checkpoint docs/results/predictor/best.pt \
		--runs-dir runs/dense --published docs/results/agents-dense --train-only

# the grid's published agents and the rule drivers in each traffic condition (and the dense-trained DQN
# where published), 1,000 test episodes each, then the section on the results page
# the grid's seeds 1-3 (the results page's), also once more seeds are published; CONDITION_AGENTS="..." for others
CONDITION_AGENTS ?= docs/results/agents/*__s[123]__*/
conditions: convert-conditions
	$(PY) -m pdrl conditions $(CONDITION_AGENTS) $(if $(wildcard docs/results/agents-dense/*),--trained-for dense=docs/results/agents-dense) \
		--episodes 1000 --out results/conditions
	$(PY) -m pdrl report docs/results --conditions results/conditions --out docs/results

# every benchmark at its default size (learning.py trains each variant: about 2 h; run it alone)
BENCHES ?= convert synth env_speed env_memory train_speed predictor_speed predictor_forward evaluate_speed
bench: convert-highd
	$(PIP) install -q -e ".[dev,bench]"
	for b in $(BENCHES); do $(PY) benchmarks/$$b.py || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .mypy_cache
