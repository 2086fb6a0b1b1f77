/*
 * modbus_report.c - a Modbus link's reply failures in the journal
 * (modbus_report.h).
 */
#include "modbus_report.h"

#include "log.h"

#include <stdio.h>
#include <string.h>

/* "3 exceptions, 1 bad reply": the failures in no line yet; "" if none */
static void counts(const mb_report *r, char *out, size_t size)
{
    static const char *const one[] = {"exception", "bad reply", "late reply", "unanswered read"};
    static const char *const many[] = {"exceptions", "bad replies", "late replies",
                                       "unanswered reads"};
    size_t at = 0;
    out[0] = 0;
    for (int k = 0; k < MB_TR_KINDS; k++) {
        if (!r->n[k]) continue;
        int w = snprintf(out + at, size - at, "%s%llu %s", at ? ", " : "",
                         (unsigned long long)r->n[k], r->n[k] == 1 ? one[k] : many[k]);
        if (w < 0 || (size_t)w >= size - at) break;
        at += (size_t)w;
    }
}

static int due(const mb_report *r, int64_t now_ns)
{
    return !r->last_line_ns || now_ns - r->last_line_ns >= MB_REPORT_NS;
}

static void said(mb_report *r, int64_t now_ns)
{
    memset(r->n, 0, sizeof r->n);
    r->last_line_ns = now_ns;
}

static double secs(int64_t ns)
{
    return (double)ns / 1e9;
}

void mbr_trouble(mb_report *r, const char *link, int64_t now_ns, enum mb_trouble kind,
                 const char *what)
{
    char c[160];
    if (!r->active) {
        r->active = 1;
        r->shown = 0;
        r->seen = 0;
        r->since_ns = now_ns;
    }
    int news = !(r->seen & (1u << kind)) &&
               (!r->first_line_ns[kind] || now_ns - r->first_line_ns[kind] >= MB_REPORT_NS);
    r->seen |= 1u << kind;
    if (news || (!r->shown && due(r, now_ns))) {
        /* this one is the line; the others not yet in one are named */
        counts(r, c, sizeof c);
        pr_warning("modbus %s: %s%s%s%s", link, what, c[0] ? " (and, not reported before: " : "",
                   c, c[0] ? ")" : "");
        r->first_line_ns[kind] = now_ns;
        r->shown = 1;
        said(r, now_ns);
        return;
    }
    r->n[kind]++;
    if (r->shown && due(r, now_ns)) {
        counts(r, c, sizeof c);
        pr_warning("modbus %s: still failing after %.0f s: %s in the last %.0f s; latest: %s",
                   link, secs(now_ns - r->since_ns), c, secs(now_ns - r->last_line_ns), what);
        said(r, now_ns);
    }
}

void mbr_clean(mb_report *r, const char *link, int64_t now_ns)
{
    char c[160];
    if (r->active) {
        r->active = 0;
        if (r->shown) {
            counts(r, c, sizeof c);
            pr_notice("modbus %s: replies good again after %.1f s%s%s%s", link,
                      secs(now_ns - r->since_ns), c[0] ? " (since the last line: " : "", c,
                      c[0] ? ")" : "");
            said(r, now_ns);
            return;
        }
    }
    /* failures of episodes that were not shown (a fault that comes and
     * goes): in a line of their own once one is due */
    counts(r, c, sizeof c);
    if (c[0] && due(r, now_ns)) {
        pr_warning("modbus %s: %s in the last %.0f s, each time good again at the next pass", link,
                   c, secs(now_ns - r->last_line_ns));
        said(r, now_ns);
    }
}
