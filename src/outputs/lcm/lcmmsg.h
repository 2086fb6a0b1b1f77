/*
 * lcmmsg.h - the LCM messages of lcm/fkf.lcm filled from a block: its
 * snapshot, its samples and the daemon's counters.  The messages' arrays
 * are allocated once, sized by the configuration, so filling one
 * allocates nothing; the publisher (lcmpub.h) encodes what is filled here.
 */
#ifndef FKFD_LCMMSG_H
#define FKFD_LCMMSG_H

#include "config.h"
#include "sample.h"
#include "snapshot.h"
#include "stats.h"

#include "fkf_estimate_t.h"
#include "fkf_health_t.h"
#include "fkf_samples_t.h"

#include <stddef.h>
#include <stdint.h>

/* What fkf.health_t reports beside the snapshot, copied when the block is
 * sent (the late-sample count comes from the snapshot itself).  Neutral
 * counters only (stats.h): the app copies the drivers' and the server's
 * in, so LCM knows no bus and no Modbus server. */
typedef struct lm_stats {
    uint32_t n_links;
    link_stats link[CFG_MAX_LINKS];
    uint64_t queue_drops[CFG_MAX_LINKS]; /* samples the link's queue refused */
    uint64_t overflow;                   /* block loop (its refused blocks: the snapshot's) */
    int have_server;                     /* 0: the Modbus server is off */
    server_stats server;
    uint64_t lcm_published, lcm_send_errors, lcm_missed_blocks;
} lm_stats;

typedef struct lm_msgs {
    fkf_estimate_t est;
    fkf_health_t health;
    fkf_samples_t samples;
    uint32_t max_samples;
    /* the copies of the configured names the messages point to */
    char (*names)[CFG_NAME_MAX];
    double *cov;           /* n x n, what est.state_cov's rows point into */
    size_t max_encoded;    /* bytes of the largest message these can encode to */
} lm_msgs;

/* Arrays for cfg's states, sensors and links and max_samples samples.
 * 0, or -1 (out of memory; m is then freed). */
int lm_init(lm_msgs *m, const fkfd_config *cfg, uint32_t max_samples);
void lm_free(lm_msgs *m);
/* Bytes lm_init takes for cfg (for --check). */
size_t lm_memory(const fkfd_config *cfg, uint32_t max_samples);

/* utime is snap->wall_time in microseconds (0 in replay). */
void lm_fill_estimate(lm_msgs *m, const fkfd_snapshot *snap);
void lm_fill_health(lm_msgs *m, const fkfd_snapshot *snap, const lm_stats *st);
/* At most max_samples are taken; a sensor index outside the
 * configuration is named "?" rather than read past the names. */
void lm_fill_samples(lm_msgs *m, const fkfd_snapshot *snap, const fkfd_sample *s, uint32_t n);

#endif
