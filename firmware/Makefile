# Host builds of the I/O board firmware (gcc): the codec tool, the simulated board (a library), the C tests and the fuzzer.
# `make -C firmware` (or `make firmware` at the top) builds everything into firmware/build; the board
# itself is built with arduino-cli (firmware/README.md). Tests and fuzzer run under ASan + UBSan.
CC       ?= gcc
BUILD    := build
CSTD     := -std=c99 -Wall -Wextra -Werror -pedantic -Wshadow -Wconversion -O1 -g
SAN      := -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
INC      := -Isrc -Ihost
CODEC    := src/iob_codec.c src/iob_decoder.c
CORE     := $(CODEC) src/iob_watchdog.c src/iob_quad.c src/iob_board.c src/iob_dac.c
JSON     := host/json.c host/msg_json.c
HEADERS  := $(wildcard src/*.h host/*.h)

PROGRAMS := $(BUILD)/ioboard-codec $(BUILD)/test-vectors $(BUILD)/test-units $(BUILD)/fuzz-codec
LIBRARIES := $(BUILD)/libioboard-sim.so $(BUILD)/libioboard-sim-asan.so
SIM      := host/sim_lib.c host/hal_sim.c $(CORE)

.PHONY: all avr clean
all: $(PROGRAMS) $(LIBRARIES)

# The portable core for the board's 8-bit CPU (16-bit int), as strict as the host build; needs avr-gcc
# (Debian: gcc-avr avr-libc). Not part of `all`: the board itself is built with arduino-cli (README.md).
avr: | $(BUILD)
	mkdir -p $(BUILD)/avr
	for f in $(CORE); do avr-gcc -mmcu=atmega2560 -Os $(CSTD) -Isrc -c $$f -o $(BUILD)/avr/$$(basename $$f .c).o || exit 1; done
	avr-size $(BUILD)/avr/*.o

$(BUILD):
	mkdir -p $@

# the tools that serve others (vectors cross-check, Python tests) are built with the sanitizers too:
# any memory or UB error in them fails the test that uses them
$(BUILD)/ioboard-codec: host/codec_tool.c $(CODEC) $(JSON) $(HEADERS) | $(BUILD)
	$(CC) $(CSTD) $(SAN) $(INC) -o $@ host/codec_tool.c $(CODEC) $(JSON)

# the simulated board the Python emulator loads (drivers/ioboard/firmware_sim.py): optimized, in every lockstep
# and emulated run that picks it; and the same sources built with the sanitizers, which the tests load into a process that preloads ASan
$(BUILD)/libioboard-sim.so: $(SIM) $(HEADERS) | $(BUILD)
	$(CC) $(CSTD) -O2 -fPIC -shared $(INC) -o $@ $(SIM)

$(BUILD)/libioboard-sim-asan.so: $(SIM) $(HEADERS) | $(BUILD)
	$(CC) $(CSTD) $(SAN) -fPIC -shared $(INC) -o $@ $(SIM)

$(BUILD)/test-vectors: tests/test_vectors.c $(CODEC) $(JSON) $(HEADERS) | $(BUILD)
	$(CC) $(CSTD) $(SAN) $(INC) -o $@ tests/test_vectors.c $(CODEC) $(JSON)

$(BUILD)/test-units: tests/test_units.c tests/check.h host/hal_sim.c $(CORE) $(HEADERS) | $(BUILD)
	$(CC) $(CSTD) $(SAN) $(INC) -Itests -o $@ tests/test_units.c host/hal_sim.c $(CORE)

# LLVMFuzzerTestOneInput (tests/fuzz_codec.c) driven by the standalone gcc driver (tests/fuzz_main.c);
# with clang: clang -fsanitize=fuzzer,address,undefined -Isrc tests/fuzz_codec.c src/iob_codec.c src/iob_decoder.c (README.md)
$(BUILD)/fuzz-codec: tests/fuzz_codec.c tests/fuzz_main.c $(CODEC) $(HEADERS) | $(BUILD)
	$(CC) $(CSTD) $(SAN) $(INC) -o $@ tests/fuzz_codec.c tests/fuzz_main.c $(CODEC)

clean:
	rm -rf $(BUILD)
