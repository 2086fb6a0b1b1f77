/*
 * csv_in.h - samples from a CSV file for replay: an input of the app, as
 * the LCM log reader (lcmlog.h) is.  Header `time,sensor,value`; time in
 * seconds since t0, read to the nanosecond (the --record CSV writes nine
 * decimals, so a replay sees exactly the live times); sensor by its
 * configured name; value in engineering units.  A line holds at most
 * CSV_IN_LINE_MAX characters (without its "\n" or "\r\n"; the last one
 * may lack it); a NUL byte, a negative time or one beyond int64
 * nanoseconds is an error naming FILE:LINE.
 *
 * The reader takes any FILE: fmemopen of a buffer is what a fuzz target
 * gives it.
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

#define CSV_IN_LINE_MAX 511

/* Checks the header.  -1 with err ("FILE:1: reason") on error. */
int csv_in_open(csv_in_reader *r, FILE *f, const char *name, const fkfd_config *cfg, char *err,
                size_t err_size);
/* 1 and *s, 0 at the end, -1 with err ("FILE:LINE: reason"). */
int csv_in_next(csv_in_reader *r, fkfd_sample *s, char *err, size_t err_size);
/* Where the last sample came from, "FILE:LINE" (for messages). */
void csv_in_where(const csv_in_reader *r, char *buf, size_t size);

#endif
