/*
 * image.c - see image.h.  Both images are one allocation made at
 * creation, so publishing and reading allocate nothing.
 */
#include "image.h"

#include <pthread.h>
#include <stdlib.h>
#include <string.h>

struct mbs_image {
    pthread_mutex_t lock;
    const regmap *map;
    uint16_t *buf[2];
    int front;              /* index of the readers' image */
    int published;          /* a block is in the front image */
    uint64_t block;         /* the front image's block counter */
    uint32_t n_regs;
};

mbs_image *mbs_image_create(const regmap *map)
{
    mbs_image *img = calloc(1, sizeof *img);
    if (!img)
        return NULL;
    /* 2 x 65536 registers at most (regmap's limit): no overflow; + 1 so
     * that an empty map is no special case of calloc */
    img->buf[0] = calloc(2 * (size_t)map->n_regs + 1, sizeof(uint16_t));
    if (!img->buf[0] || pthread_mutex_init(&img->lock, NULL)) {
        free(img->buf[0]);
        free(img);
        return NULL;
    }
    img->buf[1] = img->buf[0] + map->n_regs;
    img->map = map;
    img->n_regs = map->n_regs;
    return img;
}

void mbs_image_destroy(mbs_image *img)
{
    if (!img)
        return;
    pthread_mutex_destroy(&img->lock);
    free(img->buf[0]);
    free(img);
}

/* Only the writer changes `front`, so reading it here without the lock is
 * reading its own write. */
void mbs_image_publish(mbs_image *img, const fkfd_snapshot *snap)
{
    regmap_encode(img->map, snap, img->buf[!img->front], img->n_regs);
    pthread_mutex_lock(&img->lock);
    img->front = !img->front;
    img->block = snap->block;
    img->published = 1;
    pthread_mutex_unlock(&img->lock);
}

int mbs_image_read(mbs_image *img, uint32_t addr, uint32_t count, uint16_t *out,
                   uint64_t *block)
{
    uint32_t inside = 0;
    if (addr < img->n_regs)
        inside = img->n_regs - addr < count ? img->n_regs - addr : count;

    pthread_mutex_lock(&img->lock);
    if (!img->published) {
        pthread_mutex_unlock(&img->lock);
        return MBS_IMAGE_BUSY;
    }
    if (inside)
        memcpy(out, img->buf[img->front] + addr, (size_t)inside * sizeof *out);
    *block = img->block;
    pthread_mutex_unlock(&img->lock);
    if (inside < count)
        memset(out + inside, 0, (size_t)(count - inside) * sizeof *out);
    return 0;
}

uint32_t mbs_image_regs(const mbs_image *img)
{
    return img->n_regs;
}

size_t mbs_image_memory(uint32_t n_regs)
{
    /* what mbs_image_create allocates */
    return sizeof(mbs_image) + (2 * (size_t)n_regs + 1) * sizeof(uint16_t);
}
