# Written by `robofish export-firmware` (docs/firmware.md): builds the example program main.c,
# which runs the equivalence vectors of rf_vectors.h, for the host and for the Cortex-M4F.
#
#   make host run-host     build with $(CC), run; prints PASS/FAIL, exit status 0 only on PASS
#   make arm run-qemu      build with $(ARM_CC) for QEMU's mps2-an386, run under $(QEMU)
#   make clean
#
# CC, ARM_CC and QEMU can be given on the command line: make CC=clang host run-host
CC = gcc
ARM_CC = arm-none-eabi-gcc
QEMU = qemu-system-arm
# the flags the library is written for: C99, float32 only, -DNCPG_FLOAT=1 on every file
CFLAGS = -std=c99 -O2 -Wall -Wextra -Werror -Wdouble-promotion -Wconversion -DNCPG_FLOAT=1
ARM_CFLAGS = -std=c99 -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard -Os -Wall -Wextra -Werror -Wdouble-promotion -DNCPG_FLOAT=1
LIBRARY = robofish_fw.c ncpg_core.c rf_agent.c
HEADERS = robofish_fw.h ncpg_core.h rf_agent.h rf_vectors.h
# cortex_m/: QEMU's mps2-an386 only (start-up, linker script, semihosting); the robot has its own
ARM_HARNESS = cortex_m/startup.c
ARM_LDFLAGS = -nostartfiles -T cortex_m/mps2_an386.ld
QEMU_FLAGS = -M mps2-an386 -nographic -monitor none -serial none -semihosting-config enable=on,target=native

.PHONY: host arm run-host run-qemu clean

host: build/host/example

arm: build/arm/example.elf

build/host/example: main.c $(LIBRARY) $(HEADERS)
	mkdir -p build/host
	$(CC) $(CFLAGS) main.c $(LIBRARY) -o $@ -lm

build/arm/example.elf: main.c $(LIBRARY) $(HEADERS) $(ARM_HARNESS) cortex_m/semihost.h cortex_m/mps2_an386.ld
	mkdir -p build/arm
	$(ARM_CC) $(ARM_CFLAGS) -DRF_SEMIHOSTING=1 -I. -Icortex_m $(ARM_LDFLAGS) main.c $(LIBRARY) $(ARM_HARNESS) -o $@ -lm

run-host: build/host/example
	./build/host/example

run-qemu: build/arm/example.elf
	$(QEMU) $(QEMU_FLAGS) -kernel build/arm/example.elf

clean:
	rm -rf build
