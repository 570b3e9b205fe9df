# pmx: every target that needs the environment creates it first (a fresh clone needs no manual step).
PY      ?= python3.11
VENV    ?= .venv
PYTHON  := $(VENV)/bin/python
STAMP   := $(VENV)/.pmx-installed
EXTRAS  ?= dev
# (EXTRAS=dev,cuda on an NVIDIA box: jax's CUDA build; docs/installation.md)
export PYTHONUNBUFFERED := 1

.PHONY: setup test test-long test-fast test-warp bench bench-first-hour train-policy eval see-policy train-estimator assets clean-venv

$(STAMP): pyproject.toml
	@test -x $(PYTHON) || $(PY) -m venv $(VENV) || python3 -m venv $(VENV)
	$(PYTHON) -m pip install -q --upgrade pip
	$(PYTHON) -m pip install -q -e ".[$(EXTRAS)]"
	$(PYTHON) -m pmx.g1 build
	@touch $(STAMP)

setup: $(STAMP)

assets: $(STAMP)
	$(PYTHON) -m pmx.g1 build

# Two worker processes (pytest-xdist), one per core of the 2-core box; a test file stays on one worker,
# so its module-scoped compiled envs and trainers are still built once (docs/testing.md).
TEST_JOBS ?= 2
# The tests marked `warp` need the optional warp extra (MJX-Warp): `make test-warp` installs it and runs them.
# The tests marked `long` run the trainer command end to end in several processes (interrupted and resumed
# runs, two devices, PBHC's resume): `make test-long` runs them; CI (.ci/run) runs all three targets.
test: $(STAMP)
	$(PYTHON) -m pytest -q -n $(TEST_JOBS) --dist loadfile -m "not warp and not long" tests

test-long: $(STAMP)
	$(PYTHON) -m pytest -q -n $(TEST_JOBS) --dist loadfile -m "long and not warp" tests

test-fast: $(STAMP)
	$(PYTHON) -m pytest -q -n $(TEST_JOBS) --dist loadfile -m "not slow and not warp and not long" tests

test-warp: $(STAMP)
	$(PYTHON) -m pip install -q -e ".[$(EXTRAS),warp]"
	$(PYTHON) -m pytest -q -p no:xdist -m warp tests

bench: $(STAMP)
	$(PYTHON) -m bench.env_throughput --envs 16 64 --steps 20
	$(PYTHON) -m bench.eval_speed
	$(PYTHON) -m bench.retarget_speed
	$(PYTHON) -m bench.synth_speed
	$(PYTHON) -m bench.estimator_speed --preset cpu
	$(PYTHON) -m bench.estimator_speed --memory --preset paper --spe-chunk 0 512

# The timings the README quotes for these targets: python -m bench.first_hour (experiments/results/cpu_bench/).
bench-first-hour: $(STAMP)
	$(PYTHON) -m bench.first_hour

# 64 worlds x 20 iterations of 24 steps = 30,720 env steps: a check that the pipeline runs on a CPU, not a
# policy that tracks (the committed one: 83 M env steps, one 10-minute command on one H200; make see-policy).
train-policy: $(STAMP)
	$(PYTHON) -m pmx.train_policy --policy psp --num-envs 64 --iterations 20 --checkpoint-every 10 \
		--out runs/default_psp_$$(date +%Y%m%d_%H%M%S)
	@echo "[make] this CPU-sized run (30,720 env steps) checks that the pipeline runs; expect its policy to fall in every trial."
	@echo "[make] A policy that tracks took 83 M env steps, one 10-minute command on one H200"
	@echo "[make] (experiments/results/psp_vs_beyondmimic_gpu/README.md): make see-policy evaluates and renders it here."

# make eval: the newest run under runs/ (or EVAL_RUN=DIR) in CPU MuJoCo, on the motion it was trained on.
EVAL_RUN    ?= $(shell ls -td runs/*/policy 2>/dev/null | head -n 1 | xargs -r dirname)
EVAL_TRIALS ?= 4
eval: $(STAMP)
	@test -n "$(EVAL_RUN)" || { echo "make eval: no run with a policy bundle under runs/: make train-policy first, or make eval EVAL_RUN=DIR" >&2; exit 2; }
	$(PYTHON) -m pmx.eval policy --run $(EVAL_RUN) --trials $(EVAL_TRIALS)

# make see-policy: the PSP policy trained on one H200 (committed; experiments/results/psp_vs_beyondmimic_gpu/) on
# tests/data's copy of the clip it was trained on: 2 trials, a video and a still (SEE_STILL) of trial 0.
SEE_RUN   ?= experiments/results/psp_vs_beyondmimic_gpu/psp
SEE_OUT   ?= runs/see_policy
SEE_STILL ?= $(SEE_OUT)/handsup.png
see-policy: $(STAMP)
	@mkdir -p $(SEE_OUT)
	$(PYTHON) -m pmx.eval policy --run $(SEE_RUN) --motion tests/data/B_HandsUp.csv --input-fps 60 --trials 2 \
		--fca-labels any --quiet --json $(SEE_OUT)/result.json --video $(SEE_OUT)/handsup.mp4 --video-still $(SEE_STILL)

# The bundled synthetic MotionPRO-style dataset (4 subjects x 9 motions x 90 frames; S04 is held out as
# the test subject): made by pmx's own generator (35-80 s on the 2-core dev box), remade when the
# generator's code changes or when a previous run was interrupted (no completion stamp).
SYNTH_DATA  ?= data/synth_default
SYNTH_STAMP := $(SYNTH_DATA)/.pmx-complete
$(SYNTH_STAMP): $(STAMP) $(wildcard pmx/data/*.py pmx/body/*.py)
	rm -rf $(SYNTH_DATA)
	$(PYTHON) -m pmx.data synth --default --out $(SYNTH_DATA) --occlusion 0.3 --camera-drift 0.3
	@touch $@

# A fixed number of epochs and the fixed (cosine) schedule, no wall-clock cap: the result does not depend
# on the machine's speed or load (synthesis and 20 epochs take about 7 min on the idle 2-core box). The last
# line prints the epochs trained and the held-out subject's metrics (docs/estimator.md). EST_SEED picks the seed.
EST_EPOCHS  ?= 20
EST_SEED    ?= 0
train-estimator: $(SYNTH_STAMP)
	$(PYTHON) -m pmx.estimator train --data $(SYNTH_DATA) --config cpu --epochs $(EST_EPOCHS) --seed $(EST_SEED) \
		--out runs/estimator_cpu_s$(EST_SEED)_$$(date +%Y%m%d_%H%M%S)

clean-venv:
	rm -rf $(VENV)
