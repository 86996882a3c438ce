# GrOMP gym — one command each for the tests and the demo, on a fresh machine.
# The virtual environment is created and filled on first use.
#
# TORCH_SPEC picks the PyTorch build installed before everything else. The default is the
# CPU build (torch==2.13.0); for a CUDA machine use e.g.
#   make test TORCH_SPEC="torch" TORCH_INDEX="--index-url https://download.pytorch.org/whl/cu124"
# EXTRAS picks what is installed next to the package (default: everything but LeRobot).
# LOCK pins every other package to the versions the committed tables were measured with
# (constraints.txt); `make install LOCK=` installs the newest versions setup.cfg allows instead.
PYTHON ?= python3
VENV ?= .venv
TORCH_SPEC ?= torch==2.13.0
TORCH_INDEX ?=
EXTRAS ?= all,test
LOCK ?= constraints.txt
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

# `make test-min`: the lowest versions setup.cfg declares for the core dependencies.
MIN_VENV ?= .venv-min
MIN_SPEC ?= mujoco==3.16.0 gymnasium==1.0.0 numpy==2.0.0
MIN_PY := $(MIN_VENV)/bin/python
MIN_STAMP := $(MIN_VENV)/.installed

# `make test-lerobot`: LeRobot in an environment of its own (about 6 GB). lerobot 0.4.4, the
# newest for Python 3.11, pins torch<2.11 / torchvision<0.26; it is installed without its pins
# next to torch 2.14.1 + torchvision 0.29.1 (a torchvision that imports beside its torch),
# with its light dependencies listed here.
LEROBOT_VENV ?= .venv-lerobot
LEROBOT_TORCH ?= torch==2.14.1 torchvision==0.29.1
LEROBOT_SPEC ?= lerobot==0.4.4
LEROBOT_DEPS ?= "datasets>=4,<5" "huggingface-hub>=0.34.2,<0.36" draccus==0.10.0 \
	"einops>=0.8,<0.9" jsonlines "deepdiff>=7,<9" termcolor "packaging>=24.2,<26" \
	"diffusers>=0.27.2,<0.36" "opencv-python-headless>=4.8,<4.13" "imageio[ffmpeg]" \
	"av>=15,<16" "accelerate>=1.10,<2" "setuptools<81" pyserial
LEROBOT_PY := $(LEROBOT_VENV)/bin/python
LEROBOT_STAMP := $(LEROBOT_VENV)/.installed

# Rendering picks egl, then osmesa, by itself when MUJOCO_GL is unset; the tests use egl.
export MUJOCO_GL ?= egl

.PHONY: install lock test test-slow check-docs docs test-min test-lerobot lint demo wheel wheel-check clean

$(STAMP): setup.cfg pyproject.toml $(LOCK)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet "$(TORCH_SPEC)" $(TORCH_INDEX)
	$(PY) -m pip install --quiet -e ".[$(EXTRAS)]" $(if $(LOCK),-c $(LOCK))
	touch $(STAMP)

install: $(STAMP)

# constraints.txt from the installed .venv (after a deliberate upgrade; then re-measure the tables)
lock: $(STAMP)
	{ sed -n '1,2p' constraints.txt; $(PY) -m pip freeze --exclude-editable | grep -v -E '^(torch==|#)'; } > constraints.txt.tmp
	mv constraints.txt.tmp constraints.txt

test: $(STAMP)
	$(PY) -m pytest

test-slow: $(STAMP)
	$(PY) -m pytest -m slow

# The tables the READMEs quote against the committed per-trial files they are generated from
# (also part of `make test`).
check-docs: $(STAMP)
	$(PY) -m pytest -m docs

# Rewrite the generated blocks of README.md and benchmarks/README.md that no longer match their
# committed results (after a re-run; the prose around them stays the author's).
docs: $(STAMP)
	$(PY) -m benchmarks.doc_blocks --write

# The whole default suite against mujoco, gymnasium and numpy at their lowest declared versions
# (the other packages resolve to versions that work with those).
$(MIN_STAMP): setup.cfg pyproject.toml
	test -x $(MIN_PY) || $(PYTHON) -m venv $(MIN_VENV)
	$(MIN_PY) -m pip install --quiet --upgrade pip
	$(MIN_PY) -m pip install --quiet "$(TORCH_SPEC)" $(TORCH_INDEX)
	$(MIN_PY) -m pip install --quiet -e ".[$(EXTRAS)]" $(MIN_SPEC)
	touch $(MIN_STAMP)

test-min: $(MIN_STAMP)
	$(MIN_PY) -m pip list 2>/dev/null | grep -i -E "^(mujoco|gymnasium|numpy) "
	$(MIN_PY) -m pytest

# The LeRobot integration for real: dataset export, LeRobotDataset loading, a LeRobot policy
# built from its config (no download) driving the envs, with and without GrOMPWrapper.
$(LEROBOT_STAMP): setup.cfg pyproject.toml
	test -x $(LEROBOT_PY) || $(PYTHON) -m venv $(LEROBOT_VENV)
	$(LEROBOT_PY) -m pip install --quiet --upgrade pip
	$(LEROBOT_PY) -m pip install --quiet $(LEROBOT_TORCH)
	$(LEROBOT_PY) -m pip install --quiet --no-deps "$(LEROBOT_SPEC)"
	$(LEROBOT_PY) -m pip install --quiet $(LEROBOT_DEPS)
	$(LEROBOT_PY) -m pip install --quiet -e ".[test]"
	touch $(LEROBOT_STAMP)

test-lerobot: $(LEROBOT_STAMP)
	$(LEROBOT_PY) -m pytest tests/test_lerobot.py tests/test_readme.py tests/test_doctests.py \
		-k lerobot

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

demo: $(STAMP)
	$(PY) -m benchmarks.demo

# A wheel in dist/ (what `pip install gromp-gym` installs).
wheel: $(STAMP)
	$(PY) -m pip wheel --no-deps --no-build-isolation -w dist .

# Build the wheel and check it installed in fresh venvs outside the repo (core, then [all]).
wheel-check:
	PYTHON=$(PYTHON) TORCH_SPEC="$(TORCH_SPEC)" .ci/wheel-check

clean:
	rm -rf $(VENV) $(MIN_VENV) $(LEROBOT_VENV) outputs dist build .pytest_cache .ruff_cache
