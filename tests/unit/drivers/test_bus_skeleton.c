/*
 * test_bus_skeleton.c - a third bus plugs in through bus.h's table alone:
 * drivers/skeleton.c added to the buses of a schema is parsed (its keys,
 * its hooks, "key not valid" for the others' keys), listed by --keys,
 * described for --check, and its driver runs through the same hooks the
 * daemon calls.
 */
#include "skeleton.h"

#include "drvsink.h"
#include "unit.h"

#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const cfg_bus *buses[BUS_MAX + 1];
static cfg_schema schema = {buses, 0, NULL, 0};
static fkfd_config *cfg;
static char err[CFG_ERROR_MAX];

#define PLANT(link_extra, sensor_extra)                                                            \
    "states = ( { name = \"x\"; } );\n"                                                            \
    "links = ( { name = \"m\"; type = \"tcp\"; },\n"                                               \
    "          { name = \"k\"; type = \"skeleton\"; " link_extra " } );\n"                         \
    "sensors = ( { name = \"A\"; link = \"m\"; address = 0; sigma = 1.0;\n"                        \
    "              measures = { x = 1.0; }; reference = true; },\n"                                \
    "            { name = \"B\"; link = \"k\"; sigma = 1.0; measures = { x = 1.0; };\n"            \
    "              bias = 1.0; " sensor_extra " } );\n"

static int load(const char *text)
{
    err[0] = 0;
    return config_load_string(cfg, &schema, text, "t.conf", err, sizeof err);
}

static void test_parsed_with_its_hooks(void)
{
    int rc = load(PLANT("period = 0.5;", "value = 2.5; scale = 2.0;"));
    if (rc)
        printf("    %s\n", err);
    CHECK(rc == 0);
    const cfg_link *k = &cfg->links[1];
    CHECK(k->bus == &bus_skeleton.config && k->bus_type == 0);
    CHECK(skel_link_of(k)->period == 0.5 && k->reconnect_max == 10);
    const cfg_sensor *b = &cfg->sensors[1];
    CHECK(skel_sensor_of(b)->value == 2.5 && b->scale == 2.0);
    /* parse_sensor set the sample period: stale after three of them */
    CHECK(b->sample_period == 0.5 && b->stale_after == 1.5);
    /* defaults from its table */
    CHECK(load(PLANT("", "")) == 0);
    CHECK(skel_link_of(&cfg->links[1])->period == 1);
    CHECK(skel_sensor_of(&cfg->sensors[1])->value == 0);
}

static void test_keys_of_other_buses_refused(void)
{
    CHECK(load(PLANT("host = \"127.0.0.1\";", "")) == -1);
    CHECK(strcmp(err, "t.conf:3: links.k.host: key not valid for a skeleton link") == 0);
    CHECK(load(PLANT("", "address = 3;")) == -1);
    CHECK(strcmp(err, "t.conf:7: sensors.B.address: key not valid for a skeleton link") == 0);
    /* and its own keys are not valid on the other buses' links */
    CHECK(load("states = ( { name = \"x\"; } );\n"
               "links = ( { name = \"m\"; type = \"tcp\"; period = 1.0; } );\n") == -1);
    CHECK(strcmp(err, "t.conf:2: links.m.period: key not valid for a tcp link") == 0);
    CHECK(load("states = ( { name = \"x\"; } );\n"
               "links = ( { name = \"u\"; type = \"udp\"; } );\n") == -1);
    CHECK(strcmp(err, "t.conf:2: links.u.type: must be one of \"tcp\", \"rtu\", \"can\", "
                      "\"skeleton\" (got \"udp\")") == 0);
}

static void test_listed_and_described(void)
{
    char *text = NULL;
    size_t len = 0;
    FILE *f = open_memstream(&text, &len);
    CHECK(f);
    config_print_keys(f, &schema);
    fclose(f);
    CHECK(strstr(text, "links[].period ") && strstr(text, "sensors[].value "));
    CHECK(strstr(text, "tcp|rtu|can|skeleton"));
    CHECK(strstr(text, "or a skeleton bus (an example)"));
    free(text);

    CHECK(load(PLANT("period = 0.25;", "value = 7;")) == 0);
    f = open_memstream(&text, &len);
    CHECK(f);
    bus_skeleton.describe_link(f, &cfg->links[1]);
    fputc('|', f);
    bus_skeleton.describe_sensor(f, &cfg->sensors[1], &cfg->links[1]);
    fclose(f);
    CHECK(strcmp(text, "skeleton every 0.25 s|value 7") == 0);
    free(text);
}

/* the daemon's link thread: run() until stop */
typedef struct run_arg {
    void *inst;
    atomic_int stop;
} run_arg;

static void *link_thread(void *p)
{
    run_arg *a = p;
    bus_skeleton.run(a->inst, &a->stop);
    return NULL;
}

static void test_driver_hooks(void)
{
    CHECK(load(PLANT("period = 0.01;", "value = 3; offset = 1.0;")) == 0);
    const cfg_sensor *mine[1] = {&cfg->sensors[1]};
    ds_reset(0);
    static run_arg a;
    a.inst = bus_skeleton.init(&cfg->links[1], mine, 1, (fkfd_sink){ds_add, NULL}, err,
                               sizeof err);
    CHECK(a.inst);
    atomic_store(&a.stop, 0);
    pthread_t th;
    CHECK(pthread_create(&th, NULL, link_thread, &a) == 0);
    ds_sleep_ms(100);
    atomic_store(&a.stop, 1);
    pthread_join(th, NULL);
    link_stats st;
    bus_skeleton.counters(a.inst, &st);
    bus_skeleton.fini(a.inst);
    pthread_mutex_lock(&ds_sink.lock);
    uint32_t n = ds_sink.n;
    fkfd_sample first = ds_sink.s[0];
    pthread_mutex_unlock(&ds_sink.lock);
    CHECK(n >= 2 && st.samples == n && st.dropped == 0 && st.connected == 1);
    CHECK(first.sensor == 1 && first.value == 3 * 1.0 + 1.0);
}

int main(void)
{
    cfg = calloc(1, sizeof *cfg);
    if (!cfg)
        return 1;
    for (size_t i = 0; i < bus_count && i < BUS_MAX; i++)
        buses[schema.n_buses++] = &bus_table[i]->config;
    buses[schema.n_buses++] = &bus_skeleton.config;
    UNIT_RUN(test_parsed_with_its_hooks);
    UNIT_RUN(test_keys_of_other_buses_refused);
    UNIT_RUN(test_listed_and_described);
    UNIT_RUN(test_driver_hooks);
    free(cfg);
    return unit_summary("test_bus_skeleton");
}
