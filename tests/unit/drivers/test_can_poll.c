/*
 * test_can_poll.c - the real CAN driver (bus_can) against real vcan
 * interfaces.  This host's kernel has no SocketCAN
 * (../shared/design/platform-facts.md), so the binary re-executes itself
 * through tests/vcan/vcan-run (natively in private namespaces where vcan exists, else inside user-mode Linux):
 * never skipped.  Frames come from a CAN_RAW socket of the test; the
 * interface is taken down and up, deleted and re-created with ip(8).
 * Every wait is bounded.
 */
#include "drvsink.h"
#include "unit.h"

#include "can/can.h"
#include "config.h"
#include "testplant.h"

#include <errno.h>
#include <linux/can.h>
#include <linux/can/error.h>
#include <linux/can/raw.h>
#include <math.h>
#include <net/if.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#define IFACE "vcan0"

/* the last sample of sensor, waiting up to ms for one; 0 if none came */
static int wait_sample(uint32_t sensor, int ms, fkfd_sample *out)
{
    for (int t = 0; t <= ms; t += 5) {
        int found = 0;
        pthread_mutex_lock(&ds_sink.lock);
        for (uint32_t i = 0; i < ds_sink.n; i++)
            if (ds_sink.s[i].sensor == sensor) {
                *out = ds_sink.s[i];
                found = 1;
            }
        pthread_mutex_unlock(&ds_sink.lock);
        if (found)
            return 1;
        ds_sleep_ms(5);
    }
    return 0;
}

static uint32_t sink_n(void)
{
    pthread_mutex_lock(&ds_sink.lock);
    uint32_t n = ds_sink.n;
    pthread_mutex_unlock(&ds_sink.lock);
    return n;
}

/* ---- the driver under test, in its own thread ---- */

static fkfd_config *cfg;
static const fkfd_bus *bus;
static void *inst;
static atomic_int stop_flag;
static atomic_int done;
static pthread_t th;

static void *drv_main(void *p)
{
    (void)p;
    bus->run(inst, &stop_flag);
    atomic_store(&done, 1);
    return NULL;
}

static link_stats counters(void)
{
    link_stats c;
    bus->counters(inst, &c);
    return c;
}

/* wait until field of the counters reaches want */
#define WAIT_COUNTER(field, want, ms)                                                              \
    do {                                                                                           \
        int t_;                                                                                    \
        for (t_ = 0; t_ < (ms) && counters().field < (want); t_ += 5)                              \
            ds_sleep_ms(5);                                                                        \
    } while (0)

static const char conf[] =
    "block_period = 0.1;\n"
    "states = ( { name = \"x\"; } );\n"
    "links = ( { name = \"c\"; type = \"can\"; interface = \"" IFACE "\"; fd = true;\n"
    "            reconnect_max = 0.1; } );\n"
    "sensors = (\n"
    "  { name = \"A\"; link = \"c\"; can_id = 0x100; start_bit = 0; length = 16;\n"
    "    scale = 0.01; sigma = 1.0; measures = { x = 1.0; }; reference = true; },\n"
    "  { name = \"B\"; link = \"c\"; can_id = 0x100; start_bit = 23; length = 16;\n"
    "    byte_order = \"motorola\"; signed = true; scale = 0.1; offset = -10.0;\n"
    "    sigma = 1.0; measures = { x = 1.0; }; bias = 1.0; },\n"
    "  { name = \"C\"; link = \"c\"; can_id = 0x1ABCDEF; extended = true; start_bit = 0;\n"
    "    length = 32; signed = true; sigma = 1.0; measures = { x = 1.0; }; bias = 1.0; },\n"
    "  { name = \"D\"; link = \"c\"; can_id = 0x200; start_bit = 480; length = 32;\n"
    "    sigma = 1.0; measures = { x = 1.0; }; bias = 1.0; },\n"
    "  { name = \"E\"; link = \"c\"; can_id = 0x300; start_bit = 8; length = 16;\n"
    "    mux = { start_bit = 0; length = 8; value = 1; };\n"
    "    sigma = 1.0; measures = { x = 1.0; }; bias = 1.0; }\n"
    ");\n";

enum { S_A, S_B, S_C, S_D, S_E };

/* ---- the peer ---- */

static int tx = -1;

static int tx_open(void)
{
    int one = 1;
    if (tx >= 0)
        close(tx);
    tx = socket(PF_CAN, SOCK_RAW | SOCK_CLOEXEC, CAN_RAW);
    struct sockaddr_can a = {.can_family = AF_CAN, .can_ifindex = (int)if_nametoindex(IFACE)};
    if (tx < 0 || !a.can_ifindex ||
        setsockopt(tx, SOL_CAN_RAW, CAN_RAW_FD_FRAMES, &one, sizeof one) < 0 ||
        bind(tx, (struct sockaddr *)&a, sizeof a) < 0) {
        perror("tx socket");
        return -1;
    }
    return 0;
}

static int send_frame(canid_t id, const uint8_t *data, uint8_t len, int fd)
{
    struct canfd_frame f;
    memset(&f, 0, sizeof f);
    f.can_id = id;
    f.len = len;
    memcpy(f.data, data, len);
    ssize_t n = write(tx, &f, fd ? CANFD_MTU : CAN_MTU);
    if (n < 0)
        perror("send");
    return n == (ssize_t)(fd ? CANFD_MTU : CAN_MTU) ? 0 : -1;
}

static int sh(const char *cmd)
{
    int rc = system(cmd);
    if (rc)
        printf("    %s: status %d\n", cmd, rc);
    return rc;
}

/* ---- cases ---- */

static void test_decodes_both_orders(void)
{
    const uint8_t d[8] = {0x10, 0x27, 0xFC, 0x18};
    fkfd_sample a, b;
    ds_reset(0);
    int64_t t0 = ds_mono_ns();
    CHECK(send_frame(0x100, d, 8, 0) == 0);
    CHECK(wait_sample(S_A, 1000, &a) && wait_sample(S_B, 1000, &b));
    int64_t t1 = ds_mono_ns();
    CHECK_CLOSE(a.value, 100.0, 1e-12);     /* 0x2710 * 0.01 */
    CHECK_CLOSE(b.value, -110.0, 1e-12);    /* 0xFC18 = -1000, * 0.1 - 10 */
    /* the kernel's stamp, on the monotonic clock: between send and receipt */
    CHECK(a.t_ns >= t0 - 1000000 && a.t_ns <= t1);
    CHECK(a.t_ns == b.t_ns);
}

static void test_extended_and_filter(void)
{
    const uint8_t d[8] = {0xFE, 0xFF, 0xFF, 0xFF};
    fkfd_sample c;
    ds_reset(0);
    uint64_t req = counters().requests;
    /* the same low 11 bits as a standard id, and an id nobody wants */
    CHECK(send_frame(0x1ABCDEF & CAN_SFF_MASK, d, 8, 0) == 0);
    CHECK(send_frame(0x123, d, 8, 0) == 0);
    CHECK(send_frame(0x1ABCDEF | CAN_EFF_FLAG, d, 8, 0) == 0);
    CHECK(wait_sample(S_C, 1000, &c));
    CHECK(c.value == -2.0);
    ds_sleep_ms(50);
    CHECK(sink_n() == 1);
    /* the kernel filter dropped the others: the driver never saw them */
    CHECK(counters().requests == req + 1);
}

static void test_fd_and_short_frame(void)
{
    uint8_t d[64];
    fkfd_sample s;
    memset(d, 0, sizeof d);
    d[60] = 0x78, d[61] = 0x56, d[62] = 0x34, d[63] = 0x12;
    ds_reset(0);
    uint64_t bad = counters().bad_data;
    CHECK(send_frame(0x200, d, 64, 1) == 0);
    CHECK(wait_sample(S_D, 1000, &s) && s.value == 305419896.0);
    /* a classic frame of that id cannot hold the signal */
    CHECK(send_frame(0x200, d, 8, 0) == 0);
    WAIT_COUNTER(bad_data, bad + 1, 1000);
    CHECK(counters().bad_data == bad + 1 && sink_n() == 1);
}

static void test_mux(void)
{
    const uint8_t m0[8] = {0x00, 0x34, 0x12}, m1[8] = {0x01, 0x34, 0x12};
    fkfd_sample s;
    ds_reset(0);
    CHECK(send_frame(0x300, m0, 8, 0) == 0);
    ds_sleep_ms(50);
    CHECK(sink_n() == 0);
    CHECK(send_frame(0x300, m1, 8, 0) == 0);
    CHECK(wait_sample(S_E, 1000, &s) && s.value == 0x1234);
}

static void test_error_frame(void)
{
    const uint8_t d[8] = {0};
    uint64_t ex = counters().exceptions;
    CHECK(send_frame(CAN_ERR_FLAG | CAN_ERR_BUSOFF, d, CAN_ERR_DLC, 0) == 0);
    WAIT_COUNTER(exceptions, ex + 1, 1000);
    CHECK(counters().exceptions == ex + 1);
    CHECK(counters().connected == 0);   /* bus-off: the link is not usable */
    const uint8_t ok[8] = {0x10, 0x27};
    fkfd_sample a;
    ds_reset(0);
    CHECK(send_frame(0x100, ok, 8, 0) == 0);
    CHECK(wait_sample(S_A, 1000, &a));
    CHECK(counters().connected == 1);
}

/* Every change of the controller's state is in the journal, however soon
 * after the last: the restart 4 s after a bus-off was swallowed by the
 * one rate limiter of all error frames (10 s), so the journal showed the
 * bus going off and never coming back (issue 10).  The same error frame
 * again changes nothing and is rate-limited. */
static void test_state_changes_logged(void)
{
    uint8_t d[8] = {0};
    uint64_t ex = counters().exceptions;
    CHECK(ds_log_begin() == 0);
    CHECK(send_frame(CAN_ERR_FLAG | CAN_ERR_BUSOFF, d, CAN_ERR_DLC, 0) == 0);
    WAIT_COUNTER(exceptions, ex + 1, 1000);
    CHECK(counters().connected == 0);
    CHECK(send_frame(CAN_ERR_FLAG | CAN_ERR_RESTARTED, d, CAN_ERR_DLC, 0) == 0);
    WAIT_COUNTER(exceptions, ex + 2, 1000);
    CHECK(counters().connected == 1);
    d[1] = CAN_ERR_CRTL_TX_PASSIVE;
    CHECK(send_frame(CAN_ERR_FLAG | CAN_ERR_CRTL, d, CAN_ERR_DLC, 0) == 0);
    d[1] = CAN_ERR_CRTL_RX_OVERFLOW;
    for (int i = 0; i < 3; i++)
        CHECK(send_frame(CAN_ERR_FLAG | CAN_ERR_CRTL, d, CAN_ERR_DLC, 0) == 0);
    d[1] = CAN_ERR_CRTL_ACTIVE;
    CHECK(send_frame(CAN_ERR_FLAG | CAN_ERR_CRTL, d, CAN_ERR_DLC, 0) == 0);
    WAIT_COUNTER(exceptions, ex + 7, 1000);
    const char *log = ds_log_end();
    CHECK(counters().exceptions == ex + 7 && counters().connected == 1);
    CHECK(ds_count(log, "can c: bus-off (error-active for ") == 1);
    CHECK(ds_count(log, "can c: restarted, error-active (bus-off for ") == 1);
    CHECK(ds_count(log, "can c: error-passive (error-active for ") == 1);
    CHECK(ds_count(log, "can c: error-active (error-passive for ") == 1);
    /* three overflows: one line at most (none if the limiter's last line
     * is under 10 s old) */
    CHECK(ds_count(log, "controller 0x01") <= 1);
    CHECK(ds_count(log, "can c: ") <= 5);
}

static void recovers(uint64_t reconnects)
{
    const uint8_t d[8] = {0x10, 0x27};
    fkfd_sample a;
    WAIT_COUNTER(reconnects, reconnects, 3000);
    CHECK(counters().reconnects == reconnects && counters().connected == 1);
    CHECK(tx_open() == 0);
    ds_reset(0);
    CHECK(send_frame(0x100, d, 8, 0) == 0);
    CHECK(wait_sample(S_A, 1000, &a) && a.value == 100.0);
}

static void test_down_up(void)
{
    uint64_t r = counters().reconnects;
    CHECK(sh("ip link set " IFACE " down") == 0);
    for (int t = 0; t < 1000 && counters().connected; t += 5)
        ds_sleep_ms(5);
    CHECK(counters().connected == 0);
    ds_sleep_ms(200);      /* a few failed attempts while it is down */
    CHECK(counters().reconnects == r);
    CHECK(sh("ip link set " IFACE " up") == 0);
    recovers(r + 1);
}

static void test_delete_recreate(void)
{
    uint64_t r = counters().reconnects;
    CHECK(sh("ip link del " IFACE) == 0);
    for (int t = 0; t < 1000 && counters().connected; t += 5)
        ds_sleep_ms(5);
    CHECK(counters().connected == 0);
    ds_sleep_ms(200);
    CHECK(sh("ip link add dev " IFACE " type vcan && ip link set " IFACE " mtu 72 up") == 0);
    recovers(r + 1);
}

static void test_stop(void)
{
    int64_t t0 = ds_mono_ns();
    atomic_store(&stop_flag, 1);
    while (!atomic_load(&done) && ds_mono_ns() - t0 < 2000000000LL)
        ds_sleep_ms(1);
    int64_t took = ds_mono_ns() - t0;
    CHECK(atomic_load(&done));
    pthread_join(th, NULL);
    printf("    stopped in %.1f ms\n", (double)took / 1e6);
    CHECK(took < 200000000LL);
}

int main(int argc, char **argv)
{
    (void)argc;
    if (!getenv("FKFD_IN_VCAN")) {
        /* no SocketCAN here (or not for us): run again with vcan up */
        char self[4096];
        ssize_t n = readlink("/proc/self/exe", self, sizeof self - 1);
        if (n <= 0) {
            perror("readlink /proc/self/exe");
            return 1;
        }
        self[n] = 0;
        char *args[] = {"tests/vcan/vcan-run", "--ifaces", IFACE, "--fd", "--",
                        "env", "FKFD_IN_VCAN=1", self, NULL};
        execv(args[0], args);
        perror("execv tests/vcan/vcan-run");
        printf("test_can_poll: 0 passed, 1 failed\n");
        return 1;
    }
    (void)argv;
    char err[CFG_ERROR_MAX];
    /* the plant through the real parser; its sensors A..E are 0..4 */
    cfg = tp_load("%s", conf);
    if (!cfg) {
        printf("test_can_poll: 0 passed, 1 failed\n");
        return 1;
    }
    /* the link's driver, made as the daemon makes it */
    bus = tp_bus(cfg, 0);
    inst = bus == &bus_can ? tp_link_init(cfg, 0, (fkfd_sink){ds_add, NULL}, err, sizeof err)
                           : NULL;
    if (!inst || tx_open() || pthread_create(&th, NULL, drv_main, NULL)) {
        printf("    set-up: %s\n", inst ? "socket or thread" : bus == &bus_can ? err : "not CAN");
        printf("test_can_poll: 0 passed, 1 failed\n");
        return 1;
    }
    WAIT_COUNTER(connected, 1, 2000);
    UNIT_RUN(test_decodes_both_orders);
    UNIT_RUN(test_extended_and_filter);
    UNIT_RUN(test_fd_and_short_frame);
    UNIT_RUN(test_mux);
    UNIT_RUN(test_error_frame);
    UNIT_RUN(test_state_changes_logged);
    UNIT_RUN(test_down_up);
    UNIT_RUN(test_delete_recreate);
    UNIT_RUN(test_stop);
    if (!atomic_load(&done)) {
        atomic_store(&stop_flag, 1);
        pthread_join(th, NULL);
    }
    bus->fini(inst);
    close(tx);
    return unit_summary("test_can_poll");
}
