# artiaug: every target sets up .venv on first use and reuses it after.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
CATEGORY ?= Scissors
SHARED ?= ../shared/partnet_mobility/dataset
DATA ?=
OUT ?= out/$(CATEGORY)

.PHONY: venv test test-all lint bench bench-genesis augment demo pretrain clean

$(BIN)/artiaug: pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e ".[dev]"
	touch $@

venv: $(BIN)/artiaug

test: venv
	$(BIN)/python -m pytest -q

test-all: venv
	$(BIN)/python -m pytest -q -m "slow or not slow"

lint: venv
	$(BIN)/ruff check artiaug tests benchmarks

bench: venv
	$(BIN)/python benchmarks/bench_foundation.py --data $(SHARED) --out benchmarks/results/foundation.json
	$(BIN)/python benchmarks/bench_decompose.py --data $(SHARED) --out benchmarks/results/decompose.json
	$(BIN)/python benchmarks/bench_deform.py --data $(SHARED) --out benchmarks/results/deform.json
	$(BIN)/python benchmarks/bench_deform.py --data $(SHARED) --seed 1 --out benchmarks/results/deform-seed1.json
	$(BIN)/python benchmarks/bench_augment.py --data $(SHARED) --format urdf,mjcf --out benchmarks/results/augment.json
	$(BIN)/python benchmarks/bench_mjcf.py --data $(SHARED) --out benchmarks/results/mjcf.json
	$(BIN)/python benchmarks/bench_originals.py --data $(SHARED) --out benchmarks/results/originals.json
	$(BIN)/python benchmarks/bench_load.py --out benchmarks/results/load.json
	$(BIN)/python benchmarks/bench_correct.py --data $(SHARED) --seed 1 --out benchmarks/results/correct.json
	# the seat check, off: what each method delivers when a part may lift off what it rests on
	$(BIN)/python benchmarks/bench_correct.py --data $(SHARED) --seed 1 --set validate.seat=false --work work/bench-seat \
	  --out benchmarks/results/seat-0.json
	$(BIN)/python benchmarks/figure_seat.py work/bench-seat/Bucket/work/references/100431 \
	  work/bench-seat/Bucket/scaling/100431-scal-000 work/bench-seat/Bucket/ours/100431-000 \
	  --azimuth 135 --elevation 20 --size 300 --out docs/images/seat-bucket.png
	# the form check, on (it is off by default)
	$(BIN)/python benchmarks/bench_correct.py --data $(SHARED) --seed 1 --categories Scissors,Laptop,Bucket --demo "" \
	  --set form=true --work work/bench-form --out benchmarks/results/form-1.json
	$(BIN)/python benchmarks/figure_form.py work/bench-form/Bucket/ours --references work/bench-form/Bucket/work/references \
	  --size 260 --out docs/images/form-bucket.png
	$(BIN)/python benchmarks/figure_form.py work/bench-form/Laptop/ours --references work/bench-form/Laptop/work/references \
	  --size 200 --out docs/images/form-laptop.png
	# the choices, made at seed 0: the hinge radius and the aim (before the probe and the axis), the probe, the axis,
	# turning children back to their rest angle, pulling the correction towards the draw
	for h in 0 0.02 0.05; do \
	  $(BIN)/python benchmarks/bench_correct.py --data $(SHARED) --categories Scissors,Laptop,Bucket --demo "" \
	    --methods ours --seed 0 --set hinge=$$h --set correct.probe=0 --set axis_span=0 --set unturn=false \
	    --set correct.anchor=false --set correct.damping=0.001 --work work/bench-hinge \
	    --out benchmarks/results/hinge-$$h.json; \
	done
	$(BIN)/python benchmarks/bench_correct.py --data $(SHARED) --categories Scissors,Laptop,Bucket --demo "" \
	  --methods ours --seed 0 --set correct.aim=1.0 --set correct.probe=0 --set axis_span=0 --set unturn=false \
	  --set correct.anchor=false --set correct.damping=0.001 --work work/bench-hinge \
	  --out benchmarks/results/aim-1.0.json
	$(BIN)/python benchmarks/bench_correct.py --data $(SHARED) --methods ours --seed 0 --set correct.probe=0 \
	  --set axis_span=0 --set unturn=false --set correct.anchor=false --set correct.damping=0.001 --work work/bench-hinge \
	  --out benchmarks/results/probe-0.json
	$(BIN)/python benchmarks/bench_correct.py --data $(SHARED) --methods ours --seed 0 --set axis_span=0 \
	  --set unturn=false --set correct.anchor=false --set correct.damping=0.001 --work work/bench-hinge \
	  --out benchmarks/results/axis-0.json
	$(BIN)/python benchmarks/bench_correct.py --data $(SHARED) --methods ours --seed 0 --set unturn=false \
	  --set correct.anchor=false --set correct.damping=0.001 --work work/bench-hinge --out benchmarks/results/unturn-0.json
	$(BIN)/python benchmarks/bench_correct.py --data $(SHARED) --categories Scissors,Laptop,Bucket --demo "" \
	  --methods ours --seed 0 --set correct.anchor=false --set correct.damping=0.001 --work work/bench-hinge \
	  --out benchmarks/results/anchor-0.json
	$(BIN)/python benchmarks/bench_correct.py --data $(SHARED) --categories Scissors,Laptop,Bucket --demo "" \
	  --methods ours --seed 0 --set correct.margin=0.25 --set correct.anchor=false --set correct.damping=0.001 \
	  --work work/bench-hinge \
	  --out benchmarks/results/margin-0.25.json
	$(BIN)/python benchmarks/bench_correct.py --data $(SHARED) --methods ours --seed 0 --work work/bench-hinge \
	  --out benchmarks/results/correct-seed0.json
	# trims where contact reaches the tolerance instead of the correction's margin, at seed 0
	$(BIN)/python benchmarks/bench_correct.py --data $(SHARED) --methods ours --seed 0 --set trim_margin=false \
	  --work work/bench-hinge --out benchmarks/results/trim-margin-0.json
	# the physics term in fine-tuning (L_phy), at seed 0 with the paper's weight and ten times it: kept off
	for w in 1 10; do \
	  $(BIN)/python benchmarks/bench_correct.py --data $(SHARED) --categories Scissors,Laptop,Bucket --demo "" \
	    --methods ours --seed 0 --set train.physics=$$w --work work/bench-physics \
	    --out benchmarks/results/physics-$$w.json; \
	done
	$(BIN)/python benchmarks/bench_appearance.py --data $(SHARED) --out benchmarks/results/appearance.json
	$(BIN)/python benchmarks/bench_categories.py --data $(SHARED) --out benchmarks/results/categories.json
	cp work/bench-categories/Bucket/out/contact_sheets/100431.png docs/images/bucket-100431.png
	cp work/bench-categories/Laptop/out/contact_sheets/10239.png docs/images/laptop-10239.png
	cp "work/bench-categories/StorageFurniture-(demo)/out/contact_sheets/storagefurniture_001.png" \
	  docs/images/storagefurniture-demo-001.png
	# wire handles, on the Bucket work folder bench_categories.py leaves
	$(BIN)/python benchmarks/bench_wire.py --data $(SHARED) --out benchmarks/results/wire.json \
	  --figure docs/images/wire-bucket.png
	$(BIN)/python benchmarks/bench_dataset.py --data $(SHARED) --out benchmarks/results/dataset.json
	$(BIN)/python benchmarks/correction_history.py --work work/bench-categories/Microwave/work \
	  --object $(SHARED)/7304 --settings work/bench-categories/Microwave/defaults.toml --draws 12 \
	  --out benchmarks/results/correction-history-7304.json
	$(BIN)/python benchmarks/bench_sample_appearance.py --out benchmarks/results/sample-appearance.json \
	  work/bench-categories/Bucket/out work/bench-categories/Laptop/out work/bench-categories/Faucet/out \
	  work/bench-categories/Microwave/out work/bench-categories/Refrigerator/out work/bench-categories/Scissors/out
	$(BIN)/python benchmarks/bench_gradients.py --data $(SHARED) --work work/bench-hinge \
	  --out benchmarks/results/gradients.json
	$(BIN)/python benchmarks/bench_augment.py --data $(SHARED) --category Bucket --out benchmarks/results/augment-Bucket.json
	$(BIN)/python benchmarks/bench_augment.py --data $(SHARED) --category Laptop --out benchmarks/results/augment-Laptop.json \
	  --sheets work/bench-sheets
	cp work/bench-sheets/laptop-10125.png docs/images/laptop-10125-sheet.png
	# settings chosen without the test objects: leave-one-shot-out among the shots (pipelines/Laptop.toml)
	$(BIN)/artiaug tune $(SHARED) --category Laptop --grid sync.spread=1,3,5 --grid sync.fit_ridge=1e-3,1e-5 \
	  --grid sync.fit_rounds=6,30 --draws 20 --out work/tune/Laptop --work work/tune/work-Laptop
	cp work/tune/Laptop/tune.json benchmarks/results/tune-Laptop.json
	$(BIN)/artiaug tune $(SHARED) --category Bucket --grid sync.spread=1,3,5 --draws 20 --out work/tune/Bucket \
	  --work work/tune/work-Bucket
	cp work/tune/Bucket/tune.json benchmarks/results/tune-Bucket.json
	for c in Laptop Bucket; do \
	  $(BIN)/artiaug evaluate $(SHARED) --category $$c --per-shape 40 --methods shots,scaling,uncorrected,ours \
	    --out work/evaluate/$$c --work work/evaluate/work-$$c && \
	  cp work/evaluate/$$c/evaluation.json benchmarks/results/evaluate-$$c.json && \
	  cp work/evaluate/$$c/$$c.md benchmarks/results/evaluate-$$c.md && \
	  $(BIN)/python benchmarks/bench_nearest.py --data $(SHARED) work/evaluate/$$c --out benchmarks/results/nearest-$$c.json; \
	done

# Genesis is an optional extra of about 4 GB: its benchmark runs in a venv of its own
GENESIS := .venv-genesis/bin
bench-genesis:
	test -x $(GENESIS)/python || $(PYTHON) -m venv .venv-genesis
	$(GENESIS)/pip install --quiet torch==2.13.0
	$(GENESIS)/pip install --quiet -e ".[genesis]"
	$(GENESIS)/artiaug augment $(SHARED) --category Scissors --per-shape 10 --format urdf,mjcf \
	  --out work/bench-genesis/Scissors --work work/bench-genesis/work
	$(GENESIS)/python benchmarks/bench_genesis.py --data $(SHARED) --samples work/bench-genesis/Scissors \
	  --out benchmarks/results/genesis.json

augment: venv
	$(BIN)/artiaug augment $(DATA) --category $(CATEGORY) --out $(OUT)

demo: venv
	$(BIN)/artiaug demo-data work/demo/$(CATEGORY) --category $(CATEGORY) --force
	$(BIN)/artiaug validate work/demo/$(CATEGORY)/* --report work/demo/$(CATEGORY)-validate.json

pretrain: venv
	$(BIN)/artiaug pretrain --out artiaug/deform/weights/pretrained.pt --data $(SHARED) --pairs 300 --per-category 60 --epochs 12 --seed 0

clean:
	rm -rf work out .pytest_cache
