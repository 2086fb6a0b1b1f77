/*
 * lcmlog.c - see lcmlog.h.
 *
 * The log is read with liblcm's eventlog API; each samples_t is checked
 * here before the generated decoder sees it.  That decoder trusts its
 * input: a negative or huge count, a string length of 0 or one that is
 * not NUL-terminated would make it read or write out of bounds, and a log
 * is input like any other (a logger killed mid-write, a wrong file).
 */
#include "lcmlog.h"
#include "lcm/lcm_config.h"

#include "fkf_samples_t.h"

#include <errno.h>
#include <inttypes.h>
#include <lcm/eventlog.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

struct ll_reader {
    const fkfd_config *cfg;
    const char *path;
    lcm_eventlog_t *log;
    off_t size;
    fkf_samples_t msg;          /* the current event's, decoded */
    int have_msg;
    int32_t next;               /* its next sample */
    int64_t eventnum;
    int64_t last_block;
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

ll_reader *ll_open(const char *path, const fkfd_config *cfg, char *err, size_t err_size)
{
    struct stat st;
    ll_reader *r = calloc(1, sizeof *r);
    if (!r) {
        snprintf(err, err_size, "%s: out of memory", path);
        return NULL;
    }
    r->cfg = cfg;
    r->path = path;
    r->c.first_block = -1;
    r->log = lcm_eventlog_create(path, "r");
    if (!r->log || fstat(fileno(r->log->f), &st) != 0) {
        snprintf(err, err_size, "%s: cannot read: %s", path, strerror(errno));
        ll_close(r);
        return NULL;
    }
    r->size = st.st_size;
    return r;
}

void ll_close(ll_reader *r)
{
    if (!r)
        return;
    if (r->have_msg)
        fkf_samples_t_decode_cleanup(&r->msg);
    if (r->log)
        lcm_eventlog_destroy(r->log);
    free(r);
}

void ll_counts_get(const ll_reader *r, ll_counts *out)
{
    *out = r->c;
}

static uint32_t be32(const uint8_t *p)
{
    return (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3];
}

/* Walks an encoded fkf.samples_t in the field order of lcm/fkf.lcm
 * (fingerprint, utime, block_index, n, t_ns[n], sensor[n], value[n]):
 * every length within the data, every string NUL-terminated, nothing
 * left over.  0, or -1 with the reason. */
static int check_samples(const uint8_t *d, int32_t len, char *why, size_t why_size)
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
        snprintf(why, why_size, "sample count %" PRId64 " does not fit its %d bytes", n, len);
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

/* Reads events until the next samples_t on the samples channel: 1, 0 at
 * the end of the log, -1 with err. */
static int next_event(ll_reader *r, char *err, size_t err_size)
{
    const char *channel = lcm_config_of(r->cfg)->samples_channel;
    char why[128];
    for (;;) {
        off_t before = ftello(r->log->f);
        lcm_eventlog_event_t *ev = lcm_eventlog_read_next_event(r->log);
        if (!ev) {
            /* the library says "no event" for the end and for a cut one */
            if (before >= 0 && before < r->size)
                r->c.truncated = 1;
            return 0;
        }
        r->c.events++;
        if (strcmp(ev->channel, channel) != 0) {
            r->c.ignored++;
            lcm_eventlog_free_event(ev);
            continue;
        }
        int64_t num = ev->eventnum;
        why[0] = 0;
        if (check_samples(ev->data, ev->datalen, why, sizeof why) != 0 ||
            fkf_samples_t_decode(ev->data, 0, ev->datalen, &r->msg) != ev->datalen) {
            if (!why[0])
                snprintf(why, sizeof why, "does not decode");
            snprintf(err, err_size, "%s: event %" PRId64 " on %s: %s", r->path, num, channel, why);
            lcm_eventlog_free_event(ev);
            return -1;
        }
        lcm_eventlog_free_event(ev);
        r->have_msg = 1;
        r->next = 0;
        r->eventnum = num;
        const int64_t k = r->msg.block_index;
        if (r->c.sample_events == 0) {
            r->c.first_block = k;
        } else if (k <= r->last_block) {
            snprintf(err, err_size,
                     "%s: event %" PRId64 ": block %" PRId64 " after block %" PRId64
                     " (two fkfd runs in one log? replay one run at a time)",
                     r->path, num, k, r->last_block);
            return -1;
        } else {
            r->c.missing_blocks += (uint64_t)(k - r->last_block - 1);
        }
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
                snprintf(err, err_size, "%s: event %" PRId64 ": unknown sensor \"%s\"", r->path,
                         r->eventnum, quote(name, q, sizeof q));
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
