/*
 * modbus_report.h - what a Modbus link tells the journal about replies
 * that bring no value: exception replies, bad replies (malformed, wrong
 * transaction id, CRC), late replies (after the timeout) and, on a serial
 * line, no reply at all (a TCP link says "connection lost" for that).
 *
 * Counters alone tell an operator nothing until someone looks, and one
 * line per failed read would flood the journal.  So, per link: the first
 * failure of each kind in an episode (failures up to a clean pass) in
 * full: unit, function, address, what was wrong; while the episode lasts,
 * at most one line per MB_REPORT_NS with the counts; a line when a pass
 * is clean again.  A fault that comes and goes does not repeat its first
 * line more than once per MB_REPORT_NS: what it does in between is
 * counted into the next line, so every failure is in some line.
 */
#ifndef FKFD_MODBUS_REPORT_H
#define FKFD_MODBUS_REPORT_H

#include <stdint.h>

#define MB_REPORT_NS (60 * 1000000000LL)

enum mb_trouble { MB_TR_EXCEPTION, MB_TR_BAD, MB_TR_LATE, MB_TR_SILENT, MB_TR_KINDS };

typedef struct mb_report {
    int active;                         /* an episode: failures since the last clean pass */
    int shown;                          /* and a line said so */
    unsigned seen;                      /* the kinds in it, bit per kind */
    int64_t since_ns;                   /* its first failure */
    int64_t last_line_ns;               /* 0: no line yet */
    int64_t first_line_ns[MB_TR_KINDS]; /* a kind's last first-of-an-episode line */
    uint64_t n[MB_TR_KINDS];            /* failures in no line yet */
} mb_report;

/* A failure of kind at now_ns; what says it in full ("unit 1 function 3
 * address 0 (2 registers): exception 4 (...)"). */
void mbr_trouble(mb_report *r, const char *link, int64_t now_ns, enum mb_trouble kind,
                 const char *what);
/* A pass over the plan with replies and no failure. */
void mbr_clean(mb_report *r, const char *link, int64_t now_ns);

#endif
