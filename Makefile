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
	$(PY) -m pytest

demo: $(STAMP)
	.venv/bin/surgeme demo $(WORKDIR)

BENCHES := $(wildcard bench/ingest.py bench/stream.py)

bench: $(STAMP)
	@for b in $(BENCHES); do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf .venv work
