/* modbus_plan.c - see modbus_plan.h */
#include "modbus_plan.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* qsort has no context argument: sort keys carry what they need */
typedef struct plan_key {
    uint8_t unit_id, function;
    uint16_t address;
    uint32_t sensor;
} plan_key;

static int key_cmp(const void *a, const void *b)
{
    const plan_key *x = a, *y = b;
    if (x->unit_id != y->unit_id) return x->unit_id < y->unit_id ? -1 : 1;
    if (x->function != y->function) return x->function < y->function ? -1 : 1;
    if (x->address != y->address) return x->address < y->address ? -1 : 1;
    /* ties by config order, so that a plan never depends on qsort */
    if (x->sensor != y->sensor) return x->sensor < y->sensor ? -1 : 1;
    return 0;
}

void mb_plan_free(mb_plan *plan)
{
    free(plan->requests);
    free(plan->items);
    memset(plan, 0, sizeof *plan);
}

static int check_sensor(const cfg_sensor *cs, char *err, size_t err_size)
{
    const mb_sensor_cfg *s = mb_sensor_of(cs);
    unsigned n = mbd_reg_count(s->type);
    if (s->function != 3 && s->function != 4) {
        snprintf(err, err_size, "sensor %s: function %u is not 3 or 4", cs->name,
                 (unsigned)s->function);
        return -1;
    }
    if (n == 0) {
        snprintf(err, err_size, "sensor %s: unknown register type %d", cs->name, (int)s->type);
        return -1;
    }
    if ((uint32_t)s->address + n > 65536u) {
        snprintf(err, err_size, "sensor %s: registers %u..%u pass 65535", cs->name,
                 (unsigned)s->address, (unsigned)s->address + n - 1);
        return -1;
    }
    return 0;
}

int mb_plan_build(mb_plan *plan, const cfg_link *link, const cfg_sensor *const *sensors,
                  uint32_t n, char *err, size_t err_size)
{
    const uint32_t max_gap = mb_link_of(link)->max_gap;
    plan_key *keys = NULL;

    memset(plan, 0, sizeof *plan);
    if (n == 0) return 0;

    keys = calloc(n, sizeof *keys);
    /* at worst one request per sensor */
    plan->requests = calloc(n, sizeof *plan->requests);
    plan->items = calloc(n, sizeof *plan->items);
    if (!keys || !plan->requests || !plan->items) {
        snprintf(err, err_size, "out of memory planning %u sensors", (unsigned)n);
        goto fail;
    }

    for (uint32_t i = 0; i < n; i++) {
        const mb_sensor_cfg *s = mb_sensor_of(sensors[i]);
        if (check_sensor(sensors[i], err, err_size) < 0) goto fail;
        keys[i].unit_id = s->unit_id;
        keys[i].function = s->function;
        keys[i].address = s->address;
        keys[i].sensor = i;
    }
    qsort(keys, n, sizeof *keys, key_cmp);

    mb_request *r = NULL;
    uint32_t end = 0; /* one past the last register r covers */
    for (uint32_t k = 0; k < n; k++) {
        const cfg_sensor *cs = sensors[keys[k].sensor];
        const mb_sensor_cfg *s = mb_sensor_of(cs);
        uint32_t a = s->address, e = a + mbd_reg_count(s->type);
        /* sorted by address, so a >= r->address; overlapping sensors
         * (a < end) always fit in the same read */
        int fits = r && r->unit_id == s->unit_id && r->function == s->function &&
                   (a <= end || a - end <= max_gap) &&
                   (e > end ? e : end) - r->address <= MB_MAX_READ;
        if (!fits) {
            r = &plan->requests[plan->n_requests++];
            r->unit_id = s->unit_id;
            r->function = s->function;
            r->address = (uint16_t)a;
            r->first = plan->n_items;
            r->n_items = 0;
            end = a;
        }
        if (e > end) end = e;
        r->count = (uint16_t)(end - r->address);

        mb_item *it = &plan->items[plan->n_items++];
        it->sensor = cs->index;
        it->offset = (uint16_t)(a - r->address);
        mbd_format_of(&it->format, cs);
        r->n_items++;
    }
    free(keys);
    return 0;

fail:
    free(keys);
    mb_plan_free(plan);
    return -1;
}
