# calib — every target sets up what it needs first (scripts/setup.sh is idempotent and fast once done).
VENV := .venv/bin
CALIB := $(VENV)/calib
OUT ?= out

.PHONY: setup engine example test check test-fast test-all bench bench-engine bench-runner bench-start bench-calibrate bench-paper bench-pack bench-run bench-run-tiny bench-run-spin bench-run-beta bench-run-dashpots bench-run-implicit bench-run-candidate bench-run-sweeps bench-run-contacts bench-linearised bench-loop bench-convergence bench-diameter workflow paper-ci paper paper-loop paper-tables section-check quasi-static clean report-check

setup:
	@bash scripts/setup.sh

engine: setup
	$(VENV)/python -m calib.model.engine

## The built-in example: a tiny straw cut end to end (about 5 s after set-up).
example: setup
	$(CALIB) run campaigns/tiny.toml --out $(OUT)/example --vtk

## The tests, in three tiers (markers in pyproject.toml): test-fast = no engine and nothing slow (under 5 min, after
## every change); test = every capability on the real engine once, the loop's lab-like twins included (under 25 min,
## the README's test command and CI's); test-all = test + the long studies (marked long). Each prints its wall time.
PYTEST := $(VENV)/python -m pytest -q
FAST := not engine and not slow
REST := (engine or slow) and not long
timed = s=$$(date +%s); $(2); rc=$$?; echo "wall time of $(1): $$(( $$(date +%s) - s )) s"; exit $$rc

test-fast: setup
	@$(call timed,make test-fast,$(PYTEST) -m "$(FAST)")

test: setup
	@$(call timed,make test,$(PYTEST) -m "not long")

test-all: setup
	@$(call timed,make test-all,$(PYTEST))

## The type check (mypy, settings in pyproject.toml [tool.mypy]), then the tests of `make test` in two runs, the
## test-fast tier first (its wall time printed) and then the rest; CI runs this.
check: setup
	$(VENV)/python -m mypy
	@s=$$(date +%s); $(PYTEST) -m "$(FAST)"; rc=$$?; f=$$(( $$(date +%s) - s )); \
	  echo "wall time of make test-fast: $$f s"; [ $$rc -eq 0 ] || exit $$rc; \
	  $(PYTEST) -m "$(REST)"; rc=$$?; echo "wall time of make test (test-fast + the rest): $$(( $$(date +%s) - s )) s"; \
	  exit $$rc

bench: bench-engine bench-runner bench-calibrate

bench-engine: setup
	$(VENV)/python bench/bench_engine.py --steps 5000
	$(VENV)/python bench/bench_engine.py --steps 5000 --into-mm 3
	$(VENV)/python bench/bench_engine.py --full-stroke

## Packing wall / cut wall for both packing methods, the tiny and the paper-size straw (docs/packing.md; ~30 min).
bench-pack: setup
	$(VENV)/python bench/bench_pack.py --spec campaigns/tiny_explicit.toml --seeds 10 --cut-seeds 10 \
		--spec campaigns/bench_paper.toml --seeds 2 --cut-seeds 1 --out $(OUT)/bench-pack

## The paper-size cut at its calibrated strengths, today's settings vs cheaper ones (NEW=...), same packings,
## quasi-static check at 13, 15 and 17 mm (docs/quasi-static.md; ~8 core-hours).
NEW ?= --new speed_m_s=0.4 --new facet_shear_damping=0
bench-run: setup
	$(VENV)/python bench/bench_run.py --spec campaigns/bench_paper.toml --set pb_ten=7.1e6 --set pb_coh=1.42e7 \
		--seeds 1,2,3,4,5 $(NEW) --diameters 13,15,17 --out $(OUT)/bench-run

## bench/bench_run.py on packings 1-5: the tiny straw at 5, 6 and 8 mm; the paper loop's model (S = 1) at 13, 15, 17 mm.
RUN_TINY = $(VENV)/python bench/bench_run.py --spec campaigns/tiny_explicit.toml --seeds 1,2,3,4,5 --diameters 5,6,8
RUN_PAPER = $(VENV)/python bench/bench_run.py --spec campaigns/loop_paper.toml --set spin_inertia_mul=1 \
	--seeds 1,2,3,4,5 --diameters 13,15,17

## The tiny straw at 5, 6 and 8 mm, 5 packings: today's dashpots vs exact bond dashpots, without the blade's shear
## dashpot and with lower shear damping, side by side, and both dashpot schemes at half the dt
## (docs/data/bench_run_tiny; about 25 min on 2 cores).
TINY_VARIANTS ?= --variant "exact:pb_dashpot=exact" --variant "exact_f0:pb_dashpot=exact,facet_shear_damping=0" \
	--variant "exact_f0_bs05:pb_dashpot=exact,facet_shear_damping=0,beta_s=0.5" \
	--variant "cheap:pb_dashpot=exact,facet_shear_damping=0,beta_s=0.25"
DT_TINY ?= --variant "dt04:dt_safety=0.4" --variant "exact:pb_dashpot=exact" \
	--variant "exact_dt04:pb_dashpot=exact,dt_safety=0.4"
bench-run-tiny: setup
	$(RUN_TINY) $(TINY_VARIANTS) --out $(OUT)/bench-run-tiny
	$(RUN_TINY) $(DT_TINY) --out $(OUT)/bench-run-tiny/dt

## Spin inertia (S = 3, 10), exact bond dashpots, the contact approach and a shorter clearance against today on the
## same packings 1-5: the paper loop's model at 13, 15 and 17 mm and the tiny straw at 5, 6 and 8 mm
## (docs/data/bench_run_spin; about 1.5 h on 2 cores).
SPIN_PAPER ?= --variant "spin3:spin_inertia_mul=3" --variant "spin3_exact:spin_inertia_mul=3,pb_dashpot=exact" \
	--variant "spin3_exact_c005:spin_inertia_mul=3,pb_dashpot=exact,approach=contact,clearance_mm=0.05"
SPIN_TINY ?= --variant "spin3:spin_inertia_mul=3" --variant "spin10:spin_inertia_mul=10"
SCHEMES_TINY ?= --variant "fsd0:facet_shear_damping=0" \
	--variant "s3xc:spin_inertia_mul=3,pb_dashpot=exact,approach=contact" \
	--variant "cheap3:spin_inertia_mul=3,pb_dashpot=exact,facet_shear_damping=0,approach=contact"
CLEARANCE_TINY ?= --variant "c005:approach=contact,clearance_mm=0.05" \
	--variant "f0c005:facet_shear_damping=0,approach=contact,clearance_mm=0.05" \
	--variant "s3xc005:spin_inertia_mul=3,pb_dashpot=exact,approach=contact,clearance_mm=0.05"
bench-run-spin: setup
	$(RUN_PAPER) $(SPIN_PAPER) --out $(OUT)/bench-run-spin/paper
	$(RUN_TINY) $(SPIN_TINY) --out $(OUT)/bench-run-spin/tiny
	$(RUN_TINY) $(SCHEMES_TINY) --out $(OUT)/bench-run-spin/tiny_schemes
	$(RUN_TINY) $(CLEARANCE_TINY) --out $(OUT)/bench-run-spin/tiny_clearance

## The shear damping ratio beta_s (contacts and bonds; 1 in the paper) at 0.5 and 0.25 with today's explicit dashpots,
## and at 0.5 with S = 3, against today on the paper loop's model at 13, 15 and 17 mm, packings 1-5; on the tiny straw
## at 5, 6 and 8 mm beta_s 0.5 alone, with S = 3, and that at half its dt (docs/data/bench_run_spin/README.md "The
## shear damping ratio"; about 35 min on 2 cores).
BETA_PAPER ?= --variant "bs05:beta_s=0.5" --variant "bs025:beta_s=0.25" \
	--variant "s3bs05:spin_inertia_mul=3,beta_s=0.5"
BETA_TINY ?= --variant "bs05:beta_s=0.5" --variant "s3bs05:spin_inertia_mul=3,beta_s=0.5" \
	--variant "s3bs05_halfdt:spin_inertia_mul=3,beta_s=0.5,dt_safety=0.4"
bench-run-beta: setup
	$(RUN_PAPER) $(BETA_PAPER) --out $(OUT)/bench-run-beta/paper
	$(RUN_TINY) $(BETA_TINY) --out $(OUT)/bench-run-beta/tiny

## Which shear dashpot F_max depends on, and which sets dt: each one halved or removed alone (bond_shear_damping,
## contact_shear_damping, with facet_shear_damping) against today on the tiny straw, packings 1-5 and, without the
## contact and facet shear dashpots, 1-10 (also at half dt and with a 0.05 mm contact approach); the paper loop's
## model without the contact shear dashpot at S = 1 and 2 (docs/data/bench_run_spin/README.md "Which shear
## dashpot"; about 50 min on 2 cores).
DASH_TINY ?= --variant "bond05:bond_shear_damping=0.5" --variant "cont05:contact_shear_damping=0.5" \
	--variant "f0cont0:facet_shear_damping=0,contact_shear_damping=0" \
	--variant "f0bond0:facet_shear_damping=0,bond_shear_damping=0"
DASH_TINY10 ?= --variant "f0cont0:facet_shear_damping=0,contact_shear_damping=0" \
	--variant "f0cont0_dt04:facet_shear_damping=0,contact_shear_damping=0,dt_safety=0.4" \
	--variant "f0cont0c005:facet_shear_damping=0,contact_shear_damping=0,approach=contact,clearance_mm=0.05"
DASH_PAPER ?= --variant "cont0:contact_shear_damping=0" --variant "s2cont0:spin_inertia_mul=2,contact_shear_damping=0"
bench-run-dashpots: setup
	$(RUN_TINY) $(DASH_TINY) --out $(OUT)/bench-run-dashpots/tiny
	$(RUN_TINY) --seeds 1,2,3,4,5,6,7,8,9,10 $(DASH_TINY10) --out $(OUT)/bench-run-dashpots/tiny10
	$(RUN_PAPER) $(DASH_PAPER) --out $(OUT)/bench-run-dashpots/paper

## Implicit bond shear dashpots (pb_dashpot = "implicit": the same physics, no dt limit of their own) against today:
## the tiny straw at 5, 6 and 8 mm, packings 1-10, alone, without the facet's shear dashpot (also at half dt), with
## S = 2 and with the contact approach; the paper loop's model at 13, 15 and 17 mm, packings 1-5, alone, with S = 2 and
## with the contact approach (docs/data/bench_run_spin/README.md "Implicit bond shear dashpots"; about 1.5 h on 2 cores),
## each atom's dashpot matrix formed every step (implicit_every = 1).
IMP_TINY ?= --variant "imp:pb_dashpot=implicit,implicit_every=1" \
	--variant "impf0:pb_dashpot=implicit,implicit_every=1,facet_shear_damping=0" \
	--variant "impf0_dt04:pb_dashpot=implicit,implicit_every=1,facet_shear_damping=0,dt_safety=0.4" \
	--variant "impf0s2:pb_dashpot=implicit,implicit_every=1,facet_shear_damping=0,spin_inertia_mul=2" \
	--variant "impf0s2c005:pb_dashpot=implicit,implicit_every=1,facet_shear_damping=0,spin_inertia_mul=2,approach=contact,clearance_mm=0.05"
IMP_PAPER ?= --variant "imp:pb_dashpot=implicit,implicit_every=1" \
	--variant "imps2:pb_dashpot=implicit,implicit_every=1,spin_inertia_mul=2" \
	--variant "impc005:pb_dashpot=implicit,implicit_every=1,approach=contact,clearance_mm=0.05"
bench-run-implicit: setup
	$(RUN_TINY) --seeds 1,2,3,4,5,6,7,8,9,10 $(IMP_TINY) --out $(OUT)/bench-run-implicit/tiny
	$(RUN_PAPER) $(IMP_PAPER) --out $(OUT)/bench-run-implicit/paper

## The atoms' implicit dashpot matrices formed every 16 steps (implicit_every's default) against every step, and the
## candidate scheme (implicit bond shear dashpots, half the contact shear dashpot, no facet shear dashpot, the contact
## approach) against today: the tiny straw at 5, 6 and 8 mm, packings 1-5 and 1-10; the paper loop's model (S = 1) at
## 13, 15 and 17 mm, packings 1-5 (docs/data/bench_run_spin/README.md "Cheaper implicit steps"; about 1 h on 2 cores).
EVERY_TINY ?= --variant "imp:pb_dashpot=implicit,implicit_every=1" --variant "imp16:pb_dashpot=implicit" \
	--variant "imp64:pb_dashpot=implicit,implicit_every=64"
CAND_TINY ?= --variant "impf0cs05:pb_dashpot=implicit,facet_shear_damping=0,contact_shear_damping=0.5" \
	--variant "impf0cs05c005:pb_dashpot=implicit,facet_shear_damping=0,contact_shear_damping=0.5,approach=contact,clearance_mm=0.05"
CAND_PAPER ?= --variant "impc005:pb_dashpot=implicit,approach=contact,clearance_mm=0.05" \
	--variant "impcs05c005:pb_dashpot=implicit,contact_shear_damping=0.5,approach=contact,clearance_mm=0.05"
bench-run-candidate: setup
	$(RUN_TINY) $(EVERY_TINY) --out $(OUT)/bench-run-candidate/tiny_every
	$(RUN_TINY) --seeds 1,2,3,4,5,6,7,8,9,10 $(CAND_TINY) --out $(OUT)/bench-run-candidate/tiny
	$(RUN_PAPER) $(CAND_PAPER) --out $(OUT)/bench-run-candidate/paper

## Jacobi sweeps over the neighbours' part of the implicit bond shear dashpots (implicit_sweeps = 2: no added inertia
## on smooth motions) against today, alone and in the candidate scheme (half the contact shear dashpot, no facet shear
## dashpot, the contact approach): the tiny straw at 5, 6 and 8 mm, packings 1-10; the paper loop's model (S = 1) at
## 13, 15 and 17 mm, packings 1-5; at 15 mm with 0, 1 and 2 sweeps and at half dt; with the contact approach alone
## (docs/data/bench_run_spin/README.md "Jacobi sweeps"; about 1.5 h on 2 cores).
SWEEP_TINY ?= --variant "impj2:pb_dashpot=implicit,implicit_sweeps=2" \
	--variant "candj2:pb_dashpot=implicit,implicit_sweeps=2,facet_shear_damping=0,contact_shear_damping=0.5,approach=contact,clearance_mm=0.05"
SWEEP_PAPER ?= --variant "impj2:pb_dashpot=implicit,implicit_sweeps=2" \
	--variant "candj2:pb_dashpot=implicit,implicit_sweeps=2,contact_shear_damping=0.5,approach=contact,clearance_mm=0.05"
SWEEPJ_PAPER ?= --diameters 15 --variant "imp:pb_dashpot=implicit" --variant "impj1:pb_dashpot=implicit,implicit_sweeps=1" \
	--variant "impj2:pb_dashpot=implicit,implicit_sweeps=2" \
	--variant "impj2dt04:pb_dashpot=implicit,implicit_sweeps=2,dt_safety=0.4"
SWEEPA_PAPER ?= --variant "impj2:pb_dashpot=implicit,implicit_sweeps=2" \
	--variant "impj2c005:pb_dashpot=implicit,implicit_sweeps=2,approach=contact,clearance_mm=0.05"
bench-run-sweeps: setup
	$(RUN_TINY) --seeds 1,2,3,4,5,6,7,8,9,10 $(SWEEP_TINY) --out $(OUT)/bench-run-sweeps/tiny
	$(RUN_PAPER) $(SWEEP_PAPER) --out $(OUT)/bench-run-sweeps/paper
	$(RUN_PAPER) $(SWEEPJ_PAPER) --out $(OUT)/bench-run-sweeps/paper15
	$(RUN_PAPER) $(SWEEPA_PAPER) --out $(OUT)/bench-run-sweeps/paper_approach

## Implicit contact shear dashpots ([contact].contact_dashpot = "implicit", with 2 sweeps and no facet shear dashpot)
## against today: the tiny straw at 5, 6 and 8 mm, packings 1-10, alone and with the contact approach; today and the
## scheme at half their dt; the facet shear dashpot's removal alone and the scheme at today's dt; the paper loop's
## model (S = 1) at 13, 15 and 17 mm, packings 1-5, alone and with the contact approach, and the scheme on packings
## 1-15 at 15 mm and 1-10 at 13 and 17 mm, and at S = 3 (loop_paper as shipped) on packings 1-5, against S = 3 and
## against S = 1 (explicit, with S = 3 alone beside it; packings 1-5, and 1-10 at 13 and 17 mm, again with S = 1 at
## half its dt, the other runs reused); the scheme at S = 1 on packings 1-10 at 13 and 17 mm, the moved packings again
## at half their scheme's dt, and packings 1-5 at 13, 15 and 17 mm with every run made in that call (--fresh); the
## tiny straw at 5, 6 and 8 mm on packings 1-30, and at 150, 230 and 330 ns on packings 1-10
## (docs/data/bench_run_spin/README.md "Implicit contact shear dashpots"; about 5.5 h on 2 cores).
IC = pb_dashpot=implicit,implicit_sweeps=2,contact_dashpot=implicit
SEEDS30 = 1,2,3,4,5,6,7,8,9,10,11,12,13,14,15,16,17,18,19,20,21,22,23,24,25,26,27,28,29,30
SEEDS25 = 1,2,3,4,5,6,7,8,9,10,11,12,13,14,15,16,17,18,19,20,21,22,23,24,25
CONTACT_TINY ?= --variant "ic:$(IC),facet_shear_damping=0" --variant "ica:$(IC),facet_shear_damping=0,approach=contact"
CONTACT_TINY_DT ?= --variant "half:dt_safety=0.4" --variant "ic:$(IC),facet_shear_damping=0" \
	--variant "ichalf:$(IC),facet_shear_damping=0,dt_safety=0.4"
CONTACT_TINY_PARTS ?= --variant "fsd0:facet_shear_damping=0" \
	--variant "icdt:$(IC),facet_shear_damping=0,dt_s=1.129831e-07"
CONTACT_PAPER ?= --variant "ic:$(IC)" --variant "ica:$(IC),approach=contact,clearance_mm=0.05"
APPROACH = approach=contact,clearance_mm=0.05
SWEEPS_MOVED = --variant "ica:$(IC),$(APPROACH)" \
	--variant "j3:pb_dashpot=implicit,implicit_sweeps=3,contact_dashpot=implicit,$(APPROACH)" \
	--variant "j4:pb_dashpot=implicit,implicit_sweeps=4,contact_dashpot=implicit,$(APPROACH)"
bench-run-contacts: setup
	$(RUN_TINY) --seeds 1,2,3,4,5,6,7,8,9,10 $(CONTACT_TINY) --out $(OUT)/bench-run-contacts/tiny
	$(RUN_TINY) --seeds 1,2,3,4,5,6,7,8,9,10 $(CONTACT_TINY_DT) --out $(OUT)/bench-run-contacts/tiny_dt
	$(RUN_TINY) --seeds 1,2,3,4,5,6,7,8,9,10 $(CONTACT_TINY_PARTS) --out $(OUT)/bench-run-contacts/tiny_parts
	$(RUN_PAPER) $(CONTACT_PAPER) --out $(OUT)/bench-run-contacts/paper
	$(RUN_PAPER) --seeds 1,2,3,4,5,6,7,8,9,10,11,12,13,14,15 --diameters 15 --variant "ic:$(IC)" \
		--out $(OUT)/bench-run-contacts/paper15
	$(RUN_PAPER) --seeds 1,2,3,4,5,6,7,8,9,10 --diameters 13,17 --variant "ic:$(IC)" --out $(OUT)/bench-run-contacts/paper1317
	$(RUN_PAPER) --seeds $(SEEDS25) --diameters 13 --variant "ic:$(IC)" --out $(OUT)/bench-run-contacts/paper13
	$(VENV)/python bench/bench_run.py --spec campaigns/loop_paper.toml --seeds 1,2,3,4,5 --diameters 13,15,17 \
		--variant "ic3:$(IC)" --out $(OUT)/bench-run-contacts/paper_s3
	$(RUN_PAPER) --variant "s3:spin_inertia_mul=3" --variant "s3ic:spin_inertia_mul=3,$(IC)" \
		--out $(OUT)/bench-run-contacts/paper_s1base
	$(RUN_PAPER) --seeds 1,2,3,4,5,6,7,8,9,10 --diameters 13,17 --variant "s3:spin_inertia_mul=3" \
		--variant "s3ic:spin_inertia_mul=3,$(IC)" --out $(OUT)/bench-run-contacts/paper_s1base1317
	$(RUN_PAPER) --seeds 1,2,3,4,5,6,7,8,9,10 --diameters 13,17 --variant "half:dt_safety=0.4" \
		--variant "s3:spin_inertia_mul=3" --variant "s3ic:spin_inertia_mul=3,$(IC)" \
		--out $(OUT)/bench-run-contacts/paper_half1317
	$(RUN_PAPER) --seeds 1,2,3,4,5,6,7,8,9,10 --diameters 13,17 $(CONTACT_PAPER) --out $(OUT)/bench-run-contacts/paper_s1ic1317
	$(VENV)/python bench/bench_run.py --spec campaigns/loop_paper.toml --seeds 6,10 --diameters 13 \
		--variant "half:dt_safety=0.4" --variant "s1:spin_inertia_mul=1" --out $(OUT)/bench-run-contacts/paper_s3half13
	$(VENV)/python bench/bench_run.py --spec campaigns/loop_paper.toml --seeds 3,8 --diameters 17 --variant "ic:$(IC)" \
		--variant "ichalf:$(IC),dt_safety=0.4" --variant "s1:spin_inertia_mul=1" --out $(OUT)/bench-run-contacts/paper_s3ichalf17
	$(RUN_PAPER) $(CONTACT_PAPER) --fresh --out $(OUT)/bench-run-contacts/paper_fresh
	$(RUN_PAPER) --seeds 6 --diameters 13 --variant "ic:$(IC)" --variant "ichalf:$(IC),dt_safety=0.4" \
		--variant "icdt:$(IC),dt_s=1.45839e-07" --out $(OUT)/bench-run-contacts/paper_s1icdt13
	$(RUN_PAPER) --seeds 8,9 --diameters 17 --variant "ic:$(IC)" --variant "ichalf:$(IC),dt_safety=0.4" \
		--variant "icdt:$(IC),dt_s=1.45839e-07" --out $(OUT)/bench-run-contacts/paper_s1icdt17
	$(RUN_PAPER) --seeds 6 --diameters 13 $(SWEEPS_MOVED) --out $(OUT)/bench-run-contacts/paper_sweeps_moved/d13
	$(RUN_PAPER) --seeds 4 --diameters 15 $(SWEEPS_MOVED) --out $(OUT)/bench-run-contacts/paper_sweeps_moved/d15
	$(RUN_PAPER) --seeds 8,9 --diameters 17 $(SWEEPS_MOVED) --out $(OUT)/bench-run-contacts/paper_sweeps_moved/d17
	CALIB_STORE=$(OUT)/bench-run-contacts/store30 $(RUN_TINY) --seeds $(SEEDS30) \
		--variant "ic:$(IC),facet_shear_damping=0" --out $(OUT)/bench-run-contacts/tiny30
	$(RUN_TINY) --seeds 1,2,3,4,5,6,7,8,9,10 --diameters 6 --variant "dt150:$(IC),facet_shear_damping=0,dt_s=1.5e-07" \
		--variant "dt230:$(IC),facet_shear_damping=0,dt_s=2.3e-07" \
		--variant "dt330:$(IC),facet_shear_damping=0,dt_s=3.3e-07" --out $(OUT)/bench-run-contacts/tiny_dtscan

## The whole straw's stable dt on 5 snapshots of one cut, linearised, against calib's rule, explicit, implicit bond
## and implicit bond + contact shear dashpots (docs/data/linearised_cut/README.md; about 8 min).
LIN = $(VENV)/python bench/linearised_cut.py --snapshots 5
bench-linearised: setup
	$(LIN) --spec campaigns/tiny_explicit.toml --out $(OUT)/bench-linearised/tiny_explicit
	$(LIN) --spec campaigns/tiny_explicit.toml --set pb_dashpot=implicit --out $(OUT)/bench-linearised/tiny_implicit
	$(LIN) --spec campaigns/tiny_explicit.toml --set pb_dashpot=implicit --set facet_shear_damping=0 \
		--set contact_shear_damping=0.5 --out $(OUT)/bench-linearised/tiny_implicit_cheap
	$(LIN) --spec campaigns/loop_paper.toml --set spin_inertia_mul=1 --out $(OUT)/bench-linearised/loop_paper_s1
	$(LIN) --spec campaigns/tiny_explicit.toml --set pb_dashpot=implicit --set implicit_sweeps=2 --set contact_dashpot=implicit \
		--set facet_shear_damping=0 --out $(OUT)/bench-linearised/tiny_contacts
	$(LIN) --spec campaigns/loop_paper.toml --set spin_inertia_mul=1 --set pb_dashpot=implicit --set implicit_sweeps=2 \
		--set contact_dashpot=implicit --out $(OUT)/bench-linearised/loop_paper_s1_contacts

## The loop's cost: calib loop on a lab-like tiny data set it makes (4 moisture levels x 8 specimens, a planted
## moisture effect), today's scheme (campaigns/loop_tiny.toml with the explicit dashpots, EXPLICIT) against
## LOOP_VARIANTS, each from an empty run store (docs/data/bench_loop; about 17 min). The last variant is the
## implicit-contact scheme of bench-run-contacts, loop_tiny's own.
LOOP_VARIANTS ?= --variant "s3xc005:spin_inertia_mul=3,pb_dashpot=exact,approach=contact,clearance_mm=0.05" \
	--variant "ic:$(IC),facet_shear_damping=0"
EXPLICIT = --set pb_dashpot=explicit --set implicit_sweeps=0 --set contact_dashpot=explicit --set facet_shear_damping=1
bench-loop: setup
	$(VENV)/python bench/bench_loop.py $(EXPLICIT) $(LOOP_VARIANTS) --out $(OUT)/bench-loop

## F_max against particle size at fixed moduli, 5 packings each (docs/physics.md "Convergence"; ~15 min).
bench-convergence: setup
	$(VENV)/python bench/convergence.py --spec campaigns/tiny_explicit.toml --dp 1.0,0.75,0.6 --seeds 5 \
		--out $(OUT)/bench-convergence

## F_max ~ d^b, brittle vs ductile bonds, on the paper-size straw at 13 and 17 mm (docs/physics.md; ~1.5 h).
bench-diameter: setup
	$(VENV)/python bench/diameter_scaling.py --spec campaigns/bench_paper.toml --diameters 13,17 --seeds 1,2,3 \
		--variant "brittle:pb_ten=7.1e6,pb_coh=1.42e7" --variant "ductile:pb_duct=3,pb_ten=3.2e6,pb_coh=6.4e6" \
		--out $(OUT)/bench-diameter

bench-runner: setup
	$(VENV)/python bench/bench_runner.py --jobs 2 --n 8 --factory bench.runner_jobs:tiny

## An engine's start-up, Open MPI's default singleton against calib's isolated one, on a one-line deck and a whole
## tiny cut at 5 mm, today's scheme and the implicit one (docs/data/bench_start/README.md; about 3 min).
bench-start: setup
	$(VENV)/python bench/bench_start.py --spec campaigns/tiny_explicit.toml --out $(OUT)/bench-start/today
	$(VENV)/python bench/bench_start.py --spec campaigns/tiny_explicit.toml --set diameter_mm=5 --set pb_dashpot=implicit --set implicit_sweeps=2 \
		--set contact_dashpot=implicit --set facet_shear_damping=0 --out $(OUT)/bench-start/ic

quasi-static: setup
	$(VENV)/python bench/quasi_static.py --spec campaigns/zheng2021.toml

## Whole straw vs a 60 and a 40 mm centred section on the same packings (docs/calibrate.md; about 40 min).
section-check: setup
	$(VENV)/python bench/section_check.py --sections 60,40 --seeds 1,2,3 --set pb_kn=2e10 --set pb_ks=2e10 \
		--set pb_ten=8e6 --set pb_coh=1.6e7 --set ball_facet_kn=2e5 --set ball_facet_ks=6e5 --set speed_m_s=0.1

bench-calibrate: setup
	$(VENV)/pip install -q --no-deps grainlearning==2.0.5
	$(VENV)/python bench/bench_calibrate.py --jobs 2

## The same three methods on the paper-size straw (campaigns/bench_paper.toml, docs/calibrate.md; about 1.5 h).
bench-paper: setup
	$(VENV)/pip install -q --no-deps grainlearning==2.0.5
	$(VENV)/python bench/bench_calibrate.py --spec campaigns/bench_paper.toml --one-packing --jobs 2 \
		--out $(OUT)/bench-paper

## The paper's workflow, end to end. paper-ci: the tiny campaign (minutes); paper: the paper's resolution (hours).
CAMPAIGN ?= campaigns/tiny_campaign.toml
WF := $(OUT)/workflow
workflow: setup
	$(CALIB) single-factor $(CAMPAIGN) --out $(WF) --quiet
	$(CALIB) steepest $(CAMPAIGN) --out $(WF) --quiet
	$(CALIB) ccd $(CAMPAIGN) --optimize --out $(WF) --quiet
	$(CALIB) verify $(CAMPAIGN) --out $(WF) --quiet
	$(CALIB) report $(WF)

paper-ci:
	$(MAKE) workflow CAMPAIGN=campaigns/tiny_campaign.toml WF=$(OUT)/paper-ci

paper:
	$(MAKE) workflow CAMPAIGN=campaigns/zheng2021_campaign.toml WF=$(OUT)/paper

## The loop on the paper's Table 8 (docs/loop.md section 6): the model calibrated at 15 mm on carved packings, 8 packings
## per diameter, attribution, the chosen effect re-calibrated (81 runs, about 2.5 h on 2 cores).
paper-loop: setup
	$(CALIB) loop campaigns/loop_paper.toml --out $(OUT)/paper-loop --quiet

paper-tables: setup
	$(CALIB) steepest --results calib/data/paper/table3_steepest.csv --target 199 --out $(OUT)/paper-tables
	$(CALIB) ccd --results calib/data/paper/table5_ccd.csv --optimize --target 199 --out $(OUT)/paper-tables
	$(CALIB) report $(OUT)/paper-tables

clean:
	rm -rf $(OUT) engine/build .pytest_cache

## The report on the paper's tables, rendered in headless Chromium (apt chromium); screenshot OUT/report-check/report.png.
RC := $(OUT)/report-check
REPORT_HEIGHT ?= 5000
report-check: setup
	rm -rf $(RC)
	$(CALIB) steepest --results "$$($(VENV)/python -m calib.data table3_steepest.csv)" --target 199 --out $(RC)
	$(CALIB) ccd --results "$$($(VENV)/python -m calib.data table5_ccd.csv)" --optimize --target 199 --out $(RC)
	$(CALIB) report $(RC)
	command -v chromium >/dev/null || (apt-get update -qq && apt-get install -y -qq chromium)
	chromium --headless --no-sandbox --disable-gpu --hide-scrollbars --window-size=1200,$(REPORT_HEIGHT) \
		--screenshot="$(abspath $(RC))/report.png" "file://$(abspath $(RC))/report.html" 2>/dev/null
	@test -s $(RC)/report.png && echo "screenshot: $(RC)/report.png"
