# make demo: the main job (generate held-out objects, roll out every task, write videos and figures)
# make test: the test suite
# Both create or reuse .venv and install what they need (scripts/setup_env.sh).
PY := .venv/bin/python

.PHONY: setup demo test bench
setup:
	@bash scripts/setup_env.sh

demo: setup
	$(PY) baselines/demo.py --out demo_output

test: setup
	$(PY) -m pytest -q tests

bench: setup
	$(PY) baselines/bench_env.py --out results/bench_env.json
