# The two set-up commands of the README: `make demo` and `make test`.
# Both create the virtual environment (.venv) and install sumo-pf with SUMO from PyPI first.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo test perf venv clean

$(BIN)/sumo-pf: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test,dask]'
	touch $@

venv: $(BIN)/sumo-pf

# The main job on the bundled real sample (NGSIM I-80): estimate each target driver with the
# particle filter on 3 s of history, predict 5 s in SUMO, and compare with constant speed.
demo: venv
	$(BIN)/sumo-pf run --model idm-pf --targets 10 --history 3 --horizon 5 --seed 1 --out runs/demo-idm-pf --force
	$(BIN)/sumo-pf run --model const-speed --targets 10 --history 3 --horizon 5 --seed 1 --out runs/demo-const-speed --force

test: venv
	OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q -n 2

# Performance (not the paper's experiment, which is `sumo-pf bench`): the filter's
# particle-updates per second and the closed loop's cost per step.
perf: venv
	$(BIN)/python tools/perf_filter.py
	$(BIN)/python tools/perf_cosim.py

clean:
	rm -rf $(VENV) runs .pytest_cache
