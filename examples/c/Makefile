# Builds run_blob against the static library: `make -C examples/c` (runs cargo for the library
# first), then `examples/c/run_blob POLICY.blob`. The test capi/tests/c_example.rs builds the
# same file with the same flags against the library of its own cargo run.
ROOT := ../..
PROFILE ?= release
LIB := $(ROOT)/target/$(PROFILE)/libwrist_capi.a
CC ?= cc
CFLAGS ?= -std=c99 -O2 -Wall -Wextra -pedantic
LDLIBS := -lpthread -ldl -lm

run_blob: run_blob.c $(ROOT)/capi/include/wrist.h $(LIB)
	$(CC) $(CFLAGS) -I$(ROOT)/capi/include -o $@ run_blob.c $(LIB) $(LDLIBS)

$(LIB): FORCE
	cd $(ROOT) && cargo build --profile $(if $(filter debug,$(PROFILE)),dev,$(PROFILE)) -p wrist-capi

FORCE:

clean:
	rm -f run_blob

.PHONY: FORCE clean
