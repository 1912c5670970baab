# neorl-torch: `make run` and `make test` create .venv on first use and install into it.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: install run test bench lint clean mutate encoder

install: $(STAMP)

# Exact versions come from constraints.txt; pyproject.toml keeps the ranges users get.
$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -c constraints.txt -e ".[dev]"
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/neorl-torch study configs/quickstart.yaml

test: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) benchmarks/bench_env.py
	$(PY) benchmarks/bench_agent.py
	$(PY) benchmarks/arm_speed.py --profile "PPO NRES"

# Mutation testing of core modules (benchmarks/mutate.py; MODULES=metrics picks some). mutmut is
# installed here on demand, not with the dev extra: it is slow and not run in CI.
mutate: $(STAMP)
	$(PY) -m pip install --quiet --disable-pip-version-check -c constraints.txt mutmut==3.8.1
	$(PY) benchmarks/mutate.py $(MODULES)

# Train the shipped water-maze encoder again (a few minutes of one core) and check that its
# SHA-256 is the one neorl_torch/envs/shipped_encoder.py records: rebuilt bit for bit.
encoder: $(STAMP)
	$(PY) -m neorl_torch.envs.shipped_encoder --rebuild --out artifacts/watermaze_encoder.rebuilt.pt

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache *.egg-info
