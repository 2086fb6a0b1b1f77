/*
 * carry.h - what a state file gives a new estimator of a configuration:
 * the checkpoint as it is when the model is the same, otherwise every
 * unchanged sensor's calibration as its prior (its values and their sds:
 * the correlations between terms and between sensors are not carried,
 * an approximation the README states), new sensors from their configured
 * priors, states by name.  The time fkfd was down becomes a forecast and
 * the drift terms' time base continues.  Start and SIGHUP use the same.
 */
#ifndef FKFD_CARRY_H
#define FKFD_CARRY_H

#include "config.h"
#include "estimator.h"
#include "statefile.h"

#include <stdint.h>

typedef struct carry {
    est_start start;
    int exact;                 /* the checkpoint restores as it is */
    uint32_t kept, added, removed; /* sensors */
    uint32_t states_kept;
    double gap_s;              /* seconds between saving and now */
    double *arrays;            /* what start's arrays point into */
    unsigned char *carried;    /* start.carried */
} carry;

/* Plan cfg's start from img, saved at img->h->saved_wall_ns, for a run
 * starting at wall_now_ns.  exact_allowed 0: carry over even if the model
 * is the same (the core refused its checkpoint).  0, or -1 with err. */
int carry_plan(const fkfd_config *cfg, const sf_image *img, int64_t wall_now_ns,
               int exact_allowed, carry *out, char *err, size_t err_size);
void carry_free(carry *c);

#endif
