/* quote.c - see quote.h */
#include "quote.h"

#include <ctype.h>
#include <inttypes.h>
#include <stdio.h>
#include <string.h>

const char *quote_text(const char *s, char *buf, size_t size)
{
    /* enough to recognise a value, short enough for one line */
    enum { MAXLEN = 40 };
    size_t o = 0, i;
    if (size == 0)
        return buf;
    for (i = 0; i < MAXLEN && s[i] && o + 1 < size; i++)
        buf[o++] = (s[i] >= 0x20 && s[i] < 0x7f) ? s[i] : '?';
    buf[o] = 0;
    if (s[i] && size > 4 && o + 4 < size)
        strcat(buf, "...");
    return buf;
}

int csv_parse_time(const char *p, int64_t *ns)
{
    int neg = 0;
    while (*p == ' ')
        p++;
    if (*p == '-' || *p == '+')
        neg = *p++ == '-';
    if (!isdigit((unsigned char)*p) && *p != '.')
        return -1;
    int64_t sec = 0, frac = 0;
    int digits = 0;
    while (isdigit((unsigned char)*p)) {
        if (sec > INT64_MAX / 1000000000LL)
            return -1; /* beyond what int64 nanoseconds hold */
        sec = sec * 10 + (*p++ - '0');
    }
    if (*p == '.') {
        p++;
        while (isdigit((unsigned char)*p)) {
            if (digits < 9) {
                frac = frac * 10 + (*p - '0');
                digits++;
            }
            p++;
        }
    }
    while (*p == ' ')
        p++;
    if (*p)
        return -1;
    for (; digits < 9; digits++)
        frac *= 10;
    /* the last digit may still have carried it past (a file's time, not
     * ours: refused, not wrapped into a negative one) */
    if (sec > INT64_MAX / 1000000000LL || sec * 1000000000LL > INT64_MAX - frac)
        return -1;
    *ns = (sec * 1000000000LL + frac) * (neg ? -1 : 1);
    return 0;
}

void csv_format_time(char *buf, size_t size, int64_t ns)
{
    const char *sign = ns < 0 ? "-" : "";
    uint64_t a = ns < 0 ? (uint64_t)(-(ns + 1)) + 1 : (uint64_t)ns;
    snprintf(buf, size, "%s%" PRIu64 ".%09" PRIu64, sign, a / 1000000000u, a % 1000000000u);
}
