/*
 * cfg_common.c - common factors: calibration terms shared by several
 * sensors (a reference leg's offset in every transmitter on it, an
 * ambient-temperature sensitivity).  Each is one calibration column; its
 * members' rows carry it (terms.c).  What the key table cannot say is
 * here: the members and `times` name sensors and states, names are unique
 * across states, sensors and common factors (they share the output
 * columns), and a sensor that is not a reference needs some term, its own
 * or a common factor's.
 */
#include "cfg_ctx.h"

#include <stdio.h>
#include <string.h>

/* "common.leg.sensors.[1]" */
static void member_key(char *buf, size_t size, const char *path, int j)
{
    snprintf(buf, size, "%s.sensors.[%d]", path, j);
}

static int parse_members(cfg_ctx *ctx, const config_setting_t *list, const char *path,
                         uint32_t index)
{
    fkfd_config *cfg = ctx->cfg;
    cfg_common *cm = &cfg->common[index];
    char key[160], q[48], others[200];
    int n = config_setting_length(list);
    snprintf(key, sizeof key, "%s.sensors", path);
    if (n == 0)
        return cfg_fail(ctx, list, key, "empty: give at least one sensor");
    for (int j = 0; j < n; j++) {
        const config_setting_t *e = config_setting_get_elem(list, (unsigned)j);
        member_key(key, sizeof key, path, j);
        if (config_setting_type(e) != CONFIG_TYPE_STRING)
            return cfg_fail(ctx, e, key, "expected a sensor's name (a string), got %s",
                            cfg_type_name(config_setting_type(e)));
        const char *name = config_setting_get_string(e);
        int si = config_sensor_index(cfg, name);
        if (si < 0) {
            cfg_names(others, sizeof others, cfg->sensors[0].name, sizeof cfg->sensors[0],
                      cfg->n_sensors);
            return cfg_fail(ctx, e, key, "unknown sensor \"%s\" (sensors: %s)",
                            quote_text(name, q, sizeof q), others);
        }
        cfg_sensor *s = &cfg->sensors[si];
        if (s->reference)
            return cfg_fail(ctx, e, key,
                            "sensor %s is a reference (trusted, no calibration terms): it cannot "
                            "be a member",
                            s->name);
        if (s->n_common && s->common[s->n_common - 1] == index)
            return cfg_fail(ctx, e, key, "sensor %s twice in this group", s->name);
        if (s->n_common == CFG_SENSOR_COMMON_MAX)
            return cfg_fail(ctx, e, key, "sensor %s is in more than %d common factors", s->name,
                            CFG_SENSOR_COMMON_MAX);
        s->common[s->n_common++] = (uint16_t)index;
        cm->n_members++;
    }
    return 0;
}

/* times: a state (F = that state) or a sensor (F = its h s). */
static int parse_times(cfg_ctx *ctx, const cfg_seen *seen, const char *path, cfg_common *cm)
{
    fkfd_config *cfg = ctx->cfg;
    char key[160], q[48];
    cm->times_state = cm->times_sensor = -1;
    if (!cm->times[0])
        return 0;
    snprintf(key, sizeof key, "%s.times", path);
    cm->times_state = config_state_index(cfg, cm->times);
    cm->times_sensor = config_sensor_index(cfg, cm->times);
    const config_setting_t *m = cfg_seen_key(seen, "times");
    if (cm->times_state >= 0 && cm->times_sensor >= 0)
        return cfg_fail(ctx, m, key,
                        "\"%s\" is both a state and a sensor: rename one of them",
                        quote_text(cm->times, q, sizeof q));
    if (cm->times_state >= 0) {
        cm->g[cm->times_state] = 1;
        return 0;
    }
    if (cm->times_sensor >= 0) {
        memcpy(cm->g, cfg->sensors[cm->times_sensor].h, sizeof cm->g);
        return 0;
    }
    return cfg_fail(ctx, m, key, "unknown state or sensor \"%s\"",
                    quote_text(cm->times, q, sizeof q));
}

/* The name is a column of the outputs beside states and sensors. */
static int check_name(cfg_ctx *ctx, const cfg_seen *seen, const char *path, uint32_t index)
{
    const fkfd_config *cfg = ctx->cfg;
    const cfg_common *cm = &cfg->common[index];
    const config_setting_t *m = cfg_seen_key(seen, "name");
    char key[160];
    snprintf(key, sizeof key, "%s.name", path);
    int st = config_state_index(cfg, cm->name), se = config_sensor_index(cfg, cm->name);
    if (st >= 0)
        return cfg_fail(ctx, m, key, "%s is a state's name (line %d)", cm->name,
                        ctx->state_line[st]);
    if (se >= 0)
        return cfg_fail(ctx, m, key, "%s is a sensor's name (line %d)", cm->name,
                        cfg->sensors[se].line);
    for (uint32_t i = 0; i < index; i++)
        if (strcmp(cfg->common[i].name, cm->name) == 0)
            return cfg_fail(ctx, m, key, "duplicate name (first at line %d)",
                            cfg->common[i].line);
    return 0;
}

/* A sensor that is not a reference needs a term the filter can calibrate,
 * or it would only be trusted by accident. */
static int check_sensor_terms(cfg_ctx *ctx)
{
    const fkfd_config *cfg = ctx->cfg;
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        const cfg_sensor *s = &cfg->sensors[i];
        char path[96];
        if (s->reference || s->bias_sigma > 0 || s->drift_sigma > 0 || s->gain_sigma > 0 ||
            s->n_common)
            continue;
        snprintf(path, sizeof path, "sensors.%s", s->name);
        return cfg_fail(ctx, ctx->sensor_group[i], path,
                        "no calibration terms: give bias, drift or gain prior sigmas, make it a "
                        "member of a common factor, or reference = true");
    }
    return 0;
}

int cfg_parse_common(cfg_ctx *ctx, const config_setting_t *list)
{
    fkfd_config *cfg = ctx->cfg;
    char path[96], key[64];
    cfg_seen seen;
    int n = list ? config_setting_length(list) : 0;
    if (n > CFG_MAX_COMMON)
        return cfg_fail(ctx, list, "common", "too many common factors: %d (at most %d)", n,
                        CFG_MAX_COMMON);
    for (int i = 0; i < n; i++) {
        const config_setting_t *e = config_setting_get_elem(list, (unsigned)i);
        cfg_common *cm = &cfg->common[i];
        if (config_setting_type(e) != CONFIG_TYPE_GROUP) {
            snprintf(key, sizeof key, "common.[%d]", i);
            return cfg_fail(ctx, e, key, "expected a group { ... }, got %s",
                            cfg_type_name(config_setting_type(e)));
        }
        cfg_elem_path(e, "common", i, path, sizeof path);
        if (cfg_parse_group(ctx, e, path, &cfg_common_table, cm, &seen))
            return -1;
        cm->line = cfg_line(e);
        cm->col = -1;
        ctx->common_group[i] = e;
        if (cm->walk > 0 && cfg->window) {
            snprintf(key, sizeof key, "%.40s.walk", path);
            return cfg_fail(ctx, cfg_seen_key(&seen, "walk"), key,
                            "random-walk terms need calibration.window = 0 (a moving window "
                            "of %u blocks assumes every term constant): set calibration.window "
                            "= 0 and calibration.forgetting = 1 (or < 1 for extra fading "
                            "memory)",
                            (unsigned)cfg->window);
        }
        if (check_name(ctx, &seen, path, (uint32_t)i) ||
            parse_members(ctx, cfg_seen_key(&seen, "sensors"), path, (uint32_t)i) ||
            parse_times(ctx, &seen, path, cm))
            return -1;
        cfg->n_common = (uint32_t)i + 1;
    }
    return check_sensor_terms(ctx);
}
