/*
 * lcmlog.c - see lcmlog.h.
 *
 * An event is MAGIC (4 bytes), event number (8), timestamp (8, us),
 * channel length (4), data length (4), the channel, the data; all
 * big-endian.  It is read here, not with lcm_eventlog_read_next_event:
 * that one allocates datalen + 1 bytes in an int (0x7fffffff wraps, the
 * allocation fails, fread writes through NULL) and silently skips
 * garbage to the next sync word.  Each samples_t is checked here as well
 * before the generated decoder sees it: that decoder trusts its input (a
 * negative or huge count, a string length of 0 or one that is not
 * NUL-terminated would make it read or write out of bounds).
 */
#include "lcmlog.h"
#include "csv/csvio.h" /* csv_format_time */
#include "lcm/lcm_config.h"

#include "estimator.h"
#include "fkf_samples_t.h"
#include "log.h"

#include <errno.h>
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

enum { HEAD = 28, CHANNEL_MAX = 999, WARN_MAX = 10 };

struct ll_reader {
    const fkfd_config *cfg;
    const char *path;
    FILE *f;
    int own;                    /* f opened by ll_open */
    int64_t size;               /* of the file */
    int64_t off;                /* where the next event starts */
    int64_t period_ns;          /* the configuration's block period */
    int64_t data_max;           /* largest samples_t of one block */
    uint8_t *data;              /* the current event's, data_max bytes */
    fkf_samples_t msg;          /* the current event's, decoded */
    int have_msg;
    int32_t next;               /* its next sample */
    uint64_t ordinal;           /* events seen, also damaged ones */
    uint64_t event;             /* the current samples_t's ordinal */
    int64_t event_off;          /* and its byte offset */
    int64_t last_num;           /* the last header's event number; -1: none */
    int unsure;                 /* the current event not followed by a sync word */
    int64_t last_block;
    int64_t last_t;             /* the last sample's time */
    ll_counts c;
};

static const uint8_t SYNC[4] = {0xED, 0xA1, 0xDA, 0x01};

int ll_is_log(const char *path)
{
    uint8_t head[4];
    FILE *f = fopen(path, "rb");
    if (!f)
        return 0;
    size_t got = fread(head, 1, sizeof head, f);
    fclose(f);
    return got == sizeof head && memcmp(head, SYNC, sizeof head) == 0;
}

ll_reader *ll_open_stream(FILE *f, const char *name, const fkfd_config *cfg, char *err,
                          size_t err_size)
{
    ll_reader *r = calloc(1, sizeof *r);
    if (!r) {
        snprintf(err, err_size, "%s: out of memory", name);
        return NULL;
    }
    r->cfg = cfg;
    r->path = name;
    r->f = f;
    r->c.first_block = -1;
    r->last_num = -1;
    r->last_t = INT64_MIN;
    r->period_ns = llround(cfg->block_period * 1e9);
    /* a block's samples: fingerprint, utime, block_index, n, then per
     * sample a time, a name of at most CFG_NAME_MAX - 1 characters with
     * its length and NUL, a value */
    r->data_max = 28 + (int64_t)est_block_capacity(cfg) * (8 + 4 + CFG_NAME_MAX + 8);
    if (fseeko(f, 0, SEEK_END) != 0 || (r->size = ftello(f)) < 0 || fseeko(f, 0, SEEK_SET) != 0) {
        snprintf(err, err_size, "%s: cannot read: not a regular file (%s)", name,
                 strerror(errno));
        free(r);
        return NULL;
    }
    r->data = malloc((size_t)r->data_max);
    if (!r->data) {
        snprintf(err, err_size, "%s: out of memory", name);
        free(r);
        return NULL;
    }
    return r;
}

ll_reader *ll_open(const char *path, const fkfd_config *cfg, char *err, size_t err_size)
{
    FILE *f = fopen(path, "rb");
    if (!f) {
        snprintf(err, err_size, "%s: cannot read: %s", path, strerror(errno));
        return NULL;
    }
    ll_reader *r = ll_open_stream(f, path, cfg, err, err_size);
    if (!r) {
        fclose(f);
        return NULL;
    }
    r->own = 1;
    return r;
}

void ll_close(ll_reader *r)
{
    if (!r)
        return;
    if (r->have_msg)
        fkf_samples_t_decode_cleanup(&r->msg);
    if (r->own)
        fclose(r->f);
    free(r->data);
    free(r);
}

void ll_counts_get(const ll_reader *r, ll_counts *out)
{
    *out = r->c;
}

void ll_where(const ll_reader *r, char *buf, size_t size)
{
    snprintf(buf, size, "%s: event %" PRIu64, r->path, r->event);
}

static uint32_t be32(const uint8_t *p)
{
    return (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3];
}

static int64_t be64(const uint8_t *p)
{
    return (int64_t)((uint64_t)be32(p) << 32 | be32(p + 4));
}

/* Walks an encoded fkf.samples_t in the field order of lcm/fkf.lcm
 * (fingerprint, utime, block_index, n, t_ns[n], sensor[n], value[n]):
 * every length within the data, every string NUL-terminated, nothing
 * left over.  0, or -1 with the reason. */
static int check_samples(const uint8_t *d, int64_t len, char *why, size_t why_size)
{
    const int64_t hash = __fkf_samples_t_get_hash();
    uint8_t want[8];
    for (int i = 0; i < 8; i++)
        want[i] = (uint8_t)((uint64_t)hash >> (56 - 8 * i));
    if (len < 28 || memcmp(d, want, 8) != 0) {
        snprintf(why, why_size, "not an fkf.samples_t of this lcm/fkf.lcm (fingerprint)");
        return -1;
    }
    int64_t n = (int32_t)be32(d + 24), pos = 28;
    /* each sample takes at least 8 + 5 + 8 bytes */
    if (n < 0 || n > (len - pos) / 21) {
        snprintf(why, why_size, "sample count %" PRId64 " does not fit its %" PRId64 " bytes", n,
                 len);
        return -1;
    }
    pos += 8 * n;
    for (int64_t i = 0; i < n; i++) {
        if (len - pos < 4) {
            snprintf(why, why_size, "sensor name %" PRId64 " cut off", i);
            return -1;
        }
        int64_t sl = (int32_t)be32(d + pos);
        pos += 4;
        if (sl < 1 || sl > len - pos || d[pos + sl - 1] != 0) {
            snprintf(why, why_size, "sensor name %" PRId64 " malformed", i);
            return -1;
        }
        pos += sl;
    }
    if (len - pos != 8 * n) {
        snprintf(why, why_size, "%" PRId64 " bytes where %" PRId64 " values belong", len - pos,
                 n);
        return -1;
    }
    return 0;
}

/* A name from the log made safe for a one-line message. */
static const char *quote(const char *s, char *buf, size_t size)
{
    size_t o = 0;
    for (; *s && o + 4 < size; s++)
        buf[o++] = (*s >= 0x20 && *s < 0x7f) ? *s : '?';
    if (*s)
        buf[o++] = '.', buf[o++] = '.', buf[o++] = '.';
    buf[o] = 0;
    return buf;
}

/* n bytes at offset at, all of them: 0, or -1 (the file ends first). */
static int read_at(ll_reader *r, int64_t at, void *buf, size_t n)
{
    if (at < 0 || at > r->size || (int64_t)n > r->size - at)
        return -1;
    if (fseeko(r->f, (off_t)at, SEEK_SET) != 0)
        return -1;
    return fread(buf, 1, n, r->f) == n ? 0 : -1;
}

/* The offset of the next sync word after at, or -1: none in the file. */
static int64_t find_sync(ll_reader *r, int64_t at)
{
    if (at >= r->size || fseeko(r->f, (off_t)at, SEEK_SET) != 0)
        return -1;
    uint32_t w = 0;
    int ch;
    for (int64_t pos = at; (ch = getc(r->f)) != EOF; pos++) {
        w = w << 8 | (uint32_t)ch;
        if (pos - at >= 3 && w == 0xEDA1DA01u)
            return pos - 3;
    }
    return -1;
}

/* The event at r->off has a damaged header (why): say so, go on at the
 * next sync word.  0, or 1 when none follows (the end). */
static int skip_damaged(ll_reader *r, const char *why)
{
    const int64_t at = r->off, next = find_sync(r, at + 1);
    const int64_t end = next < 0 ? r->size : next;
    r->c.damaged++;
    r->c.skipped_bytes += (uint64_t)(end - at);
    if (r->c.damaged <= WARN_MAX) {
        if (next >= 0)
            pr_warning("%s: event %" PRIu64 " at byte offset %" PRId64 ": %s; skipped %" PRId64
                       " bytes to the next sync word at byte offset %" PRId64 "%s",
                       r->path, r->ordinal, at, why, end - at, next,
                       r->c.damaged == WARN_MAX ? " (further ones are only counted)" : "");
        else
            pr_warning("%s: event %" PRIu64 " at byte offset %" PRId64 ": %s; no sync word "
                       "after it: the last %" PRId64 " bytes skipped%s",
                       r->path, r->ordinal, at, why, end - at,
                       r->c.damaged == WARN_MAX ? " (further ones are only counted)" : "");
    }
    r->ordinal++;
    r->off = end;
    r->last_num = -1; /* the next event's number is not compared with a lost one */
    return next < 0;
}

/* Checks the header at r->off: 0 and the event's channel and data
 * length, 1 at the end of the file, 2 when it is damaged (skipped). */
static int read_header(ll_reader *r, char *channel, int32_t *datalen)
{
    uint8_t h[HEAD];
    char why[128];
    const int64_t left = r->size - r->off;
    if (left == 0)
        return 1;
    if (read_at(r, r->off, h, left < HEAD ? (size_t)left : HEAD) != 0)
        return 1;
    if (memcmp(h, SYNC, left < 4 ? (size_t)left : 4) != 0) {
        snprintf(why, sizeof why, "no sync word (0x%08" PRIx32 ")",
                 left < 4 ? 0 : be32(h));
        return skip_damaged(r, why) ? 1 : 2;
    }
    if (left < HEAD) {
        /* a sync word, then the end: the logger stopped while writing */
        r->c.truncated = 1;
        return 1;
    }
    const int64_t n = be64(h + 4), ts = be64(h + 12);
    const int32_t cl = (int32_t)be32(h + 20), dl = (int32_t)be32(h + 24);
    why[0] = 0;
    if (n < 0)
        snprintf(why, sizeof why, "event number %" PRId64 " negative", n);
    else if (ts < 0)
        snprintf(why, sizeof why, "timestamp %" PRId64 " negative", ts);
    else if (cl < 1 || cl > CHANNEL_MAX)
        snprintf(why, sizeof why, "channel length %" PRId32 " not in 1..%d", cl, CHANNEL_MAX);
    else if (dl < 0 || dl > LL_EVENT_MAX)
        snprintf(why, sizeof why, "data length %" PRId32 " not in 0..%d", dl, LL_EVENT_MAX);
    else if ((int64_t)cl + dl > left - HEAD)
        snprintf(why, sizeof why,
                 "channel and data length %" PRId32 " + %" PRId32 " beyond the end of the file "
                 "(%" PRId64 " bytes left)",
                 cl, dl, left - HEAD);
    if (!why[0] && read_at(r, r->off + HEAD, channel, (size_t)cl) != 0)
        snprintf(why, sizeof why, "channel unreadable");
    if (!why[0]) {
        channel[cl] = 0;
        for (int32_t i = 0; i < cl && !why[0]; i++)
            if (channel[i] <= ' ' || channel[i] > '~')
                snprintf(why, sizeof why, "channel name not printable");
    }
    /* the next event, or the end, right after it (or the start of one:
     * a logger stopped while writing it).  If not, and a sync word lies
     * inside the event, its length is wrong; if none does, either its
     * length or the next header is damaged: unsure (the payload, if it
     * is decoded, tells) */
    const int64_t end = r->off + HEAD + cl + dl;
    r->unsure = 0;
    if (!why[0] && end < r->size) {
        uint8_t s[4];
        const size_t m = r->size - end < 4 ? (size_t)(r->size - end) : 4;
        if (read_at(r, end, s, m) != 0 || memcmp(s, SYNC, m) != 0) {
            const int64_t next = find_sync(r, r->off + 1);
            if (next >= 0 && next < end)
                snprintf(why, sizeof why, "no sync word after its %" PRId32 " data bytes", dl);
            else
                r->unsure = 1;
        }
    }
    if (why[0]) {
        /* a data length past the end and no sync word after: the logger
         * stopped in the middle of it */
        if ((int64_t)cl + dl > left - HEAD && cl >= 1 && cl <= CHANNEL_MAX && dl >= 0 &&
            find_sync(r, r->off + 1) < 0) {
            r->c.truncated = 1;
            return 1;
        }
        return skip_damaged(r, why) ? 1 : 2;
    }
    if (r->last_num >= 0 && n != r->last_num + 1 && n != 0) {
        /* the data is intact (lengths and sync words agree): a number
         * out of sequence is said, not a reason to drop the event; 0 is
         * a log appended to (file://...?mode=a) */
        r->c.renumbered++;
        if (r->c.renumbered <= WARN_MAX)
            pr_warning("%s: event %" PRIu64 " at byte offset %" PRId64 ": event number %" PRId64
                       " after %" PRId64 " (events lost or renumbered?)",
                       r->path, r->ordinal, r->off, n, r->last_num);
    }
    r->last_num = n;
    *datalen = dl;
    return 0;
}

/* The samples' times: in their block (floor(t / period) == block_index,
 * as the assembler put them there) and in order.  0, or -1 with why. */
static int check_times(ll_reader *r, char *why, size_t why_size)
{
    const int64_t k = r->msg.block_index, T = r->period_ns;
    if (k < 0 || k > INT64_MAX / T - 2) {
        snprintf(why, why_size, "block %" PRId64 " not on fkfd's time axis", k);
        return -1;
    }
    int64_t prev = r->last_t;
    char a[32], b[32], c[32];
    for (int32_t i = 0; i < r->msg.n; i++) {
        const int64_t t = r->msg.t_ns[i];
        csv_format_time(a, sizeof a, t);
        if (t < k * T || t >= (k + 1) * T) {
            csv_format_time(b, sizeof b, k * T);
            csv_format_time(c, sizeof c, (k + 1) * T);
            snprintf(why, why_size,
                     "sample %" PRId32 " at %s s is not in block %" PRId64
                     " ([%s, %s) s): a damaged event, or a log of another block_period",
                     i, a, k, b, c);
            return -1;
        }
        if (t < prev) {
            csv_format_time(b, sizeof b, prev);
            snprintf(why, why_size, "sample %" PRId32 " at %s s before the one at %s s", i, a, b);
            return -1;
        }
        prev = t;
    }
    return 0;
}

/* Reads events until the next samples_t on the samples channel: 1, 0 at
 * the end of the log, -1 with err. */
static int next_event(ll_reader *r, char *err, size_t err_size)
{
    const char *channel = lcm_config_of(r->cfg)->samples_channel;
    char why[256], ch[CHANNEL_MAX + 1];
    for (;;) {
        int32_t dl;
        int h = read_header(r, ch, &dl);
        if (h == 1)
            return 0;
        if (h == 2)
            continue;
        const int64_t at = r->off;
        const uint64_t ordinal = r->ordinal++;
        r->off += HEAD + (int64_t)strlen(ch) + dl;
        r->c.events++;
        if (strcmp(ch, channel) != 0) {
            r->c.ignored++;
            continue;
        }
        why[0] = 0;
        if (dl > r->data_max)
            snprintf(why, sizeof why,
                     "%" PRId32 " bytes, more than a block's samples take (%" PRId64 ")", dl,
                     r->data_max);
        else if (read_at(r, at + HEAD + (int64_t)strlen(ch), r->data, (size_t)dl) != 0)
            snprintf(why, sizeof why, "cannot read its data");
        else if (check_samples(r->data, dl, why, sizeof why) == 0 &&
                 fkf_samples_t_decode(r->data, 0, dl, &r->msg) != dl)
            snprintf(why, sizeof why, "does not decode");
        else if (!why[0])
            r->have_msg = 1;
        if (!why[0] && r->unsure && check_times(r, why, sizeof why) != 0) {
            fkf_samples_t_decode_cleanup(&r->msg);
            r->have_msg = 0;
        }
        if (why[0] && r->unsure) {
            /* no sync word after it and not a samples_t: its lengths
             * were wrong, not its payload */
            char why2[sizeof why + 64];
            snprintf(why2, sizeof why2, "no sync word after its %" PRId32 " data bytes, and they "
                     "are no good (%s)", dl, why);
            r->off = at;
            r->ordinal = ordinal;
            r->c.events--;
            if (skip_damaged(r, why2))
                return 0;
            continue;
        }
        if (why[0]) {
            snprintf(err, err_size, "%s: event %" PRIu64 " at byte offset %" PRId64 " on %s: %s",
                     r->path, ordinal, at, channel, why);
            return -1;
        }
        r->next = 0;
        r->event = ordinal;
        r->event_off = at;
        const int64_t k = r->msg.block_index;
        if (r->c.sample_events == 0) {
            r->c.first_block = k;
        } else if (k <= r->last_block) {
            snprintf(err, err_size,
                     "%s: event %" PRIu64 " at byte offset %" PRId64 ": block %" PRId64
                     " after block %" PRId64
                     " (two fkfd runs in one log? replay one run at a time)",
                     r->path, ordinal, at, k, r->last_block);
            return -1;
        } else {
            r->c.missing_blocks += (uint64_t)(k - r->last_block - 1);
        }
        if (check_times(r, why, sizeof why) != 0) {
            snprintf(err, err_size, "%s: event %" PRIu64 " at byte offset %" PRId64 " on %s: %s",
                     r->path, ordinal, at, channel, why);
            return -1;
        }
        if (r->msg.n > 0)
            r->last_t = r->msg.t_ns[r->msg.n - 1];
        r->last_block = k;
        r->c.sample_events++;
        return 1;
    }
}

int ll_next(ll_reader *r, fkfd_sample *s, char *err, size_t err_size)
{
    char q[48];
    for (;;) {
        if (r->have_msg && r->next < r->msg.n) {
            const char *name = r->msg.sensor[r->next];
            int idx = config_sensor_index(r->cfg, name);
            if (idx < 0) {
                snprintf(err, err_size,
                         "%s: event %" PRIu64 " at byte offset %" PRId64 ": unknown sensor \"%s\"",
                         r->path, r->event, r->event_off, quote(name, q, sizeof q));
                return -1;
            }
            s->t_ns = r->msg.t_ns[r->next];
            s->sensor = (uint32_t)idx;
            s->pad = 0;
            s->value = r->msg.value[r->next];
            r->next++;
            r->c.samples++;
            return 1;
        }
        if (r->have_msg) {
            fkf_samples_t_decode_cleanup(&r->msg);
            r->have_msg = 0;
        }
        int rc = next_event(r, err, err_size);
        if (rc <= 0)
            return rc;
    }
}
