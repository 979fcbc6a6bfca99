# kickbench: `make run` runs the default job on MuJoCo, `make test` the test suite.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
DEFAULT_SCENARIO ?= paper_table1
JOBS ?= $(shell nproc 2>/dev/null || echo 2)

.PHONY: run test test-all install install-all clean

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip

$(VENV)/.installed-mujoco: pyproject.toml | $(PY)
	$(PIP) install --quiet -e '.[mujoco,test]'
	touch $@

$(VENV)/.installed-all: pyproject.toml | $(PY)
	$(PIP) install --quiet -e '.[all,test]'
	touch $@ $(VENV)/.installed-mujoco

install: $(VENV)/.installed-mujoco
install-all: $(VENV)/.installed-all

# The default job: the paper's Table I on MuJoCo, its report regenerated into reports/.
run: install
	rm -rf results/$(DEFAULT_SCENARIO)
	$(VENV)/bin/kickbench run scenarios/$(DEFAULT_SCENARIO).toml --backend mujoco --jobs $(JOBS) --out results/$(DEFAULT_SCENARIO)
	-MUJOCO_GL=egl $(PY) tools/plot_kick.py --scenario scenarios/$(DEFAULT_SCENARIO).toml --out results/$(DEFAULT_SCENARIO)  # plots need EGL; the report goes on without them
	MUJOCO_GL=egl $(VENV)/bin/kickbench report results/$(DEFAULT_SCENARIO) --gifs  # GIFs need EGL; without it a warning, the report goes on
	rm -rf reports/$(DEFAULT_SCENARIO) && cp -r results/$(DEFAULT_SCENARIO) reports/$(DEFAULT_SCENARIO)

# KICKBENCH_REQUIRE: what each install provides must import (tests/test_environment.py), so a
# broken engine install fails by name instead of skipping that engine's tests
test: install
	KICKBENCH_REQUIRE="mujoco mujoco.mjx warp jax distributed" MUJOCO_GL=egl $(PY) -m pytest -q -p no:cacheprovider

test-all: install-all
	KICKBENCH_REQUIRE="mujoco mujoco.mjx warp jax distributed pybullet dartpy" MUJOCO_GL=egl $(PY) -m pytest -q -p no:cacheprovider

clean:
	rm -rf $(VENV) results/*/ .pytest_cache
