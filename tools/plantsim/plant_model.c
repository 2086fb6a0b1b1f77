/*
 * plant_model.c - the truth, one 10 ms tick at a time.
 *
 *   state_j(t)  = mean + rate t + amplitude sin(2 pi t / period) + walk_j(t)
 *   true_i(t)   = (1 + gain) h_i' state(t) + bias + drift t
 *   reading_i   = true_i + noise sd N(0,1) [+ or - spike_size, with
 *                 probability spike_prob] ; the failure value while failing
 *                 (or, failing with "spike", + or - its value with its
 *                 probability per tick)
 *   served_i    = what the registers decode to (quantised, clamped)
 *
 * t is the model's own time, tick * 10 ms: every tick draws the same
 * random numbers in the same order whatever happens (a failure, a late
 * tick), so one seed gives one noise sequence per tick.
 */
#include "plant.h"

#include <errno.h>
#include <math.h>
#include <string.h>
#include <time.h>

#define PLANT_DT ((double)PLANT_TICK_NS / 1e9)

/* xoshiro256** seeded by splitmix64: small, fast, and the same on every
 * machine, unlike rand() */
static uint64_t splitmix64(uint64_t *x)
{
    uint64_t z = (*x += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

static uint64_t rotl(uint64_t x, int k)
{
    return (x << k) | (x >> (64 - k));
}

static uint64_t next_u64(uint64_t *s)
{
    uint64_t r = rotl(s[1] * 5, 7) * 9, t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = rotl(s[3], 45);
    return r;
}

/* uniform in (0, 1] */
static double uniform_of(uint64_t *rng)
{
    return (double)((next_u64(rng) >> 11) + 1) * 0x1.0p-53;
}

static double uniform(plant *p)
{
    return uniform_of(p->rng);
}

/* Box-Muller, always two uniforms per draw */
static double normal(plant *p)
{
    double u = uniform(p), v = uniform(p);
    return sqrt(-2.0 * log(u)) * cos(2.0 * M_PI * v);
}

void plant_seed(plant *p, uint64_t seed)
{
    uint64_t x = seed;
    for (int i = 0; i < 4; i++) p->rng[i] = splitmix64(&x);
    for (int i = 0; i < 4; i++) p->fail_rng[i] = splitmix64(&x);
}

double plant_time(const plant *p)
{
    return (double)(clock_mono_ns() - p->t0_ns) / 1e9;
}

/* the model's time of the values now held */
static double model_time(const plant *p)
{
    return p->tick ? (double)(p->tick - 1) * PLANT_DT : 0.0;
}

void plant_step(plant *p)
{
    const fkfd_config *cfg = p->cfg;
    double t = (double)p->tick * PLANT_DT;

    for (uint32_t j = 0; j < cfg->n_states; j++) {
        plant_state *s = &p->states[j];
        double n = normal(p);
        if (p->tick > 0) s->walk += s->walk_sd * sqrt(PLANT_DT) * n;
        s->value = s->mean + s->rate * t + s->amplitude * sin(2.0 * M_PI * t / s->period) +
                   s->walk;
    }
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        const cfg_sensor *c = &cfg->sensors[i];
        plant_sensor *s = &p->sensors[i];
        double hs = 0;
        for (uint32_t j = 0; j < cfg->n_states; j++) hs += c->h[j] * p->states[j].value;
        int failing = s->fail != PLANT_FAIL_NONE && t >= s->fail_start &&
                      t < s->fail_start + s->fail_duration;
        /* a step is the sensor's calibration moving: part of the truth */
        s->step = failing && s->fail == PLANT_FAIL_STEP ? s->fail_value : 0;
        s->true_value = (1.0 + s->gain) * hs + s->bias + s->step + s->drift * t;

        double n = normal(p), u = uniform(p), sign = uniform(p);
        double r = s->true_value + s->noise_sd * n;
        if (u <= s->spike_prob) r += sign < 0.5 ? -s->spike_size : s->spike_size;

        /* stuck at what the device showed last */
        if (failing && !s->failing) s->stuck = p->tick ? s->served : r;
        s->failing = failing;
        if (failing) {
            switch (s->fail) {
            case PLANT_FAIL_STUCK: r = s->stuck; break;
            case PLANT_FAIL_NAN: r = NAN; break;
            case PLANT_FAIL_VALUE: r = s->fail_value; break;
            case PLANT_FAIL_SPIKE:
                /* its own draws: a spike does not shift the others' noise */
                if (uniform_of(p->fail_rng) <= s->fail_prob)
                    r += uniform_of(p->fail_rng) < 0.5 ? -s->fail_value : s->fail_value;
                break;
            case PLANT_FAIL_STEP: /* in true_value already */
            case PLANT_FAIL_NONE: break;
            }
        }
        s->reading = r;
        mbd_encode(s->regs, &s->format, r);
        s->served = mbd_decode(s->regs, &s->format);
    }
    p->tick++;
}

static void put(modbus_mapping_t *m, int holding, uint16_t addr, const uint16_t *regs,
                unsigned n)
{
    uint16_t *tab = holding ? m->tab_registers : m->tab_input_registers;
    int start = holding ? m->start_registers : m->start_input_registers;
    memcpy(tab + (addr - start), regs, n * sizeof *regs);
}

void plant_publish(plant *p)
{
    const fkfd_config *cfg = p->cfg;
    for (uint32_t k = 0; k < cfg->n_links; k++) {
        plant_link *l = &p->links[k];
        pthread_mutex_lock(&l->lock);
        for (uint32_t i = 0; i < cfg->n_sensors; i++) {
            const cfg_sensor *c = &cfg->sensors[i];
            const plant_sensor *s = &p->sensors[i];
            const mb_sensor_cfg *mc = mb_sensor_of(c);
            if (c->link != k || !l->map[mc->unit_id]) continue;
            modbus_mapping_t *m = l->map[mc->unit_id];
            put(m, mc->function == 3, mc->address, s->regs, s->n_regs);
            if (s->mirror) put(m, mc->function != 3, mc->address, s->regs, s->n_regs);
        }
        pthread_mutex_unlock(&l->lock);
    }
}

void plant_truth_header(plant *p)
{
    fprintf(p->truth, "time,mono,name,value\n");
    fflush(p->truth);
}

/* tick_ns: when the values were due (CLOCK_MONOTONIC); a row written late
 * still says when its values held */
void plant_truth_row(plant *p, int64_t tick_ns)
{
    const fkfd_config *cfg = p->cfg;
    int64_t lag = clock_mono_ns() - tick_ns;
    double wall = clock_wall_s() - (double)lag / 1e9;
    double mono = (double)tick_ns / 1e9, t = model_time(p);
    FILE *f = p->truth;

    for (uint32_t j = 0; j < cfg->n_states; j++)
        fprintf(f, "%.6f,%.6f,state.%s,%.9g\n", wall, mono, cfg->states[j].name,
                p->states[j].value);
    for (uint32_t i = 0; i < cfg->n_sensors; i++) {
        const char *n = cfg->sensors[i].name;
        const plant_sensor *s = &p->sensors[i];
        fprintf(f, "%.6f,%.6f,bias.%s,%.9g\n", wall, mono, n, s->bias + s->step + s->drift * t);
        fprintf(f, "%.6f,%.6f,gain.%s,%.9g\n", wall, mono, n, s->gain);
        fprintf(f, "%.6f,%.6f,true.%s,%.9g\n", wall, mono, n, s->true_value);
        fprintf(f, "%.6f,%.6f,reading.%s,%.9g\n", wall, mono, n, s->served);
    }
    fflush(f); /* a test reads it live */
}

/* The tick thread: an absolute 10 ms schedule.  A late wake-up runs the
 * ticks it missed, so the model's time stays the clock's. */
void *plant_tick_main(void *arg)
{
    plant *p = arg;
    while (!atomic_load(&p->stop)) {
        int64_t due = p->t0_ns + (int64_t)p->tick * PLANT_TICK_NS;
        if (clock_sleep_until(due, &p->stop)) break;
        int64_t now_ns = clock_mono_ns();
        do {
            int64_t tick_ns = p->t0_ns + (int64_t)p->tick * PLANT_TICK_NS;
            plant_step(p);
            if (p->truth && (p->tick - 1) % PLANT_TRUTH_TICKS == 0) plant_truth_row(p, tick_ns);
        } while (p->t0_ns + (int64_t)p->tick * PLANT_TICK_NS <= now_ns);
        plant_publish(p);
    }
    return NULL;
}
