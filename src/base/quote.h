/*
 * quote.h - text that goes into one-line messages, and the CSV time
 * field.  A value from a file or the wire is quoted before it is put in
 * a log line or an error message, so that a control character or an
 * endless string cannot break the line; sample times are written and read
 * back to the nanosecond, so that a recorded run replays exactly.
 */
#ifndef FKFD_QUOTE_H
#define FKFD_QUOTE_H

#include <stddef.h>
#include <stdint.h>

/* At most 40 characters of s into buf, anything not printable ASCII as
 * '?', "..." after a cut.  Returns buf (always terminated if size > 0). */
const char *quote_text(const char *s, char *buf, size_t size);

/* Seconds with up to nine decimals ("12.000000001", "-0.5", "7"; more
 * decimals are cut, spaces around are allowed; at least one digit) into
 * nanoseconds exactly.  0; -2 for a time beyond int64 nanoseconds (about
 * +-292 years); -1 for anything else. */
int csv_parse_time(const char *text, int64_t *ns);
/* ns as seconds with nine decimals: csv_parse_time reads it back exactly. */
void csv_format_time(char *buf, size_t size, int64_t ns);

#endif
