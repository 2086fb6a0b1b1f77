/* statefile.c - see statefile.h */
#include "statefile.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

static const char MAGIC[8] = {'F', 'K', 'F', 'D', 'S', 'T', 'A', 'T'};

static uint64_t fnv1a(const void *data, size_t len, uint64_t h)
{
    const unsigned char *p = data;
    for (size_t i = 0; i < len; i++) {
        h ^= p[i];
        h *= 1099511628211ULL;
    }
    return h;
}

#define FNV_START 14695981039346656037ULL

static size_t body_size(uint32_t n, uint32_t k, size_t core_size)
{
    return sizeof(sf_header) + (size_t)n * sizeof(sf_state_rec) +
           (size_t)k * sizeof(sf_sensor_rec) + ((core_size + 7) & ~(size_t)7);
}

size_t sf_size(uint32_t n, uint32_t k, size_t core_size)
{
    return body_size(n, k, core_size) + sizeof(uint64_t);
}

static void point(void *buf, uint32_t n, uint32_t k, size_t core_size, sf_image *img)
{
    unsigned char *p = buf;
    img->h = (sf_header *)(void *)p;
    img->states = (sf_state_rec *)(void *)(p + sizeof(sf_header));
    img->sensors = (sf_sensor_rec *)(void *)(p + sizeof(sf_header) + n * sizeof(sf_state_rec));
    img->core = p + sizeof(sf_header) + n * sizeof(sf_state_rec) + k * sizeof(sf_sensor_rec);
    img->checksum = (uint64_t *)(void *)(p + body_size(n, k, core_size));
}

void sf_layout(void *buf, uint32_t n, uint32_t k, size_t core_size, sf_image *img)
{
    /* zeroed: padding and unused fields are part of the checksum */
    memset(buf, 0, sf_size(n, k, core_size));
    point(buf, n, k, core_size, img);
    img->h->header_size = sizeof(sf_header);
    img->h->total_size = sf_size(n, k, core_size);
    img->h->n_states = n;
    img->h->n_sensors = k;
    img->h->core_size = core_size;
}

void sf_seal(const sf_image *img)
{
    memcpy(img->h->magic, MAGIC, sizeof MAGIC);
    img->h->version = SF_VERSION;
    *img->checksum = fnv1a(img->h, (size_t)((unsigned char *)img->checksum -
                                            (unsigned char *)img->h), FNV_START);
}

int sf_parse(void *buf, size_t len, sf_image *img, char *err, size_t err_size)
{
    sf_header h;
    if (len < sizeof h) {
        snprintf(err, err_size, "truncated: %zu bytes, less than a header", len);
        return -1;
    }
    memcpy(&h, buf, sizeof h);
    if (memcmp(h.magic, MAGIC, sizeof MAGIC) != 0) {
        snprintf(err, err_size, "not an fkfd state file");
        return -1;
    }
    if (h.version != SF_VERSION || h.header_size != sizeof h) {
        snprintf(err, err_size, "format version %u, this fkfd reads %u", h.version,
                 (unsigned)SF_VERSION);
        return -1;
    }
    if (h.n_states > CFG_MAX_STATES || h.n_sensors > CFG_MAX_SENSORS ||
        h.core_size > (uint64_t)1 << 40) {
        snprintf(err, err_size, "sizes out of range (%u states, %u sensors, %llu core bytes)",
                 h.n_states, h.n_sensors, (unsigned long long)h.core_size);
        return -1;
    }
    const size_t want = sf_size(h.n_states, h.n_sensors, (size_t)h.core_size);
    if (h.total_size != want) {
        snprintf(err, err_size, "header says %llu bytes, its sizes give %zu",
                 (unsigned long long)h.total_size, want);
        return -1;
    }
    if (len != want) {
        snprintf(err, err_size, "%s: %zu of %zu bytes", len < want ? "truncated" : "too long",
                 len, want);
        return -1;
    }
    point(buf, h.n_states, h.n_sensors, (size_t)h.core_size, img);
    uint64_t sum;
    memcpy(&sum, img->checksum, sizeof sum);
    if (sum != fnv1a(buf, len - sizeof sum, FNV_START)) {
        snprintf(err, err_size, "checksum mismatch (the file is corrupted)");
        return -1;
    }
    if (!(h.block_period > 0) || h.drift_time != h.drift_time) {
        snprintf(err, err_size, "implausible block period or drift time");
        return -1;
    }
    for (uint32_t i = 0; i < h.n_states; i++)
        img->states[i].name[CFG_NAME_MAX - 1] = 0;
    for (uint32_t i = 0; i < h.n_sensors; i++)
        img->sensors[i].name[CFG_NAME_MAX - 1] = 0;
    return 0;
}

uint32_t sf_terms_of(const cfg_sensor *s)
{
    return (s->bias_col >= 0 ? SF_BIAS : 0) | (s->drift_col >= 0 ? SF_DRIFT : 0) |
           (s->gain_col >= 0 ? SF_GAIN : 0);
}

static uint64_t hash_str(const char *s, uint64_t h)
{
    return fnv1a(s, strlen(s) + 1, h);
}

static uint64_t hash_f64(double v, uint64_t h)
{
    return fnv1a(&v, sizeof v, h);
}

uint64_t sf_sensor_identity(const fkfd_config *cfg, const cfg_sensor *s)
{
    uint64_t h = hash_str(s->name, FNV_START);
    /* by state name: reordering the states does not make another sensor */
    for (uint32_t j = 0; j < cfg->n_states; j++)
        if (s->h[j] != 0) {
            h = hash_str(cfg->states[j].name, h);
            h = hash_f64(s->h[j], h);
        }
    uint32_t t = sf_terms_of(s);
    return fnv1a(&t, sizeof t, h);
}

uint64_t sf_model_fingerprint(const fkfd_config *cfg)
{
    uint64_t h = FNV_START;
    h = fnv1a(&cfg->n_states, sizeof cfg->n_states, h);
    for (uint32_t j = 0; j < cfg->n_states; j++)
        h = hash_str(cfg->states[j].name, h);
    h = fnv1a(cfg->A, sizeof(double) * cfg->n_states * cfg->n_states, h);
    h = fnv1a(&cfg->n_sensors, sizeof cfg->n_sensors, h);
    h = fnv1a(&cfg->n_cal, sizeof cfg->n_cal, h);
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        const cfg_sensor *s = &cfg->sensors[i];
        uint64_t id = sf_sensor_identity(cfg, s);
        int cols[3] = {s->bias_col, s->drift_col, s->gain_col};
        h = fnv1a(&id, sizeof id, h);
        h = fnv1a(cols, sizeof cols, h);
    }
    /* a common factor's members and what it multiplies are its model
     * (hashed only when there are any: a plant without keeps its print) */
    for (uint32_t j = 0; j < cfg->n_common; j++) {
        const cfg_common *cm = &cfg->common[j];
        h = hash_str(cm->name, h);
        h = fnv1a(&cm->col, sizeof cm->col, h);
        h = fnv1a(cm->g, sizeof(double) * cfg->n_states, h);
        for (uint32_t i = 0; i < cfg->n_sensors; i++)
            for (uint32_t a = 0; a < cfg->sensors[i].n_common; a++)
                if (cfg->sensors[i].common[a] == j)
                    h = fnv1a(&i, sizeof i, h);
    }
    h = fnv1a(&cfg->window, sizeof cfg->window, h);
    h = hash_f64(cfg->window ? 0 : cfg->forgetting, h);
    /* the core's misclosure rings (forgetting only) are in its checkpoint */
    if (cfg->readmit_blocks && !cfg->window)
        h = fnv1a(&cfg->readmit_blocks, sizeof cfg->readmit_blocks, h);
    return hash_f64(cfg->block_period, h);
}

static int fail(char *err, size_t err_size, const char *path, const char *what)
{
    snprintf(err, err_size, "%s: %s: %s", path, what, strerror(errno));
    return -1;
}

/* DIR/fkfd.state becomes DIR/fkfd.state.prev as well, with no moment in
 * which either name is missing: a hard link under a temporary name
 * renamed over .prev (a file system without hard links: a rename, and a
 * crash before the next one leaves only .prev, which the reader takes). */
static int keep_as_previous(const char *cur, const char *prev, char *err, size_t err_size)
{
    char link_tmp[CFG_PATH_MAX + 40];
    snprintf(link_tmp, sizeof link_tmp, "%s.tmp", prev);
    unlink(link_tmp);
    if (link(cur, link_tmp) == 0) {
        if (rename(link_tmp, prev) == 0)
            return 0;
        unlink(link_tmp);
        return fail(err, err_size, prev, "cannot replace");
    }
    if (errno == ENOENT)
        return 0;
    if (rename(cur, prev) == 0 || errno == ENOENT)
        return 0;
    return fail(err, err_size, cur, "cannot keep as the previous");
}

int sf_write(const char *dir, const void *buf, size_t len, int keep_current, char *err,
             size_t err_size)
{
    char tmp[CFG_PATH_MAX + 32], cur[CFG_PATH_MAX + 32], prev[CFG_PATH_MAX + 32];
    snprintf(tmp, sizeof tmp, "%s/%s.tmp", dir, SF_NAME);
    snprintf(cur, sizeof cur, "%s/%s", dir, SF_NAME);
    snprintf(prev, sizeof prev, "%s/%s", dir, SF_PREV_NAME);
    int fd = open(tmp, O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
    if (fd < 0)
        return fail(err, err_size, tmp, "cannot create");
    const unsigned char *p = buf;
    for (size_t done = 0; done < len;) {
        ssize_t n = write(fd, p + done, len - done);
        if (n < 0 && errno == EINTR)
            continue;
        if (n <= 0) {
            int e = n < 0 ? errno : ENOSPC;
            close(fd);
            unlink(tmp);
            errno = e;
            return fail(err, err_size, tmp, "cannot write");
        }
        done += (size_t)n;
    }
    /* the data on disk before the name points at it */
    if (fsync(fd) != 0) {
        int e = errno;
        close(fd);
        unlink(tmp);
        errno = e;
        return fail(err, err_size, tmp, "cannot sync");
    }
    if (close(fd) != 0) {
        unlink(tmp);
        return fail(err, err_size, tmp, "cannot close");
    }
    /* the newest good one becomes the previous; one that is not good
     * (damaged, refused at start) is replaced and .prev, the last good
     * one, stays */
    if (keep_current && keep_as_previous(cur, prev, err, err_size) != 0) {
        unlink(tmp);
        return -1;
    }
    if (rename(tmp, cur) != 0) {
        unlink(tmp);
        return fail(err, err_size, cur, "cannot rename into place");
    }
    int dfd = open(dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (dfd < 0)
        return fail(err, err_size, dir, "cannot open to sync");
    int rc = fsync(dfd);
    close(dfd);
    return rc == 0 ? 0 : fail(err, err_size, dir, "cannot sync");
}

int sf_read(const char *path, size_t max, void **out, size_t *len, char *err, size_t err_size)
{
    *out = NULL;
    *len = 0;
    int fd = open(path, O_RDONLY | O_CLOEXEC);
    if (fd < 0)
        return fail(err, err_size, path, "cannot open");
    struct stat st;
    if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
        close(fd);
        snprintf(err, err_size, "%s: not a regular file", path);
        return -1;
    }
    if ((uint64_t)st.st_size > max) {
        close(fd);
        snprintf(err, err_size, "%s: %lld bytes, more than a state file can be (%zu)", path,
                 (long long)st.st_size, max);
        return -1;
    }
    size_t size = (size_t)st.st_size;
    unsigned char *buf = malloc(size ? size : 1);
    if (!buf) {
        close(fd);
        snprintf(err, err_size, "%s: out of memory", path);
        return -1;
    }
    size_t done = 0;
    while (done < size) {
        ssize_t n = read(fd, buf + done, size - done);
        if (n < 0 && errno == EINTR)
            continue;
        if (n <= 0)
            break;
        done += (size_t)n;
    }
    close(fd);
    *out = buf;
    *len = done;
    return 0;
}
