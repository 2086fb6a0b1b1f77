/*
 * lcm_config.c - the lcm group of the configuration: its keys, and what
 * its table cannot say: which LCM URLs fkfd accepts, and channel names.
 *
 * The policy: fkfd never sends beyond this host unless the user asks for
 * it in the URL.  Accepted:
 *
 *   udpm://[ADDR[:PORT]][?ttl=N][&recv_buf_size=B]
 *       ADDR an IPv4 multicast address (LCM's default 239.255.76.67:7667
 *       when empty).  ttl 0..255; absent means 0, as in LCM itself.
 *       ttl = 0 keeps every packet on this host; a ttl > 0 is the user's
 *       explicit choice and accepted, with a warning (it crosses routers).
 *   file://PATH?mode=w|a
 *       writes an LCM log directly, no network at all.  Without a mode
 *       LCM opens the file for reading and every publish fails.  mode=w:
 *       a new log per start, and liblcm would truncate an existing one
 *       (fopen "wb"); fkfd renames that aside first (src/app/rotate.h),
 *       so that a restart never destroys a recording.  mode=a appends
 *       (liblcm "ab"): readable by lcm-logplayer and the replay's
 *       reader (the event numbers restart at 0 where a run begins), but
 *       the replay takes one run at a time, so mode=w is what to replay.
 *   memq://
 *       in-process only (tests).
 *
 * Everything else is refused: tcpq:// and mpudpm:// (they reach other
 * hosts or ports with their own rules), options LCM would ignore with a
 * warning, and an empty URL, with which LCM would take LCM_DEFAULT_URL
 * from the environment and with it a ttl nobody wrote in this file.
 */
#include "lcm_config.h"

#include <arpa/inet.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* A decimal number in [lo, hi], nothing else: "" and "+1" are refused. */
static int parse_uint(const char *s, long lo, long hi, long *out)
{
    long v = 0;
    if (!*s)
        return -1;
    for (; *s; s++) {
        if (*s < '0' || *s > '9')
            return -1;
        v = v * 10 + (*s - '0');
        if (v > hi)
            return -1;
    }
    if (v < lo)
        return -1;
    *out = v;
    return 0;
}

static int check_udpm(cfg_ctx *ctx, const config_setting_t *s, char *target, char *opts,
                      int enabled)
{
    char q[48];
    long v, ttl = 0;
    char *colon = strchr(target, ':');
    if (colon) {
        *colon = 0;
        if (!*target)
            return cfg_fail(ctx, s, "lcm.url", "udpm port without an address (udpm://ADDR:PORT)");
        if (parse_uint(colon + 1, 1, 65535, &v))
            return cfg_fail(ctx, s, "lcm.url", "udpm port must be 1..65535 (got \"%s\")",
                            quote_text(colon + 1, q, sizeof q));
    }
    if (*target) {
        struct in_addr a;
        if (inet_pton(AF_INET, target, &a) != 1 || (ntohl(a.s_addr) >> 28) != 0xe)
            return cfg_fail(ctx, s, "lcm.url",
                            "udpm address must be an IPv4 multicast address, 224.0.0.0 to "
                            "239.255.255.255 (got \"%s\")",
                            quote_text(target, q, sizeof q));
    }
    for (char *o = opts; o && *o;) {
        char *next = strchr(o, '&');
        if (next)
            *next++ = 0;
        char *eq = strchr(o, '=');
        const char *val = eq ? eq + 1 : "";
        if (eq)
            *eq = 0;
        if (strcmp(o, "ttl") == 0) {
            if (parse_uint(val, 0, 255, &ttl))
                return cfg_fail(ctx, s, "lcm.url", "udpm ttl must be 0..255 (got \"%s\")",
                                quote_text(val, q, sizeof q));
        } else if (strcmp(o, "recv_buf_size") == 0) {
            if (parse_uint(val, 1, 1L << 30, &v))
                return cfg_fail(ctx, s, "lcm.url",
                                "udpm recv_buf_size must be 1..1073741824 bytes (got \"%s\")",
                                quote_text(val, q, sizeof q));
        } else {
            return cfg_fail(ctx, s, "lcm.url", "unknown udpm option \"%s\" (ttl, recv_buf_size)",
                            quote_text(o, q, sizeof q));
        }
        o = next;
    }
    if (ttl > 0 && enabled)
        cfg_warn(ctx, cfg_file_of(ctx, s), s ? cfg_line(s) : 0, "lcm.url",
                 "ttl=%ld: LCM messages leave this host for the network (ttl=0 keeps them on "
                 "it)",
                 ttl);
    return 0;
}

static int check_file(cfg_ctx *ctx, const config_setting_t *s, const char *target, char *opts)
{
    char q[48];
    int mode = 0;
    if (!*target)
        return cfg_fail(ctx, s, "lcm.url",
                        "file:// needs a path, e.g. file:///var/log/fkfd.lcmlog?mode=w");
    for (char *o = opts; o && *o;) {
        char *next = strchr(o, '&');
        if (next)
            *next++ = 0;
        if (strcmp(o, "mode=w") == 0 || strcmp(o, "mode=a") == 0)
            mode = 1;
        else
            return cfg_fail(ctx, s, "lcm.url", "unknown file option \"%s\" (mode=w or mode=a)",
                            quote_text(o, q, sizeof q));
        o = next;
    }
    if (!mode)
        return cfg_fail(ctx, s, "lcm.url",
                        "file:// needs ?mode=w or ?mode=a (without it LCM opens the log for "
                        "reading)");
    return 0;
}

/* An LCM channel: printable, no spaces (lcm-logger and lcm-spy show and
 * match channels as words). */
static int check_channel(cfg_ctx *ctx, const cfg_seen *seen, const char *key, const char *ch)
{
    char path[64];
    snprintf(path, sizeof path, "lcm.%s", key);
    for (const char *c = ch; *c; c++)
        if (*c <= ' ' || *c > '~')
            return cfg_fail(ctx, cfg_seen_key(seen, key), path,
                            "a channel name has printable characters and no spaces");
    return 0;
}

static int check_lcm(cfg_ctx *ctx, void *data, const cfg_seen *seen)
{
    const cfg_lcm *l = data;
    const config_setting_t *s = cfg_seen_key(seen, "url");
    char url[CFG_PATH_MAX], q[48];
    snprintf(url, sizeof url, "%s", l->url);

    char *sep = strstr(url, "://");
    if (!sep || sep == url)
        return cfg_fail(ctx, s, "lcm.url",
                        "expected PROVIDER://..., e.g. \"udpm://239.255.76.67:7667?ttl=0\" (got "
                        "\"%s\")",
                        quote_text(l->url, q, sizeof q));
    *sep = 0;
    char *target = sep + 3, *opts = strchr(target, '?');
    if (opts)
        *opts++ = 0;
    int rc;
    if (strcmp(url, "udpm") == 0)
        rc = check_udpm(ctx, s, target, opts, l->enabled);
    else if (strcmp(url, "file") == 0)
        rc = check_file(ctx, s, target, opts);
    else if (strcmp(url, "memq") == 0)
        rc = *target || opts ? cfg_fail(ctx, s, "lcm.url", "memq:// takes no address or options")
                             : 0;
    else
        rc = cfg_fail(ctx, s, "lcm.url",
                      "provider \"%s\" not accepted: udpm:// (ttl=0 stays on this host), "
                      "file://PATH?mode=w or memq://",
                      quote_text(url, q, sizeof q));
    if (rc)
        return rc;

    static const char *const keys[3] = {"estimate_channel", "health_channel", "samples_channel"};
    const char *ch[3] = {l->estimate_channel, l->health_channel, l->samples_channel};
    for (int i = 0; i < 3; i++) {
        if (check_channel(ctx, seen, keys[i], ch[i]))
            return -1;
        for (int j = 0; j < i; j++)
            if (strcmp(ch[i], ch[j]) == 0) {
                char path[64];
                snprintf(path, sizeof path, "lcm.%s", keys[i]);
                /* one type per channel: receivers pick the decoder by channel */
                return cfg_fail(ctx, cfg_seen_key(seen, keys[i]), path,
                                "same channel as lcm.%s (each message type needs its own)",
                                keys[j]);
            }
    }
    return 0;
}

/* channel names: check_channel says what they may hold */
#define CHANNEL "printable, no spaces, < " CK_STR(CFG_NAME_MAX) " chars, distinct"

static const cfg_key lcm_keys[] = {
    KEY_BOOL("enabled", false, 0, CK_AT(cfg_lcm, enabled),
             "publish every block's estimate and health (and samples) on LCM"),
    KEY_STRING("url", "udpm://239.255.76.67:7667?ttl=0", CK_NONEMPTY, CK_AT(cfg_lcm, url),
               "LCM provider URL; a udpm ttl > 0 (warned) sends beyond this host",
               .range_text = "udpm://, file://PATH?mode=w|a, memq://"),
    KEY_STRING("estimate_channel", "FKF_ESTIMATE", CK_NONEMPTY, CK_AT(cfg_lcm, estimate_channel),
               "channel of fkf.estimate_t, one per block", .range_text = CHANNEL),
    KEY_STRING("health_channel", "FKF_HEALTH", CK_NONEMPTY, CK_AT(cfg_lcm, health_channel),
               "channel of fkf.health_t (counters), one per block", .range_text = CHANNEL),
    KEY_STRING("samples_channel", "FKF_SAMPLES", CK_NONEMPTY, CK_AT(cfg_lcm, samples_channel),
               "channel of fkf.samples_t, the block's samples (what --replay reads from a log)",
               .range_text = CHANNEL),
    KEY_BOOL("publish_samples", false, 0, CK_AT(cfg_lcm, publish_samples),
             "also publish each block's samples on samples_channel"),
    KEY_INT("queue_blocks", 16, 1, 4096, 0, CK_AT(cfg_lcm, queue_blocks),
            "blocks the publisher may lag behind the estimator; more are dropped and counted"),
};

const cfg_section lcm_section = {
    .name = "lcm",
    .desc = "publishing on LCM (lcm-spy, lcm-logger)",
    .keys = CK_TABLE(lcm_keys),
    .size = sizeof(cfg_lcm),
    .check = check_lcm,
};

const cfg_lcm *lcm_config_of(const fkfd_config *cfg)
{
    return config_section(cfg, &lcm_section);
}

int lcm_file_target(const cfg_lcm *l, char *path, size_t size)
{
    static const char file[] = "file://";
    if (strncmp(l->url, file, sizeof file - 1) != 0)
        return LCM_FILE_NONE;
    const char *target = l->url + sizeof file - 1, *opts = strchr(target, '?');
    size_t n = opts ? (size_t)(opts - target) : strlen(target);
    snprintf(path, size, "%.*s", (int)n, target);
    /* check_file accepted one mode=w or mode=a (the last one counts, as
     * in liblcm) */
    const char *w = opts ? strstr(opts, "mode=w") : NULL, *a = opts ? strstr(opts, "mode=a") : NULL;
    return a && (!w || a > w) ? LCM_FILE_APPEND : LCM_FILE_NEW;
}
