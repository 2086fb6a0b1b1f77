/*
 * image.h - the Modbus server's register image: the register map (regmap.h)
 * of the latest published block, double-buffered.
 *
 * The register image is the server's, not the snapshot's: the snapshot
 * stays neutral (no output's encoding in it), and the server keeps the
 * encoded registers it serves.  The writer (the estimator thread) encodes
 * each block into the back image with no lock held, as nobody else
 * touches it, then swaps the two under a short lock.  Readers copy a
 * range out of the front image holding that lock, so one read returns
 * one block's registers, never a mix, and a swap waits at most for one
 * copy of 125 registers.
 */
#ifndef FKFD_MBS_IMAGE_H
#define FKFD_MBS_IMAGE_H

#include "regmap.h"
#include "snapshot.h"

#include <stddef.h>
#include <stdint.h>

typedef struct mbs_image mbs_image;

/* mbs_image_read's answer before the first block is published. */
#define MBS_IMAGE_BUSY (-1)

/* An image of map->n_regs registers, encoded through map, which must
 * outlive it.  NULL: out of memory. */
mbs_image *mbs_image_create(const regmap *map);
void mbs_image_destroy(mbs_image *img);
/* Writer, one thread only: encode snap into the back image and make it the
 * current block. */
void mbs_image_publish(mbs_image *img, const fkfd_snapshot *snap);
/* Readers, any thread: copy registers [addr, addr + count) of the current
 * block into out and its block counter into *block; 0, or MBS_IMAGE_BUSY
 * (out and *block untouched) before the first block.  Callers check the
 * range against the map; registers outside the image still read as zeros
 * rather than past the array. */
int mbs_image_read(mbs_image *img, uint32_t addr, uint32_t count, uint16_t *out,
                   uint64_t *block);
/* Registers in the image (the map's size). */
uint32_t mbs_image_regs(const mbs_image *img);
/* Bytes one image of n_regs registers holds (for --check). */
size_t mbs_image_memory(uint32_t n_regs);

#endif
