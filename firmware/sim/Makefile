# Emulator harness for the flowgraph firmware (Debian: simavr, libsimavr-dev).
# libsimavr-dev ships libsimavr.a, whose libelf dependency has no -dev package on the build
# path; linking the runtime libsimavr.so.2 (which brings libelf.so.1) avoids it.
CC ?= cc
CFLAGS ?= -O2 -g -Wall -Wextra
SIMAVR_CFLAGS := $(shell pkg-config --cflags simavr 2>/dev/null || echo -I/usr/include/simavr)
LDLIBS := -l:libsimavr.so.2 -lutil -lm

fgsim: fgsim.c
	$(CC) $(CFLAGS) $(SIMAVR_CFLAGS) -o $@ $< $(LDLIBS)

clean:
	rm -f fgsim

.PHONY: clean
