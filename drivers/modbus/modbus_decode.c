/* modbus_decode.c - see modbus_decode.h */
#include "modbus_decode.h"

#include "words.h"

#include <float.h>
#include <math.h>

void mbd_format_of(mbd_format *f, const cfg_sensor *s)
{
    f->type = mb_sensor_of(s)->type;
    f->order = mb_sensor_of(s)->word_order;
    f->scale = s->scale;
    f->offset = s->offset;
}

const char *mb_reg_type_name(enum mb_reg_type t)
{
    static const char *const names[] = {"uint16", "int16", "uint32", "int32", "float32"};
    return (unsigned)t < sizeof names / sizeof names[0] ? names[t] : "?";
}

unsigned mbd_reg_count(enum mb_reg_type type)
{
    switch (type) {
    case MB_UINT16:
    case MB_INT16:
        return 1;
    case MB_UINT32:
    case MB_INT32:
    case MB_FLOAT32:
        return 2;
    }
    return 0;
}

double mbd_raw(const uint16_t *regs, enum mb_reg_type type, enum word_order order)
{
    switch (type) {
    case MB_UINT16:
        return regs[0];
    case MB_INT16:
        return (int16_t)regs[0];
    case MB_UINT32:
        return words_get_u32(regs, order);
    case MB_INT32:
        return (int32_t)words_get_u32(regs, order);
    case MB_FLOAT32:
        return words_get_f32(regs, order);
    }
    return NAN;
}

double mbd_decode(const uint16_t *regs, const mbd_format *f)
{
    return mbd_raw(regs, f->type, f->order) * f->scale + f->offset;
}

/* round and clamp into [lo, hi]; NaN gives hi */
static double to_int_range(double raw, double lo, double hi, int *clamped)
{
    if (isnan(raw)) {
        *clamped = 1;
        return hi;
    }
    raw = round(raw);
    if (raw < lo) {
        *clamped = 1;
        return lo;
    }
    if (raw > hi) {
        *clamped = 1;
        return hi;
    }
    return raw;
}

int mbd_encode(uint16_t *regs, const mbd_format *f, double value)
{
    /* a zero scale would divide by zero; the config refuses it, and a raw
     * of 0 is as good an answer as any */
    double raw = f->scale != 0 ? (value - f->offset) / f->scale : 0;
    int clamped = 0;

    switch (f->type) {
    case MB_UINT16:
        regs[0] = (uint16_t)to_int_range(raw, 0, UINT16_MAX, &clamped);
        break;
    case MB_INT16:
        regs[0] = (uint16_t)(int16_t)to_int_range(raw, INT16_MIN, INT16_MAX, &clamped);
        break;
    case MB_UINT32:
        words_put_u32(regs, (uint32_t)to_int_range(raw, 0, UINT32_MAX, &clamped), f->order);
        break;
    case MB_INT32:
        words_put_u32(regs, (uint32_t)(int32_t)to_int_range(raw, INT32_MIN, INT32_MAX, &clamped),
                      f->order);
        break;
    case MB_FLOAT32:
        /* out of float's range the conversion is undefined in C: say inf */
        if (fabs(raw) > FLT_MAX) {
            clamped = 1;
            raw = copysign(INFINITY, raw);
        }
        words_put_f32(regs, (float)raw, f->order);
        break;
    }
    return clamped ? -1 : 0;
}
