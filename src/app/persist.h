/*
 * persist.h - the daemon's state file (engine/statefile.h): where it is,
 * what a start resumes from, and the saves.
 *
 * The core belongs to the estimator thread, so that thread captures the
 * image (a copy into a buffer made at start, every save_interval); the
 * main thread writes it (temporary file, fsync, rename, fsync of the
 * folder), so a slow disk never delays a block.  At stop and at a reload
 * the image is captured and written once more after the estimator thread
 * has ended.
 */
#ifndef FKFD_PERSIST_H
#define FKFD_PERSIST_H

#include "carry.h"
#include "config.h"
#include "estimator.h"

#include <stddef.h>
#include <stdint.h>

/* The state folder: state.directory, else the first of $STATE_DIRECTORY
 * (systemd's StateDirectory=), else NULL (nothing is kept). */
const char *persist_dir(const fkfd_config *cfg, char *buf, size_t size);

/* What a start resumes from: a state file image (read from DIR's newest
 * good file, or one kept in memory across a reload), parsed and planned
 * for cfg.  Logs one line saying what was found, refused or restored. */
typedef struct persist_resume {
    void *buf;                 /* the image's bytes */
    size_t len;
    sf_image img;
    carry plan;
    char from[CFG_PATH_MAX + 32];
    int have;                  /* plan is valid */
} persist_resume;

/* From DIR/fkfd.state, else DIR/fkfd.state.prev.  0 whether or not one
 * was usable (r->have says); a damaged or foreign file is refused with
 * one line and never used. */
void persist_resume_from_dir(persist_resume *r, const char *dir, const fkfd_config *cfg,
                             int64_t wall_now_ns);
/* From an image in memory (a reload); takes buf. */
void persist_resume_from_image(persist_resume *r, void *buf, size_t len, const char *what,
                               const fkfd_config *cfg, int64_t wall_now_ns);
/* The core refused the checkpoint: plan a carry-over instead. */
int persist_resume_without_checkpoint(persist_resume *r, const fkfd_config *cfg,
                                      int64_t wall_now_ns);
void persist_resume_free(persist_resume *r);

typedef struct persist persist;

/* Saves of e into dir every interval_s; NULL dir: none (a persist that
 * does nothing, so callers need no test). */
persist *persist_create(const char *dir, const estimator *e, double interval_s);
void persist_destroy(persist *p);
/* Estimator thread: capture an image if a save is due and the last one
 * has been written. */
void persist_tick(persist *p, const estimator *e, int64_t mono_now_ns, double drift_now,
                  int64_t wall_now_ns);
/* Main thread: write the captured image, if there is one. */
void persist_flush(persist *p);
/* After the estimator thread ended: capture now and write (if a folder
 * is set); the image stays in *image (malloc'd, *len bytes) when image
 * is not NULL, for a reload to resume from.  0, or -1 (logged). */
int persist_final(persist *p, const estimator *e, double drift_now, int64_t wall_now_ns,
                  void **image, size_t *len);

#endif
