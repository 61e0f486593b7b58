# Two commands do everything on a fresh machine: `make demo` and `make test`.
PY := .venv/bin/python
STAMP := .venv/.installed
WORKDIR ?= work/demo

.PHONY: install test lint demo bench clean

install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	python3 -m venv .venv
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c constraints.txt -e '.[dev]'
	touch $(STAMP)

lint: $(STAMP)
	.venv/bin/ruff check surgeme tests bench
	.venv/bin/ruff format --check surgeme tests bench

test: lint
	$(PY) -m pytest -n auto --dist loadfile --no-loadscope-reorder

demo: $(STAMP)
	.venv/bin/surgeme demo $(WORKDIR)

# Every bench, run one after another; each exits non-zero when it misses a target (or is missing).
# All of them run before the target fails, naming those that failed. `make bench BENCH_ARGS=--quick`.
BENCHES := bench/ingest.py bench/stream.py bench/train.py bench/online.py bench/proxy.py bench/recipe.py

bench: $(STAMP)
	@failed=""; \
	for b in $(BENCHES); do \
		echo "== $$b"; \
		$(PY) $$b $(BENCH_ARGS) || failed="$$failed $$b"; \
	done; \
	if [ -n "$$failed" ]; then echo "== failed:$$failed"; exit 1; fi; \
	echo "== every bench met its targets"

clean:
	rm -rf .venv work
