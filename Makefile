# xcheck: `make demo` and `make test` install what is missing, then run.
#   make demo                      paired SPH + OpenFOAM duct case and its report
#   make test                      the test suite (fast tier, then the engine tier)
#   make test-fast                 the fast tier only: no engine runs (under 30 s)
#   make compare SCENE=... [SET="key=value ..."] [NP=2]
#   make run SCENE=... METHOD=sph|foam [SET=...] [NP=2]
#   make bench SCENE=... [SET=...]   error versus wall time, three resolutions per method
#   make stability SCENE=... [SET=...] SPH stability sweep over time step and sound speed
#   make plugin                    (re)build xcheck's LAMMPS plugin (sph_case/plugins/; make setup does)
#   make calibrate                 re-measure the SPH wall offset and body offset (sph_case/*_offset.json)
#   make throughput                SPH atom-steps/s of every shipped scene on 1 and 2 ranks

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
SCENE  ?= scenes/duct.toml
METHOD ?= sph
NP     ?= $(shell n=$$(nproc 2>/dev/null || echo 1); [ $$n -gt 2 ] && n=2; echo $$n)
SET    ?=
SETS   := $(foreach s,$(SET),--set $(s))
SUDO   := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
STAMP  := $(VENV)/.installed

.PHONY: setup openfoam plugin demo test test-fast compare run bench stability calibrate throughput clean

setup: $(STAMP) openfoam plugin

$(STAMP): pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV) || { $(SUDO) apt-get update && $(SUDO) apt-get install -y python3-venv && $(PYTHON) -m venv $(VENV); }
	$(BIN)/pip install --quiet -r requirements.lock
	$(BIN)/pip install --quiet --no-deps -e .
	touch $@

# Debian's OpenFOAM v1912 (binaries in /usr/bin); xcheck sets its environment itself.
openfoam:
	@command -v pimpleFoam >/dev/null 2>&1 || { \
	  echo "installing Debian's openfoam (apt)"; \
	  $(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq openfoam; }

# xcheck's own LAMMPS styles (sph_case/plugins/*.cpp) into $(VENV)/lib/xcheck/: compiled against the
# wheel's headers when a source or the wheel's version changed (sph_case/plugin.py), with Debian's g++.
plugin: $(STAMP)
	@command -v g++ >/dev/null 2>&1 || { \
	  echo "installing Debian's g++ (apt)"; \
	  $(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq g++; }
	@$(BIN)/python -m sph_case.plugin build

demo: setup
	$(BIN)/xcheck compare scenes/duct.toml --np $(NP)

test: setup
	$(BIN)/python -m pytest -ra --durations=25

test-fast: $(STAMP) plugin
	$(BIN)/python -m pytest -ra -m "not engine"

compare: setup
	$(BIN)/xcheck compare $(SCENE) $(SETS) --np $(NP)

run: setup
	$(BIN)/xcheck run $(SCENE) --method $(METHOD) $(SETS) --np $(NP)

bench: setup
	$(BIN)/xcheck bench $(SCENE) $(SETS) --np $(NP)

stability: setup
	$(BIN)/xcheck stability $(SCENE) $(SETS) --np $(NP)

calibrate: setup
	$(BIN)/xcheck calibrate-walls --np 1
	$(BIN)/xcheck calibrate-bodies --np $(NP)

throughput: setup
	$(BIN)/xcheck throughput scenes/*.toml --ranks 1 2

clean:
	rm -rf $(VENV) *.egg-info
