# Two commands on a fresh machine: `make demo` and `make test`. Both install everything first.
PY      ?= python3.11
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
SYSSTAMP := .sysdeps.stamp
WORKERS ?= 2
# RL=0 skips the optional [rl] extra (CPU-only torch + stable-baselines3, ~200 MB); tests/rl then skip.
# `make demo` installs without it unless RL=1 is on its command line.
# The +cpu torch pinned in pyproject.toml is installed first, alone, from TORCH_INDEX (the CPU wheel
# index; TORCH_INDEX= to use only pip's configured indexes), then everything else without that index.
RL      ?= 1
TORCH_INDEX ?= https://download.pytorch.org/whl/cpu
comma   := ,
EXTRAS  := test,dev$(if $(filter 1,$(RL)),$(comma)rl)
TORCH_PIN := $(shell sed -n 's/^ *"\(torch==[^"]*\)",*$$/\1/p' pyproject.toml)
DEMO_DIR ?= runs/demo

# System tools the tests use: C compilers, Graphviz, cppcheck, cross toolchains, can-utils, Node.
# Each entry is tool:Debian-packages (comma-separated). Only the packages of tools missing from
# PATH are installed: asking apt for a tool that is already there can fail (a NodeSource nodejs,
# for one, conflicts with Debian's npm package although it ships npm itself).
SYSTOOLS := gcc:gcc clang:clang dot:graphviz cppcheck:cppcheck \
	arm-none-eabi-gcc:gcc-arm-none-eabi,libnewlib-arm-none-eabi avr-gcc:gcc-avr,avr-libc \
	log2asc:can-utils node:nodejs npm:npm

.PHONY: install sysdeps demo test bench lint fmt clean fuzz soak

$(SYSSTAMP):
	@missing=""; pkgs=""; for t in $(SYSTOOLS); do b=$${t%%:*}; \
	  command -v $$b >/dev/null 2>&1 || { missing="$$missing $$b"; pkgs="$$pkgs $$(echo $${t#*:} | tr , ' ')"; }; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing system tools (missing:$$missing)"; \
	  if [ "$$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$pkgs >/dev/null || exit 1; \
	fi
	@touch $@

sysdeps: $(SYSSTAMP)

# The real MicroPython VM (WebAssembly build, runs under Node) used by verification.
NODESTAMP := node_modules/.installed
$(NODESTAMP): package.json package-lock.json | $(SYSSTAMP)
	npm ci --no-audit --no-fund --silent
	@touch $@

# Two stamps: the base install (test,dev extras) and the base plus the [rl] extra (torch). `make test`
# and `make install` take RL (default 1); `make demo` needs only the base unless RL=1 is given on the
# command line, so a newcomer's demo never downloads torch.
BASESTAMP := $(VENV)/.installed-base
RLSTAMP   := $(VENV)/.installed-rl
STAMP     := $(if $(filter 1,$(RL)),$(RLSTAMP),$(BASESTAMP))

# A venv installed under the old single stamp (.venv/.installed, newer than pyproject.toml) counts.
LEGACY := $(VENV)/.installed

$(BASESTAMP): pyproject.toml | $(SYSSTAMP)
	@if [ "$(LEGACY)" -nt pyproject.toml ]; then touch $@; exit 0; fi; \
	command -v $(PY) >/dev/null 2>&1 || { echo "need $(PY) on PATH"; exit 1; }; set -x; \
	$(PY) -m venv $(VENV) && \
	$(BIN)/python -m pip install -q --upgrade pip && \
	$(BIN)/python -m pip install -q -e ".[test,dev]" && touch $@

$(RLSTAMP): pyproject.toml $(BASESTAMP)
	@if [ "$(LEGACY)" -nt pyproject.toml ] && $(BIN)/python -c "import torch, stable_baselines3" 2>/dev/null; then \
	  touch $@; exit 0; fi; set -x; \
	$(BIN)/python -m pip install -q --no-deps "$(TORCH_PIN)" $(if $(TORCH_INDEX),--extra-index-url $(TORCH_INDEX)) && \
	$(BIN)/python -m pip install -q -e ".[$(EXTRAS)]" && touch $@

install: $(STAMP) $(NODESTAMP)

DEMO_STAMP := $(if $(filter command line,$(origin RL)),$(STAMP),$(BASESTAMP))

# The demo: about two minutes after the install; the RL step runs only when the [rl] extra is present.
demo: $(DEMO_STAMP) $(NODESTAMP)
	bash toolkit/demo.sh $(DEMO_DIR)

test: install
	$(BIN)/python -m pytest -n $(WORKERS) -q

bench: install
	@for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

# Longer libFuzzer runs of the firmware's frame decoders (make test runs a few seconds of each).
fuzz: install
	$(BIN)/python -m hil.fuzz --bus can --seconds 300
	$(BIN)/python -m hil.fuzz --bus mavlink --seconds 300

# 100k lockstep SITL steps with faults: firmware RSS must stay flat, no unplanned frame loss.
soak: install
	$(BIN)/python -m toolkit.soak --steps 100000

lint: install
	$(BIN)/ruff check .

fmt: install
	$(BIN)/ruff format .

clean:
	rm -rf $(VENV) $(SYSSTAMP) runs build *.egg-info
