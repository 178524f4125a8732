# Every target sets itself up: it creates .venv and installs the pinned requirements if needed.
PY := .venv/bin/python
STAMP := .venv/.installed

.PHONY: install test train demo bench clean

$(STAMP): requirements.txt setup.py
	test -x $(PY) || python3 -m venv .venv
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt
	$(PY) -m pip install -q --no-deps -e .
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	MUJOCO_GL=egl $(PY) -m pytest -q tests

# The whole pipeline (flat teacher, PD then on the actuator net → rough teacher → student → ONNX → report → verdict
# against the shipped policies → video)
# into one run folder;
# PRESET=quick runs it at toy scale, FROM=rough_teacher starts from the shipped teacher (see scripts/pipeline.py);
# NPROC=K runs the training stages as K data-parallel torchrun processes (env.num_envs per process).
PRESET ?= default
FROM ?=
NPROC ?= 1
RUN ?= runs/pipeline_$(PRESET)$(if $(FROM),_from_$(FROM))
train: $(STAMP)
	$(PY) scripts/pipeline.py --run-dir $(RUN) --preset $(PRESET) $(if $(FROM),--from $(FROM)) --nproc $(NPROC)

# The shipped student's ONNX export, through the deploy runner, on stairs and hills: runs/demo/student_demo.mp4
demo: $(STAMP)
	MUJOCO_GL=egl $(PY) scripts/demo.py --out runs/demo/student_demo.mp4

bench: $(STAMP)
	$(PY) scripts/benchmark.py sim --num-envs 256

clean:
	rm -rf .venv runs
