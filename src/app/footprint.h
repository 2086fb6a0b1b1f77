/*
 * footprint.h - the memory a configuration fixes at start-up, and the
 * budget it must fit (memory_budget).  --check prints and applies it; the
 * start, a replay and a reload apply it before anything large is made, so
 * that a configuration that would take the machine's memory (a window of
 * 1e7 blocks over 600 calibration terms is 13 TiB) is refused with what
 * takes the memory, instead of starting and being killed, or swapping.
 */
#ifndef FKFD_FOOTPRINT_H
#define FKFD_FOOTPRINT_H

#include "config.h"

#include <stddef.h>
#include <stdio.h>

/* Bytes; a part beyond counting is SIZE_MAX (and so is the total). */
typedef struct footprint {
    size_t estimator;      /* the core's arena (its window) and the row buffers */
    size_t state_capture;  /* the checkpoint capture buffer (persist.h), when state is kept */
    size_t state_image;    /* one more state image for a while: the file read at start,
                              the image a reload carries, the file on disk checked */
    size_t queues, blocks, snapshots, map, lcm;
    size_t total;
    int state_kept;
} footprint;

/* fp for cfg; -1 with err if the register map cannot be built (the
 * configuration cannot be served at all). */
int footprint_of(const fkfd_config *cfg, footprint *fp, char *err, size_t err_size);
/* The table --check prints, one part a line. */
void footprint_print(FILE *f, const footprint *fp);
/* 0 within cfg->memory_budget; else -1 with err: "FILE: memory_budget:
 * ..." naming the footprint, its largest part and what makes it. */
int footprint_check(const fkfd_config *cfg, const footprint *fp, char *err, size_t err_size);
/* Before a start, a replay or a reload: footprint_of and footprint_check.
 * allow (--allow-large): beyond the budget is a warning (logged), not an
 * error.  0: go on; -1 with err. */
int footprint_admit(const fkfd_config *cfg, int allow, char *err, size_t err_size);
/* "1.5 KiB", "12.00 MiB", "3.20 GiB", "13.06 TiB" */
const char *footprint_bytes(size_t bytes, char *buf, size_t size);

#endif
