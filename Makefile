# Set-up is a stamp: the venv is rebuilt only when pyproject.toml changes.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
# CPU build unless the venv already has a torch (a GPU user installs theirs first).
TORCH ?= torch==2.13.0
STAMP := $(VENV)/.installed
# The ray extra lives in a venv of its own: ray[rllib] pins another gymnasium (1.2.2)
# than the default install's, and the default suite must not need Ray.
RAY_VENV := .venv-ray
RAY_PY := $(RAY_VENV)/bin/python
RAY_STAMP := $(RAY_VENV)/.installed

.PHONY: setup run study study-4lane-v3 study-drivers study-budget ladder test lint bench setup-ray test-ray

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -c "import torch" 2>/dev/null || $(PY) -m pip install -q "$(TORCH)"
	$(PY) -m pip install -q -e ".[dev,torchrl]"
	touch $(STAMP)

setup: $(STAMP)

# The benchmark (docs/results/benchmark.md): the paper's road and reward (4lane_paper),
# recorded from the rule-based drivers, on which a crawler cannot pass for a good driver.
BENCHMARK := scenario=4lane_paper record.demonstrators=drivers

run: $(STAMP)
	$(PY) -m sumo_grid.run $(BENCHMARK) $(ARGS)

# The default study on 3 seeds in each simulator (SUMO and the highway-env twin, 6 runs),
# then the report over the six runs (the Sensitivity check, per-run statistics, both
# evaluation modes, the full transfer matrix, the claims) published in place of the old
# one. Finished stages are kept: rerunning resumes. STUDY_SEEDS=0,1,2,3 for more seeds,
# STUDY_SIMS=sumo for one.
STUDY_SEEDS ?= 0,1,2
STUDY_SIMS ?= sumo,highway
STUDY_SCENARIO ?= 4lane_paper
STUDY_POPULATION ?= record.demonstrators=drivers
STUDY_TAG ?= -drivers
STUDY_OUT ?= docs/results/study-4lane_paper-drivers
comma := ,
STUDY_RUNS = $(foreach m,$(subst $(comma), ,$(STUDY_SIMS)),$(foreach s,$(subst $(comma), ,$(STUDY_SEEDS)),runs/$(STUDY_SCENARIO)-$(m)$(STUDY_TAG)-seed$(s)))
# Each run's bundle is the study's record, committed under $(STUDY_OUT)/runs/<run>/: a run
# whose bundle there matches its configuration is not rerun (a new machine adds only the
# missing seeds), and the report is made from the bundles.
STUDY_BUNDLES = $(patsubst runs/%,$(STUDY_OUT)/runs/%,$(STUDY_RUNS))
# Runs that outlived the machine that started them travel as carries, committed under
# $(STUDY_OUT)/carry/<run>/ (python -m sumo_grid.study.carry pack --unfinished RUN...
# --into $(STUDY_OUT)/carry): unpacked here before the runs go on, and pruned once a
# published bundle has gone past them.
STUDY_CARRIES = $(dir $(wildcard $(STUDY_OUT)/carry/*/carry.json))

study: $(STAMP)
	$(if $(STUDY_CARRIES),$(PY) -m sumo_grid.study.carry unpack $(STUDY_CARRIES) --into runs/)
	$(PY) -m sumo_grid.run -m seed=$(STUDY_SEEDS) scenario=$(STUDY_SCENARIO) simulator=$(STUDY_SIMS) $(STUDY_POPULATION) bundles=$(STUDY_OUT)/runs $(ARGS)
	$(PY) -m sumo_grid.study.carry prune $(STUDY_OUT)/carry --bundles $(STUDY_OUT)/runs
	test ! -d $(STUDY_OUT) || find $(STUDY_OUT) -mindepth 1 -maxdepth 1 ! -name runs ! -name carry -exec rm -rf {} +
	$(PY) -m sumo_grid.report.crosssim $(STUDY_BUNDLES) --out $(STUDY_OUT) $(if $(STUDY_AGAINST),--against $(STUDY_AGAINST)) --command "make $(STUDY_TARGET) STUDY_SEEDS=$(STUDY_SEEDS) STUDY_SIMS=$(STUDY_SIMS)"

# The former default, kept for comparison: 4lane v3 (its survival-heavy reward) with IPPO
# demonstrators, and with the rule-based drivers.
study-4lane-v3: STUDY_SCENARIO = 4lane
study-4lane-v3: STUDY_POPULATION =
study-4lane-v3: STUDY_TAG =
study-4lane-v3: STUDY_OUT = docs/results/study-4lane-v3-default
study-4lane-v3: STUDY_TARGET = study-4lane-v3
study-4lane-v3: study
study-drivers: STUDY_SCENARIO = 4lane
study-drivers: STUDY_OUT = docs/results/study-4lane-drivers
study-drivers: STUDY_TARGET = study-drivers
study-drivers: study
# The benchmark study at budget=study (the budget ladder's preset), its Claims beside the
# default study's verdicts (crosssim --against the default study's bundles).
study-budget: STUDY_POPULATION = record.demonstrators=drivers budget=study
study-budget: STUDY_TAG = -drivers-study
study-budget: STUDY_OUT = docs/results/study-4lane_paper-study
study-budget: STUDY_AGAINST = $(wildcard docs/results/study-4lane_paper-drivers/runs/*)
study-budget: STUDY_TARGET = study-budget
study-budget: study
STUDY_TARGET ?= study
STUDY_AGAINST ?=

# The budget ladder (issue 34, docs/results/budget_ladder.md): from the benchmark's seed-0
# SUMO run (`make run`'s folder, run first where it is missing), each budget axis at
# LADDER_RUNGS times the default, rerunning only the stages an axis changes; every rung's
# bundle is kept in docs/results/budget_ladder/runs (a rung whose bundle matches is not
# rerun). LADDER_PRESET=sumo_grid/conf/budget/study.yaml writes the proposed budget=study;
# ARGS=--bundled remakes the page from the committed bundles alone, running nothing.
LADDER_AXES ?= recorded,generalist,finetune,finetune_same,bc_demos,airl,airl_absorbing
LADDER_RUNGS ?= 1,4,16,64,256
LADDER_OUT ?= docs/results/budget_ladder.md
LADDER_PRESET ?=
# Rungs under way when their machine went travel as carries (docs/results/budget_ladder/carry).
LADDER_CARRIES = $(dir $(wildcard docs/results/budget_ladder/carry/*/carry.json))
ladder: $(STAMP)
	$(if $(LADDER_CARRIES),$(PY) -m sumo_grid.study.carry unpack $(LADDER_CARRIES) --into runs/ladder/)
	$(PY) -m sumo_grid.analysis.budget_ladder --scenario 4lane_paper --simulator sumo --seed 0 \
		--axes $(LADDER_AXES) --rungs $(LADDER_RUNGS) --bundles docs/results/budget_ladder/runs \
		--out $(LADDER_OUT) $(if $(LADDER_PRESET),--write-preset $(LADDER_PRESET)) \
		record.demonstrators=drivers $(ARGS)
	$(PY) -m sumo_grid.study.carry prune docs/results/budget_ladder/carry --bundles docs/results/budget_ladder/runs

test: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m pytest $(ARGS)

$(RAY_STAMP): pyproject.toml
	test -x $(RAY_PY) || $(PYTHON) -m venv $(RAY_VENV)
	$(RAY_PY) -m pip install -q --upgrade pip
	$(RAY_PY) -c "import torch" 2>/dev/null || $(RAY_PY) -m pip install -q "$(TORCH)"
	$(RAY_PY) -m pip install -q -e ".[ray,dev]"
	touch $(RAY_STAMP)

setup-ray: $(RAY_STAMP)

# Fails, rather than skipping every test, when Ray did not install.
test-ray: $(RAY_STAMP)
	$(RAY_PY) -c "import ray, ray.rllib"
	$(RAY_PY) -m pytest tests/test_ray.py tests/test_ray_launcher.py $(ARGS)

bench: $(STAMP)
	$(PY) benchmarks/env_throughput.py
