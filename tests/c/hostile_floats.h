/* The random and hostile float inputs the firmware's fuzz drivers share (firmware_fuzz.c, estimator_fuzz.c):
 * one driver per process, so the generator's state is the driver's own. */
#ifndef HOSTILE_FLOATS_H
#define HOSTILE_FLOATS_H

#include <math.h>
#include <stdint.h>

static uint64_t rng_state;

static uint32_t next(void) {  /* xorshift64* */
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return (uint32_t)((rng_state * 2685821657736338717ull) >> 32);
}

static float uniform(float lo, float hi) { return lo + (hi - lo) * (float)(next() >> 8) / 16777216.0f; }

/* Mostly in [lo, hi]; sometimes an edge, just outside, NaN, inf or huge. */
static float hostile(float lo, float hi) {
    switch (next() % 12) {
    case 0: return NAN;
    case 1: return (next() & 1) ? INFINITY : -INFINITY;
    case 2: return (next() & 1) ? 3e38f : -3e38f;
    case 3: return lo;
    case 4: return hi;
    case 5: return nextafterf(lo, -INFINITY);
    case 6: return nextafterf(hi, INFINITY);
    default: return uniform(lo, hi);
    }
}

#endif
