/* Callgrind's client requests, for bench/instructions.py: switch instrumentation on
 * and off around a window of a lockstep run. Outside valgrind each is a few no-op
 * instructions. Built with cc against valgrind's own header (valgrind/callgrind.h). */
#include <valgrind/callgrind.h>

void window_start(void) {
    CALLGRIND_ZERO_STATS;
    CALLGRIND_START_INSTRUMENTATION;
}

void window_stop(void) { CALLGRIND_STOP_INSTRUMENTATION; }

int under_valgrind(void) { return (int)RUNNING_ON_VALGRIND; }
