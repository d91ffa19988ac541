# Two commands work on a fresh machine with Python 3.11+ and make: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo demo-ardupilot test test-peers lint bench crosscheck tune tune-rates tune-torque clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)


$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/sitl demo

# the same flights on the SITL's ArduPilot personality (ArduCopter in GUIDED_NOGPS, issue #13)
demo-ardupilot: $(STAMP)
	$(BIN)/sitl demo --autopilot ardupilot

test: $(STAMP) lint
	$(BIN)/python -m pytest -q -m "not slow and not peer"

# real third-party peers (MAVProxy) against `sitl run`; not part of the default run
test-peers: $(STAMP)
	$(BIN)/python -m pip install --quiet mavproxy
	$(BIN)/python -m pytest -q -m peer

lint: $(STAMP)
	$(BIN)/ruff check companion sitl tests
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/sitl bench

crosscheck: $(STAMP)
	$(BIN)/sitl crosscheck

# issue #10 item 3: the same search for the FTC and its baselines on each path (16 grid points,
# the no-fault campaign's first TUNE_RUNS runs, seed 3); results in out/tune/*/tune.json, best.toml.
# Torque path: two searches in turn for every controller, the attitude stage, then the position
# stage from the first search's best (the campaigns fly the PX4-order allocation, px4mix vehicle).
TUNE_RUNS ?= 60
TUNE := $(BIN)/sitl campaign tune firmware_params/campaigns/nofault.toml --runs $(TUNE_RUNS) --quiet
C := firmware_params/controllers
T := out/tune
NTSM_ATT := --grid attitude.b1=100,150,220,300 --grid attitude.gamma=8,12,18,25
NTSM_POS := --grid position.b1=4,8,15,30 --grid position.b2=1,2,4,8
# every torque-path candidate keeps its own command inside the rotors' limits (roll/pitch as one vector,
# then the yaw clipped to what is left: PX4's mixYaw would cut the collective for it)
TSET := --set limits.output_saturation=roll_pitch_first_yaw_last
# the FTC's position stage softened while the arm takes the roll/pitch authority (its attitude ESO's
# estimate, which the PID and NTSM lack): exponent 2 of the three flown on vehicles (README). On the
# rates path the FTC and the PID ship the schedule on top of their searches' winners: the FTC's search
# with it set picks c1_fraction 0.4, b1 20, which loses rotor_faults (0.987) and vehicles (0.935)
FTC_SCHED := --set position.authority_schedule.exponent=2 --set position.authority_schedule.envelope_time_s=1 \
  --set position.authority_schedule.min_scale=0.2
# the torque default ftc_rotor_tuned: ftc_rotor_jc's searches with the thrust-axis position ESO (CONTROL_SPEC 2.6.1)
FTC_TA := --set position.eso.form=thrust_axis
# Rates path, a second search for both controllers: the heading gain rates.c1_yaw [1/s] from the
# first search's best, with the schedule and the measured-yaw extraction set, on the vehicles
# campaign at a seed the shipped figures do not use (41, 200 runs): the yaw demand takes collective
# in PX4's yaw desaturation (up to 15 % of the range), which only the heavy-arm, low-T/W corner shows.
# The grid stops at 0.5 1/s (a 2 s heading time constant): an arm needs its heading, and survival
# alone would push the gain to zero (README).
# Both rates files also carry rates.yaw_yield_from = 0.9 (the yaw rate setpoint yields to the measured
# one near the collective's top, so PX4's mixYaw does not cut the lift; chosen on vehicles seed 100, README)
YAW_TUNE := $(BIN)/sitl campaign tune firmware_params/campaigns/vehicles.toml --seed 41 --runs 200 --quiet \
  --path rates $(FTC_SCHED) --set limits.extraction_yaw=measured --set rates.yaw_yield_from=0.9 \
  --grid rates.c1_yaw=0.5,0.7,1,1.4,2,2.8
TYAW_TUNE := $(BIN)/sitl campaign tune firmware_params/campaigns/vehicles.toml --seed 41 --runs 200 --quiet \
  --path torque $(TSET)
# the shipping rule of a yaw search's winner (sitl/campaign/gate.py): paired against the point it was
# searched from (the search's incumbent.toml, the same settings set), 2,000 runs each of rotor_faults
# and nofault at seed 41, the 95 % interval of the survival difference above -0.005; DIR/ship.toml
# is the file that ships
GATE := $(BIN)/sitl campaign gate firmware_params/campaigns/rotor_faults.toml firmware_params/campaigns/nofault.toml \
  --seed 41 --runs 2000 --quiet
TGATE := $(GATE) --path torque
RGATE := $(GATE) --path rates
tune: tune-rates tune-torque
tune-rates: $(STAMP)
	$(TUNE) --path rates --gains $(C)/pid_c8.toml --out $(T)/pid_c8 \
	  --grid rates.c1_fraction=0.2,0.28,0.34,0.4 --grid position.omega_n_rad_s=5,6.3245553,8,10
	$(YAW_TUNE) --gains $(T)/pid_c8/best.toml --out $(T)/pid_c8_yaw
	$(RGATE) --candidate $(T)/pid_c8_yaw/best.toml --incumbent $(T)/pid_c8_yaw/incumbent.toml --out $(T)/pid_c8_gate
	$(TUNE) --path rates --gains $(C)/ftc_rates_ta.toml --out $(T)/ftc_rates_ta \
	  --grid rates.c1_fraction=0.2,0.28,0.34,0.4 --grid position.b1=10,20,30,45
	$(YAW_TUNE) --gains $(T)/ftc_rates_ta/best.toml --out $(T)/ftc_rates_ta_yaw
	$(RGATE) --candidate $(T)/ftc_rates_ta_yaw/best.toml --incumbent $(T)/ftc_rates_ta_yaw/incumbent.toml \
	  --out $(T)/ftc_rates_ta_gate
tune-torque: $(STAMP)
	$(TUNE) --path torque $(TSET) --gains $(C)/pid_rotor.toml --out $(T)/pid_rotor \
	  --grid "attitude.omega_n_rad_s=[9;9;11],[13.1186542;13.1186542;15.8113883],[18;18;22],[24;24;29]" \
	  --grid "attitude.zeta=[1.5;1.5;2],[2.5;2.5;3.3],[3.5778148;3.5778148;4.7082801],[5;5;6.6]"
	$(TUNE) --path torque $(TSET) --gains $(T)/pid_rotor/best.toml --out $(T)/pid_rotor_pos \
	  --grid position.omega_n_rad_s=2.3,3.2,4.5,6.3245553 --grid position.zeta=0.7,1.0277402,1.5,2.2
	$(TUNE) --path torque $(TSET) --gains $(C)/ftc_rotor.toml --out $(T)/ftc_rotor $(NTSM_ATT)
	$(TUNE) --path torque $(TSET) --gains $(T)/ftc_rotor/best.toml --out $(T)/ftc_rotor_pos $(NTSM_POS)
	# ftc_rotor_jc.toml ships the winner: its first search starts from its position stage before tuning
	$(TUNE) --path torque $(TSET) $(FTC_SCHED) --gains $(C)/ftc_rotor_jc.toml --out $(T)/ftc_rotor_jc $(NTSM_ATT) \
	  --grid position.b1=30 --grid position.b2=8
	$(TUNE) --path torque $(TSET) $(FTC_SCHED) --gains $(T)/ftc_rotor_jc/best.toml --out $(T)/ftc_rotor_jc_pos \
	  $(NTSM_POS)
	# ftc_rotor_tuned.toml (the torque default) ships the winners of the same three searches, thrust-axis ESO set
	$(TUNE) --path torque $(TSET) $(FTC_SCHED) $(FTC_TA) --gains $(C)/ftc_rotor_jc.toml --out $(T)/ftc_rotor_tuned \
	  $(NTSM_ATT) --grid position.b1=30 --grid position.b2=8
	$(TUNE) --path torque $(TSET) $(FTC_SCHED) $(FTC_TA) --gains $(T)/ftc_rotor_tuned/best.toml \
	  --out $(T)/ftc_rotor_tuned_pos $(NTSM_POS)
	$(TUNE) --path torque $(TSET) --gains $(C)/ntsm.toml --out $(T)/ntsm $(NTSM_ATT)
	$(TUNE) --path torque $(TSET) --gains $(T)/ntsm/best.toml --out $(T)/ntsm_pos $(NTSM_POS)
	# a third search, the yaw axis alone (KEY[2]), 3 x 4 points each, on vehicles at seed 41; a winner
	# ships only if the gate passes it (README): the two FTCs' do, the PID's does not, NTSM's is its own point
	$(TYAW_TUNE) --gains $(T)/pid_rotor_pos/best.toml --out $(T)/pid_rotor_yaw \
	  --grid "attitude.omega_n_rad_s[2]=5,11,22" --grid "attitude.zeta[2]=1.5,2.5,3.3,5"
	$(TGATE) --candidate $(T)/pid_rotor_yaw/best.toml --incumbent $(T)/pid_rotor_yaw/incumbent.toml --out $(T)/pid_rotor_gate
	$(TYAW_TUNE) $(FTC_SCHED) --gains $(T)/ftc_rotor_jc_pos/best.toml --out $(T)/ftc_rotor_jc_yaw \
	  --grid "attitude.b1[2]=30,60,300" --grid "attitude.gamma[2]=1,2,4,8"
	$(TGATE) --candidate $(T)/ftc_rotor_jc_yaw/best.toml --incumbent $(T)/ftc_rotor_jc_yaw/incumbent.toml --out $(T)/ftc_rotor_jc_gate
	$(TYAW_TUNE) $(FTC_SCHED) $(FTC_TA) --gains $(T)/ftc_rotor_tuned_pos/best.toml --out $(T)/ftc_rotor_tuned_yaw \
	  --grid "attitude.b1[2]=30,60,300" --grid "attitude.gamma[2]=1,2,4,8"
	$(TGATE) --candidate $(T)/ftc_rotor_tuned_yaw/best.toml --incumbent $(T)/ftc_rotor_tuned_yaw/incumbent.toml --out $(T)/ftc_rotor_tuned_gate
	$(TYAW_TUNE) --gains $(T)/ntsm_pos/best.toml --out $(T)/ntsm_yaw \
	  --grid "attitude.b1[2]=30,60,100" --grid "attitude.gamma[2]=1,2,4,25"
	$(TGATE) --candidate $(T)/ntsm_yaw/best.toml --incumbent $(T)/ntsm_yaw/incumbent.toml --out $(T)/ntsm_gate

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache *.egg-info
