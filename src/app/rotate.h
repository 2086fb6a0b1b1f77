/*
 * rotate.h - what fkfd writes at start never truncates what is there:
 * the --record CSV and a file://...?mode=w LCM log of an earlier run are
 * renamed aside first.  Rotation, not appending: a record or a log holds
 * one run on one time axis (times since that run's start); a second run
 * appended would restart at time 0 inside it, which a replay cannot tell
 * from damage (the CSV's samples would be late, the log's blocks go
 * backwards).  Renamed, every run stays intact, byte for byte, and
 * replays on its own.
 */
#ifndef FKFD_ROTATE_H
#define FKFD_ROTATE_H

#include <stddef.h>

/* If path exists and is not empty, rename it to
 * path.YYYYMMDDTHHMMSSZ (its last modification, UTC: when that run last
 * wrote), with .1, .2, ... appended while the name is taken (never
 * replacing a file).  0 and to set ("" when nothing was there), or -1
 * with err ("PATH: reason"). */
int rotate_aside(const char *path, char *to, size_t to_size, char *err, size_t err_size);

#endif
