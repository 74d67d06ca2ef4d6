# The one entry point. `make run` and `make test` do all the set-up they need.
#
#   make run       default scenario (SPEC 5 Section 4 motion) through the real C
#                  unit over vcan0, summary and Rerun recording under runs/
#   make test      C tests (plain and ASan+UBSan), Python tests and lint,
#                  and the HIL tests on vcan0 (host, or the VM where the kernel has no CAN)
#   make pil       processor in the loop: the default scenario through the Cortex-M3 firmware in QEMU (slcan)
#   make bench     benchmarks (in-process, the sweep on Dask, the update on Cortex-M, the mutation score,
#                  and over vcan0)
#   make campaign  the acceptance campaign in-process: JUnit XML, HTML and evidence in runs/campaign-acceptance
#   make mutation  the share of the unit core's bugs the campaign catches (runs/mutation.json)
#   make vcan      bring up vcan0 on a host whose kernel has CAN (root or sudo)
#   make clean

SHELL := /bin/bash
PY ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
BUILD := build
GEN := $(BUILD)/gen
DBC := dbc/heading.dbc
SCENARIO ?= scenarios/section4.toml

CC ?= cc
WARN := -std=c11 -Wall -Wextra -Werror -pedantic -Wconversion -Wsign-conversion -Wdouble-promotion \
        -Wfloat-equal -Wundef -Wswitch-enum -Wmissing-declarations -Wshadow
GENWARN := -std=c11 -Wall -Wextra -Wpedantic -Werror
OPT := -O2 -g
SAN := -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all
FW := firmware_stub
INC := -I$(FW)/include -I$(FW)/src -I$(GEN)
SHELL_INC := -I$(FW)/include -I$(GEN)
CORE_SRC := $(FW)/src/hc_core.c $(FW)/src/hc_frames.c $(FW)/src/hc_attitude.c
CORE_HDR := $(FW)/include/hc_core.h $(wildcard $(FW)/src/*.h) $(FW)/src/hc_att_real.inc $(GEN)/hc_can.h
# clang's UBSan, with what gcc's lacks (float-cast-overflow): the tests and the fuzzer run under it
CLANG_UB := -fsanitize=undefined,float-cast-overflow,integer-divide-by-zero -fno-sanitize-recover=all

.PHONY: all lock gen run campaign mutation test test-c test-py test-web test-vcan test-target test-pil pil lint bench deps vcan vectors contract-doc schemas clean fuzz fuzz-short

all: $(BUILD)/hc_unit $(BUILD)/libhc_core.so $(BUILD)/libhcx.so $(BUILD)/hcx_raw $(BUILD)/libhcs.so $(BUILD)/core_cflags.txt

# ---------------------------------------------------------------- set-up
$(VENV)/.stamp: pyproject.toml constraints.txt
	$(PY) -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q -c constraints.txt -e '.[dev]'
	touch $@

# the environment's versions, written down for the next fresh machine (after a change of pyproject.toml's
# dependencies has passed make test)
lock: $(VENV)/.stamp
	{ sed -n '1,2p' constraints.txt; $(VENV)/bin/pip freeze --exclude-editable; } > constraints.txt.new
	mv constraints.txt.new constraints.txt

# Debian packages (installed when root): clang-format for the C format check, can-utils (the vcan tests
# replay the bench's traces with canplayer and convert them with log2asc), chromium (the review's web
# viewer is tested in it), the Cortex-M toolchain with newlib and QEMU's ARM boards (processor in the
# loop), and
# where the kernel has no CAN, what the VM that runs the vcan parts needs.
deps:
	@need=""; command -v clang-format >/dev/null || need="$$need clang-format"; \
	command -v clang >/dev/null || need="$$need clang"; \
	ls /usr/lib/llvm-*/lib/clang/*/lib/linux/libclang_rt.fuzzer-x86_64.a >/dev/null 2>&1 || need="$$need libclang-rt-14-dev"; \
	command -v canplayer >/dev/null || need="$$need can-utils"; \
	command -v chromium >/dev/null || need="$$need chromium"; \
	command -v arm-none-eabi-gcc >/dev/null || need="$$need gcc-arm-none-eabi"; \
	[ -e /usr/lib/arm-none-eabi/newlib/libc.a ] || [ -e /usr/lib/arm-none-eabi/lib/libc.a ] || need="$$need libnewlib-arm-none-eabi"; \
	command -v qemu-system-arm >/dev/null || need="$$need qemu-system-arm"; \
	if [ -e /sys/class/net/vcan0 ] || ip link add dev vcan0 type vcan 2>/dev/null; then \
	  ip link set up vcan0 2>/dev/null || true; \
	else \
	  ls /boot/vmlinuz-* >/dev/null 2>&1 || need="$$need linux-image-amd64"; \
	  command -v qemu-system-x86_64 >/dev/null || need="$$need qemu-system-x86"; \
	  command -v busybox >/dev/null || need="$$need busybox-static"; \
	fi; \
	if [ -n "$$need" ]; then \
	  if [ "$$(id -u)" != 0 ]; then echo "error: Debian packages needed:$$need (run 'sudo make deps')" >&2; exit 1; fi; \
	  echo "installing Debian packages:$$need"; \
	  apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $$need; \
	fi

SUDO := $(if $(filter 0,$(shell id -u)),,sudo)
vcan:
	$(SUDO) modprobe vcan
	$(SUDO) ip link add dev vcan0 type vcan 2>/dev/null || true
	$(SUDO) ip link set up vcan0

# ---------------------------------------------------------------- build
gen: $(GEN)/hc_can.c
$(GEN)/hc_can.c $(GEN)/hc_can.h: $(DBC) $(VENV)/.stamp
	mkdir -p $(GEN)
	$(VENV)/bin/cantools generate_c_source --use-round --database-name hc_can -o $(GEN) $(DBC)

$(BUILD)/hc_can.o: $(GEN)/hc_can.c $(GEN)/hc_can.h
	$(CC) $(GENWARN) $(OPT) -fPIC -c -o $@ $<

$(BUILD)/libhc_core.a: $(CORE_SRC) $(CORE_HDR)
	mkdir -p $(BUILD)/core
	for f in $(CORE_SRC); do $(CC) $(WARN) $(OPT) $(INC) -c -o $(BUILD)/core/$$(basename $$f .c).o $$f || exit 1; done
	ar rcs $@ $(BUILD)/core/*.o

# the shell sees only the public header: the state is opaque to it
$(BUILD)/hc_unit: $(FW)/shell/main.c $(FW)/shell/can_raw.c $(FW)/shell/can_raw.h $(FW)/include/hc_core.h $(BUILD)/libhc_core.a $(BUILD)/hc_can.o
	$(CC) $(WARN) $(OPT) $(SHELL_INC) -o $@ $(FW)/shell/main.c $(FW)/shell/can_raw.c $(BUILD)/libhc_core.a $(BUILD)/hc_can.o -lm

$(BUILD)/libhc_core.so: $(CORE_SRC) $(CORE_HDR) $(BUILD)/hc_can.o $(BUILD)/core_cflags.txt
	$(CC) $(WARN) $(OPT) $(INC) -fPIC -shared -o $@ $(CORE_SRC) $(BUILD)/hc_can.o -lm

# the core's warning flags, for bench mutate (a mutant these flags refuse is one the project never builds)
$(BUILD)/core_cflags.txt: Makefile
	mkdir -p $(BUILD)
	echo '$(WARN)' > $@

# the bench's native per-sample exchange on SocketCAN and the watchdog of its own scheduling (bench/native: the
# bench's, not the unit's), and the raw C<->C sender `bench perf vcan` measures the bench against
NATIVE := bench/native
$(BUILD)/libhcx.so: $(NATIVE)/hcx.c $(NATIVE)/hcx_trace.c $(NATIVE)/hcx_bits.c $(NATIVE)/hcx.h $(NATIVE)/hcw.c $(NATIVE)/hcw.h
	mkdir -p $(BUILD)
	$(CC) $(WARN) $(OPT) -fPIC -shared -pthread -o $@ $(NATIVE)/hcx.c $(NATIVE)/hcx_trace.c $(NATIVE)/hcx_bits.c $(NATIVE)/hcw.c -lm

# the emulator's sensors and integrators in one pass (bench.stimulus.integrator.readings_for): the numpy
# model's operations in its order, so no contraction into fused multiply-adds
$(BUILD)/libhcs.so: $(NATIVE)/hcs.c $(NATIVE)/hcs.h
	mkdir -p $(BUILD)
	$(CC) $(WARN) $(OPT) -ffp-contract=off -fPIC -shared -o $@ $(NATIVE)/hcs.c -lm

# the raw limit of the exchange: the bench's C on both ends, its socket set up as the unit's shell does
$(BUILD)/hcx_raw: $(NATIVE)/hcx_raw.c $(NATIVE)/hcx.c $(NATIVE)/hcx.h $(FW)/shell/can_raw.c $(FW)/shell/can_raw.h $(GEN)/hc_can.h
	mkdir -p $(BUILD)
	$(CC) $(WARN) $(OPT) -pthread -I$(FW)/shell -I$(GEN) -o $@ $(NATIVE)/hcx_raw.c $(NATIVE)/hcx.c $(FW)/shell/can_raw.c -lm

TEST_SRC := $(FW)/test/test_hc_core.c
$(BUILD)/test_hc_core: $(TEST_SRC) $(CORE_SRC) $(CORE_HDR) $(GEN)/hc_can.c
	$(CC) $(WARN) $(OPT) $(INC) -o $@ $(TEST_SRC) $(CORE_SRC) $(GEN)/hc_can.c -lm

$(BUILD)/test_hc_core_san: $(TEST_SRC) $(CORE_SRC) $(CORE_HDR) $(GEN)/hc_can.c
	$(CC) $(WARN) -O1 -g $(SAN) $(INC) -o $@ $(TEST_SRC) $(CORE_SRC) $(GEN)/hc_can.c -lm

$(BUILD)/test_hc_core_clang_ub: $(TEST_SRC) $(CORE_SRC) $(CORE_HDR) $(GEN)/hc_can.c | deps
	clang $(WARN) -O1 -g $(CLANG_UB) $(INC) -o $@ $(TEST_SRC) $(CORE_SRC) $(GEN)/hc_can.c -lm

# libFuzzer on the core's frame entry point and the generated decoders (clang, ASan, UBSan)
FUZZ_RUNS ?= 10000000
FUZZ_FLAGS := -g -O1 -fsanitize=fuzzer,address,undefined,float-cast-overflow -fno-sanitize-recover=all
$(BUILD)/fuzz_hc_frame: $(FW)/fuzz/fuzz_hc_frame.c $(CORE_SRC) $(CORE_HDR) $(GEN)/hc_can.c | deps
	clang $(WARN) -Wno-unused-command-line-argument $(FUZZ_FLAGS) $(INC) -o $@ $(FW)/fuzz/fuzz_hc_frame.c \
	  $(CORE_SRC) $(GEN)/hc_can.c -lm

# and on the firmware's SLCAN line protocol (the serial link's every byte)
$(BUILD)/fuzz_slcan: $(FW)/fuzz/fuzz_slcan.c $(FW)/target/slcan.c $(FW)/target/slcan.h | deps
	clang $(WARN) -Wno-unused-command-line-argument $(FUZZ_FLAGS) -I$(FW)/target -o $@ $(FW)/fuzz/fuzz_slcan.c \
	  $(FW)/target/slcan.c

$(BUILD)/fuzz_corpus/.stamp: tests/vectors/frames.csv $(VENV)/.stamp
	$(VPY) -m bench.apps.vectors --fuzz-corpus $(BUILD)/fuzz_corpus
	touch $@

fuzz: $(BUILD)/fuzz_hc_frame $(BUILD)/fuzz_corpus/.stamp $(BUILD)/fuzz_slcan
	$(BUILD)/fuzz_hc_frame -runs=$(FUZZ_RUNS) -max_len=512 -timeout=5 -print_final_stats=1 $(BUILD)/fuzz_corpus
	$(BUILD)/fuzz_slcan -runs=$(FUZZ_RUNS) -max_len=256 -timeout=5 -print_final_stats=1 -dict=$(FW)/fuzz/slcan.dict

fuzz-short: $(BUILD)/fuzz_hc_frame $(BUILD)/fuzz_corpus/.stamp $(BUILD)/fuzz_slcan
	$(BUILD)/fuzz_hc_frame -runs=100000 -max_len=512 -timeout=5 -print_final_stats=1 $(BUILD)/fuzz_corpus
	$(BUILD)/fuzz_slcan -runs=200000 -max_len=256 -timeout=5 -print_final_stats=1 -dict=$(FW)/fuzz/slcan.dict

# ---------------------------------------------------------------- the target (processor in the loop)
# The same core as bare-metal Cortex-M firmware (firmware_stub/target: startup, board, SLCAN shell) for the
# MPS2 boards QEMU emulates: M3 (mps2-an385; the PIL unit), M0+ (Thumb-1, no FPU, no divider; run on the
# M3 board, whose instruction set contains it) and M4F (mps2-an386). The test harness, semihosted (newlib's
# rdimon: argv and the vector files through the host), replays tests/vectors on each.
ARM_CC := arm-none-eabi-gcc
TGT := $(FW)/target
TGT_SRC := $(TGT)/startup.c $(TGT)/board.c $(TGT)/slcan.c $(TGT)/main.c
TGT_HDR := $(TGT)/board.h $(TGT)/slcan.h $(TGT)/mps2.ld
CPU_m3 := -mcpu=cortex-m3 -mthumb
CPU_m0plus := -mcpu=cortex-m0plus -mthumb
CPU_m4f := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
TGT_CFLAGS = $(WARN) -O2 -g -ffunction-sections -fdata-sections $(INC) -I$(TGT)
TGT_LDFLAGS := -T $(TGT)/mps2.ld -Wl,--gc-sections
QEMU_ARM := qemu-system-arm

$(BUILD)/fw_%.elf: $(TGT_SRC) $(TGT_HDR) $(CORE_SRC) $(CORE_HDR) $(GEN)/hc_can.c | deps
	$(ARM_CC) $(CPU_$*) $(TGT_CFLAGS) $(TGT_LDFLAGS) -nostartfiles --specs=nano.specs --specs=nosys.specs \
	  -Wl,-Map,$(BUILD)/fw_$*.map -o $@ $(TGT_SRC) $(CORE_SRC) $(GEN)/hc_can.c -lm

# the update alone, for bench perf pil (an instruction-counting emulator calls its functions)
$(BUILD)/perf_%.elf: $(TGT)/perf.c $(TGT)/startup.c $(TGT_HDR) $(CORE_SRC) $(CORE_HDR) $(GEN)/hc_can.c | deps
	$(ARM_CC) $(CPU_$*) $(TGT_CFLAGS) $(TGT_LDFLAGS) -nostartfiles --specs=nano.specs --specs=nosys.specs \
	  -Wl,-u,perf_setup,-u,perf_update,-u,perf_frame -o $@ $(TGT)/startup.c $(TGT)/perf.c $(CORE_SRC) $(GEN)/hc_can.c -lm

$(BUILD)/test_hc_core_%.elf: $(TEST_SRC) $(TGT)/startup.c $(TGT_HDR) $(CORE_SRC) $(CORE_HDR) $(GEN)/hc_can.c | deps
	$(ARM_CC) $(CPU_$*) $(TGT_CFLAGS) -DHC_TARGET_SEMIHOSTED $(TGT_LDFLAGS) --specs=rdimon.specs \
	  -o $@ $(TGT)/startup.c $(TEST_SRC) $(CORE_SRC) $(GEN)/hc_can.c -lm

BOARD_m3 := mps2-an385
BOARD_m0plus := mps2-an385
BOARD_m4f := mps2-an386
TARGETS := m0plus m3 m4f
test-target: $(foreach t,$(TARGETS),$(BUILD)/test_hc_core_$(t).elf)
	printf '%s\n' $(foreach t,$(TARGETS),"$(t) $(BOARD_$(t))") | xargs -P 2 -L 1 sh -c \
	  'timeout 900 $(QEMU_ARM) -M $$1 -nographic -monitor none -serial none \
	     -semihosting-config enable=on,target=native,arg=test_hc_core,arg=tests/vectors \
	     -kernel $(BUILD)/test_hc_core_$$0.elf > $(BUILD)/test_target_$$0.txt 2>&1; rc=$$?; \
	   echo "target $$0 on $$1: $$(tail -1 $(BUILD)/test_target_$$0.txt)"; exit $$rc' \
	  || { tail -20 $(BUILD)/test_target_*.txt; exit 1; }

# the default scenario's Section 4 motion for 60 s through the M3 firmware in QEMU, over python-can's slcan
# (and the cost-model builds `bench perf pil` reads, so that it runs after `make pil` as the README shows)
PIL_FW := $(foreach t,$(TARGETS),$(BUILD)/fw_$(t).elf)
PIL_PERF := $(foreach t,$(TARGETS),$(BUILD)/perf_$(t).elf)
pil: deps $(VENV)/.stamp $(PIL_FW) $(PIL_PERF) $(BUILD)/libhcs.so
	$(VENV)/bin/bench run $(SCENARIO) --duration-s 60 --pil $(BUILD)/fw_m3.elf --trace --no-rrd

test-pil: deps $(VENV)/.stamp pil $(PIL_PERF) $(BUILD)/libhc_core.so
	$(VPY) -m pytest -q -p no:cacheprovider tests/test_pil.py

# ---------------------------------------------------------------- run
run: deps $(VENV)/.stamp $(BUILD)/hc_unit $(BUILD)/libhcx.so $(BUILD)/libhcs.so
	$(VPY) -m compileall -q bench
	scripts/with_vcan.sh $(CURDIR)/$(VENV)/bin/bench run $(SCENARIO) --channel vcan0 --unit $(BUILD)/hc_unit

# the acceptance campaign in-process (JUnit XML, HTML, evidence in runs/campaign-acceptance/), and its
# mutation score: mutants of the unit's C core against the campaign's quick form on Dask (runs/mutation.json)
campaign: deps $(VENV)/.stamp $(BUILD)/libhc_core.so $(BUILD)/libhcs.so
	$(VENV)/bin/bench campaign campaigns/acceptance.toml --out $(CURDIR)/runs/campaign-acceptance

mutation: deps $(VENV)/.stamp $(BUILD)/libhc_core.so $(BUILD)/core_cflags.txt
	$(VENV)/bin/bench mutate campaigns/acceptance.toml --seeds 2,3,4 --mutants 300 --json $(CURDIR)/runs/mutation.json --min-score 0.95

# ---------------------------------------------------------------- tests
test: test-c fuzz-short test-py lint test-web test-target test-pil test-vcan

test-c: $(BUILD)/test_hc_core $(BUILD)/test_hc_core_san $(BUILD)/test_hc_core_clang_ub
	$(BUILD)/test_hc_core tests/vectors
	$(BUILD)/test_hc_core_san tests/vectors
	$(BUILD)/test_hc_core_clang_ub tests/vectors

test-py: deps $(VENV)/.stamp $(BUILD)/libhc_core.so $(BUILD)/core_cflags.txt $(BUILD)/hc_unit $(BUILD)/hcx_raw $(BUILD)/libhcx.so $(BUILD)/libhcs.so
	$(VPY) -m pytest -q -p no:cacheprovider -n auto -m "not hil and not browser and not target"

# the review's web viewer in headless Chromium (a browser and a viewer beside the tests: a stage of its own)
test-web: deps $(VENV)/.stamp $(BUILD)/libhc_core.so $(BUILD)/libhcs.so
	$(VPY) -m pytest -q -p no:cacheprovider tests/test_review_web.py

test-vcan: deps $(VENV)/.stamp $(BUILD)/hc_unit $(BUILD)/libhcx.so $(BUILD)/libhcs.so
	$(VPY) -m compileall -q bench tests
	scripts/with_vcan.sh $(CURDIR)/$(VPY) -m pytest -q -p no:cacheprovider tests/test_hil_vcan.py

lint: deps $(VENV)/.stamp
	clang-format --dry-run --Werror $(FW)/*/*.c $(FW)/*/*.h $(NATIVE)/*.c $(NATIVE)/*.h
	$(VENV)/bin/ruff check bench tests
	$(VENV)/bin/ruff format --check bench tests
	$(VENV)/bin/mypy
	$(VENV)/bin/lint-imports

vectors: $(VENV)/.stamp
	$(VPY) -m bench.apps.vectors tests/vectors

# the frame tables of docs/CONTRACT.md, made from the DBC (a test fails while they are stale)
contract-doc: $(VENV)/.stamp
	$(VPY) -m bench.contract.doc docs/CONTRACT.md

# the input files' JSON Schemas (schemas/, which the shipped TOML files declare for editors)
schemas: $(VENV)/.stamp
	for k in scenario campaign equivalent requirements bus-config manifest; do $(VENV)/bin/python -m bench.cli schema $$k --out schemas/$$k.schema.json; done

# in-process benchmarks, the Monte Carlo sweep on Dask (1 worker against 2, and the two goal sweeps: about
# 4 minutes; runs/perf-sweep.json), then the speed over vcan0 against the raw C<->C limit (bench perf vcan,
# in the VM where the kernel has no CAN; its figures also in runs/perf-vcan.json), then the figures users wait on
# beside their goals (bench perf goals: runs/bench.json; bench perf compare OLD.json NEW.json compares two)
bench: deps $(VENV)/.stamp $(BUILD)/libhc_core.so $(BUILD)/core_cflags.txt $(BUILD)/hc_unit $(BUILD)/libhcx.so $(BUILD)/hcx_raw $(BUILD)/libhcs.so \
       $(PIL_FW) $(PIL_PERF)
	$(VENV)/bin/bench perf all
	$(VENV)/bin/bench perf sweep --json $(CURDIR)/runs/perf-sweep.json
	$(VENV)/bin/bench perf pil --json $(CURDIR)/runs/perf-pil.json
	$(VENV)/bin/bench mutate campaigns/acceptance.toml --seeds 2,3,4 --mutants 300 --json $(CURDIR)/runs/mutation.json --min-score 0.95
	$(VPY) -m compileall -q bench
	scripts/with_vcan.sh $(CURDIR)/$(VENV)/bin/bench perf vcan --json $(CURDIR)/runs/perf-vcan.json
	$(VENV)/bin/bench perf goals --json $(CURDIR)/runs/bench.json

clean:
	rm -rf $(BUILD)

distclean: clean
	rm -rf $(VENV)
