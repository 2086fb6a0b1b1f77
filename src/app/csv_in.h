/*
 * csv_in.h - samples from a CSV file for replay: an input of the app, as
 * the LCM log reader (lcmlog.h) is.  Header `time,sensor,value`; time in
 * seconds since t0, read to the nanosecond (the --record CSV writes nine
 * decimals, so a replay sees exactly the live times); sensor by its
 * configured name; value in engineering units.
 */
#ifndef FKFD_CSV_IN_H
#define FKFD_CSV_IN_H

#include "config.h"
#include "sample.h"

#include <stddef.h>
#include <stdio.h>

typedef struct csv_in_reader {
    FILE *f;
    const fkfd_config *cfg;
    const char *name;          /* for messages */
    unsigned long line;
} csv_in_reader;

/* Checks the header.  -1 with err ("FILE:1: reason") on error. */
int csv_in_open(csv_in_reader *r, FILE *f, const char *name, const fkfd_config *cfg, char *err,
                size_t err_size);
/* 1 and *s, 0 at the end, -1 with err ("FILE:LINE: reason"). */
int csv_in_next(csv_in_reader *r, fkfd_sample *s, char *err, size_t err_size);

#endif
