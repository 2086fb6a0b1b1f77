/*
 * scenario.h - small simulated plants for the core's unit tests: random
 * walk states, sensors on one state each, some with a bias, seeded.
 */
#ifndef SCENARIO_H
#define SCENARIO_H

#include "fkf.h"

#include <stdint.h>

#define SC_MAX_STATES 8
#define SC_MAX_SENSORS 32

typedef struct scenario {
    uint64_t seed, rng;
    uint32_t n, k;             /* states, sensors; m = k (one bias each) */
    double A[SC_MAX_STATES * SC_MAX_STATES], Q[SC_MAX_STATES * SC_MAX_STATES];
    double P0[SC_MAX_STATES * SC_MAX_STATES];
    double c_sigma[SC_MAX_SENSORS];
    double truth[SC_MAX_STATES];
    double bias[SC_MAX_SENSORS];
    double sigma[SC_MAX_SENSORS];
    uint32_t state_of[SC_MAX_SENSORS];
    int has_bias[SC_MAX_SENSORS];
    double h[SC_MAX_SENSORS][SC_MAX_STATES];
    fkf_term term[SC_MAX_SENSORS];
    fkf_row rows[SC_MAX_SENSORS];
    fkf_model model;
} scenario;

/* n random-walk states (q per block), k sensors round-robin on the states;
 * sensor 0 is a reference (no bias term); the others have a true bias. */
void scenario_init(scenario *sc, uint64_t seed, uint32_t n, uint32_t k, uint32_t window);
/* Advance the truth one block and fill sc->rows; returns the row count. */
uint32_t scenario_block(scenario *sc);
double scenario_gauss(scenario *sc);

/* The whole persistent state of f (its checkpoint, malloc'd; NULL if it
 * cannot be taken), to compare filters bit for bit. */
unsigned char *scenario_checkpoint(const fkf *f, size_t *size);
/* a and b hold the same persistent state, bit for bit. */
int scenario_same_state(const fkf *a, const fkf *b);

#endif
