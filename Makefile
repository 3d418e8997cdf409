# posecontrol: `make demo`, `make test`, `make bench`. Each target sets up what it needs.
SHELL := /bin/bash
PY313 := $(shell tools/find-python.sh 3.13)
PY311 := $(shell tools/find-python.sh 3.11)
VENV := .venv
VENV311 := .venv311
VENV_EXTRAS := .venv-extras
PYTHON := $(VENV)/bin/python
PYTHON311 := $(VENV311)/bin/python
PYTHON_EXTRAS := $(VENV_EXTRAS)/bin/python
# The tests that need the optional extras (requirements-extras.txt); they skip without them.
EXTRAS_TESTS := tests/extras tests/core/test_warp_trials.py
DEMO_OUT ?= out/demo

.PHONY: demo test lint test-core test-311 test-blender test-extras bench results venv venv311 \
	venv-extras clean package

venv: $(VENV)/.installed
$(VENV)/.installed: requirements.txt requirements-blender53.txt
	test -x $(PYTHON) || $(PY313) -m venv $(VENV)
	$(PYTHON) -m pip install -q --upgrade pip
	$(PYTHON) -m pip install -q -r requirements.txt -r requirements-blender53.txt
	touch $@

venv311: $(VENV311)/.installed
$(VENV311)/.installed: requirements.txt requirements-blender45.txt
	test -x $(PYTHON311) || $(PY311) -m venv $(VENV311)
	$(PYTHON311) -m pip install -q --upgrade pip
	$(PYTHON311) -m pip install -q -r requirements.txt -r requirements-blender45.txt
	touch $@

# The optional extras (Ray for sweep/bake-all --ray, MuJoCo Warp for --backend warp) beside
# bpy 5.3, in a virtual environment of their own, so that `make test` never needs them.
venv-extras: $(VENV_EXTRAS)/.installed
$(VENV_EXTRAS)/.installed: requirements.txt requirements-blender53.txt requirements-extras.txt
	test -x $(PYTHON_EXTRAS) || $(PY313) -m venv $(VENV_EXTRAS)
	$(PYTHON_EXTRAS) -m pip install -q --upgrade pip
	$(PYTHON_EXTRAS) -m pip install -q -r requirements.txt -r requirements-blender53.txt \
	  -r requirements-extras.txt
	touch $@

# Synthesize the bundled walker's gait, bake it into a Blender scene, render the clip.
demo: venv
	$(PYTHON) -m posecontrol run examples/walker_walk.toml --out $(DEMO_OUT) --filmstrip --render
	@echo "results are in $(DEMO_OUT)/: summary.json, controller.json, filmstrip.png, score.png,"
	@echo "scene.blend (open it in Blender 4.5+), clip.mp4, strobe.png and frames/"

# The slowest tests are listed after each run, so that a suite grown slower says where.
test: venv venv311 lint
	$(PYTHON) -m pytest -q --durations=15 tests
	$(PYTHON311) -m pytest -q --durations=15 tests

lint: venv
	$(PYTHON) -m ruff check .

test-core: venv
	$(PYTHON) -m pytest -q tests/core

# The tests of the extras, with the extras installed (CI runs this after `make test`): Ray
# sweeps on a 2-node cluster, bake-all on Ray, the pip-installed `posecontrol` command, Warp.
test-extras: venv-extras
	$(PYTHON_EXTRAS) -m pip install -q ".[ray,warp]"  # this checkout, rebuilt every time
	$(PYTHON_EXTRAS) -m pytest -q -rs $(EXTRAS_TESTS)

# The extension in a real Blender binary: BLENDER=/path/to/blender, or Debian's Blender
# provisioned into a chroot (exit 3 from the script: not possible here, said why, skipped).
test-blender: venv
	@blender=$$(tools/provision-blender.sh) || { status=$$?; \
	  if [ $$status -eq 3 ]; then echo "real-Blender tests skipped: see the reason above"; exit 0; fi; \
	  exit $$status; }; \
	POSECONTROL_BLENDER=$$blender $(PYTHON) -m pytest -q tests/real_blender

# Trials per second on each backend: MuJoCo Warp's side only where .venv-extras exists.
bench: venv
	$(PYTHON) -m benchmarks.bench_synthesis
	@if [ -x $(PYTHON_EXTRAS) ]; then $(PYTHON_EXTRAS) -m benchmarks.bench_backends; \
	else $(PYTHON) -m benchmarks.bench_backends; fi

results: venv
	$(PYTHON) tools/results_table.py README.md

# The extension zips (linux-x64, macos-arm64, windows-x64) with the MuJoCo wheels, built and
# validated by Blender's own blender_ext.py; wheels are downloaded, never committed.
package: venv
	$(PYTHON) tools/package.py --dist dist

clean:
	rm -rf $(VENV) $(VENV311) $(VENV_EXTRAS) dist out build *.egg-info
