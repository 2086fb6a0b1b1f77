/*
 * fkf_checkpoint.cpp - the complete filter state into a caller buffer and
 * back.  Format (native byte order; a checkpoint moves between runs on
 * one machine type, not across architectures):
 *
 *   magic "FKFCKPT\0" | u32 version | u32 header bytes | u64 model hash |
 *   u64 payload bytes | payload (the persistent range) | u64 FNV-1a of
 *   everything before it
 *
 * The model hash covers what the stored sums depend on (sizes, dynamics,
 * window or forgetting), so A, Q and the priors may be retuned between
 * runs without losing the calibration.
 */
#include "fkf_impl.hpp"

#include <cmath>
#include <cstring>

using namespace fkf_core;

namespace {

const char MAGIC[8] = {'F', 'K', 'F', 'C', 'K', 'P', 'T', '\0'};

struct CkptHeader {
    char magic[8];
    uint32_t version;
    uint32_t header_size;
    uint64_t model_hash;
    uint64_t payload_size;
};

size_t ckpt_size(const fkf_filter *f)
{
    return checkpoint_bytes(f->persist_size);
}

} // namespace

namespace fkf_core {
size_t checkpoint_bytes(size_t persist_size)
{
    return sizeof(CkptHeader) + persist_size + sizeof(uint64_t);
}

uint64_t fnv1a(const void *data, size_t len, uint64_t h)
{
    const unsigned char *p = static_cast<const unsigned char *>(data);
    for (size_t i = 0; i < len; i++) {
        h ^= p[i];
        h *= 1099511628211ULL;
    }
    return h;
}
} // namespace fkf_core

extern "C" {

size_t fkf_checkpoint_size(const fkf *f)
{
    return f ? ckpt_size(f) : 0;
}

int fkf_checkpoint(const fkf *f, void *buf, size_t size, size_t *written)
{
    if (!f || !buf)
        return FKF_EINVAL;
    const size_t need = ckpt_size(f);
    if (size < need)
        return FKF_EBUFFER;
    unsigned char *p = static_cast<unsigned char *>(buf);
    CkptHeader hdr;
    std::memcpy(hdr.magic, MAGIC, sizeof MAGIC);
    hdr.version = FKF_CHECKPOINT_VERSION;
    hdr.header_size = sizeof hdr;
    hdr.model_hash = f->model_hash;
    hdr.payload_size = f->persist_size;
    std::memcpy(p, &hdr, sizeof hdr);
    std::memcpy(p + sizeof hdr, f->persist, f->persist_size);
    uint64_t sum = fnv1a(p, sizeof hdr + f->persist_size, 1469598103934665603ULL);
    std::memcpy(p + sizeof hdr + f->persist_size, &sum, sizeof sum);
    if (written)
        *written = need;
    return FKF_OK;
}

/* A window ring's slots are safe to rebuild from: each slot's used rows
 * within max_rows and their terms' columns within m (form_info writes
 * there).  payload: the checkpoint's copy of the persistent range. */
static bool ring_restorable(const fkf *f, const unsigned char *payload)
{
    if (!f->window)
        return true;
    const unsigned char *rows = payload + (reinterpret_cast<const unsigned char *>(f->ring_rows) - f->persist);
    const unsigned char *cols = payload + (reinterpret_cast<const unsigned char *>(f->ring_col) - f->persist);
    const size_t RT = size_t(f->max_rows) * f->max_terms;
    for (uint32_t slot = 0; slot < f->window; slot++) {
        double r;
        std::memcpy(&r, rows + slot * sizeof r, sizeof r);
        if (!(r >= 0 && r <= f->max_rows) || r != std::floor(r))
            return false;
        for (size_t q = 0; q < size_t(r) * f->max_terms; q++) {
            uint32_t c;
            std::memcpy(&c, cols + (slot * RT + q) * sizeof c, sizeof c);
            if (c >= f->m)
                return false;
        }
    }
    return true;
}

int fkf_restore(fkf *f, const void *buf, size_t size)
{
    if (!f || !buf)
        return FKF_EINVAL;
    const unsigned char *p = static_cast<const unsigned char *>(buf);
    CkptHeader hdr;
    if (size < sizeof hdr + sizeof(uint64_t))
        return FKF_EFORMAT;
    std::memcpy(&hdr, p, sizeof hdr);
    if (std::memcmp(hdr.magic, MAGIC, sizeof MAGIC) != 0)
        return FKF_EFORMAT;
    if (hdr.version != FKF_CHECKPOINT_VERSION)
        return FKF_EVERSION;
    if (hdr.header_size != sizeof hdr)
        return FKF_EFORMAT;
    if (hdr.model_hash != f->model_hash || hdr.payload_size != f->persist_size)
        return FKF_EMODEL;
    if (size != ckpt_size(f))
        return FKF_EFORMAT;
    uint64_t sum;
    std::memcpy(&sum, p + sizeof hdr + f->persist_size, sizeof sum);
    if (sum != fnv1a(p, sizeof hdr + f->persist_size, 1469598103934665603ULL))
        return FKF_EFORMAT;
    /* Check what the filter would read before taking it. */
    const PersistHead *h = reinterpret_cast<const PersistHead *>(p + sizeof hdr);
    if ((f->window && (h->ring_head >= f->window || h->fresh_count >= f->window)) ||
        h->last_rows > f->max_rows || h->walked > 1 || (f->window && h->walked) ||
        h->cov_factor > 1 || (h->cov_factor && !cov_factor_form(f)) ||
        !readmit_restorable(f, p + sizeof hdr) || !ring_restorable(f, p + sizeof hdr))
        return FKF_EFORMAT;
    if (f->reopen) {
        /* pending reopens: variances (the buffer need not be aligned) */
        const unsigned char *rv =
            p + sizeof hdr + (reinterpret_cast<const unsigned char *>(f->reopen) - f->persist);
        for (uint32_t j = 0; j < f->m; j++) {
            double v;
            std::memcpy(&v, rv + j * sizeof v, sizeof v);
            if (!(v >= 0) || !(v <= FKF_MAX_MAGNITUDE * FKF_MAX_MAGNITUDE))
                return FKF_EFORMAT;
        }
    }
    std::memcpy(f->persist, p + sizeof hdr, f->persist_size);
    return FKF_OK;
}

} // extern "C"
