/* scenario.c - see scenario.h */
#include "scenario.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static uint64_t splitmix(uint64_t *x)
{
    uint64_t z = (*x += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
}

double scenario_gauss(scenario *sc)
{
    double u1 = ((splitmix(&sc->rng) >> 11) + 0.5) / 9007199254740992.0;
    double u2 = ((splitmix(&sc->rng) >> 11) + 0.5) / 9007199254740992.0;
    return sqrt(-2 * log(u1)) * cos(6.283185307179586 * u2);
}

void scenario_init(scenario *sc, uint64_t seed, uint32_t n, uint32_t k, uint32_t window)
{
    memset(sc, 0, sizeof *sc);
    sc->seed = sc->rng = seed;
    sc->n = n;
    sc->k = k;
    for (uint32_t i = 0; i < n; i++) {
        sc->A[i * n + i] = 1.0;
        sc->Q[i * n + i] = 0.01;
        sc->P0[i * n + i] = 100.0;
        sc->truth[i] = 10.0 * scenario_gauss(sc);
    }
    for (uint32_t s = 0; s < k; s++) {
        sc->state_of[s] = s % n;
        sc->has_bias[s] = s != 0;
        sc->sigma[s] = 0.1 + 0.05 * s;
        sc->c_sigma[s] = 2.0;
        sc->bias[s] = sc->has_bias[s] ? 2.0 * scenario_gauss(sc) : 0.0;
        sc->h[s][sc->state_of[s]] = 1.0;
        sc->term[s].col = s;
        sc->term[s].kind = FKF_TERM_LINEAR;
        sc->term[s].coef = 1.0;
    }
    fkf_model_init(&sc->model);
    sc->model.n_states = n;
    sc->model.n_cal = k;
    sc->model.n_sensors = k;
    sc->model.max_rows = k;
    sc->model.A = sc->A;
    sc->model.Q = sc->Q;
    sc->model.P0 = sc->P0;
    sc->model.c_sigma = sc->c_sigma;
    sc->model.window = window;
}

uint32_t scenario_block(scenario *sc)
{
    for (uint32_t i = 0; i < sc->n; i++)
        sc->truth[i] += 0.1 * scenario_gauss(sc);
    for (uint32_t s = 0; s < sc->k; s++) {
        fkf_row *r = &sc->rows[s];
        r->sensor = s;
        r->sigma = sc->sigma[s];
        r->h = sc->h[s];
        r->n_terms = sc->has_bias[s] ? 1 : 0;
        r->terms = &sc->term[s];
        r->value = sc->truth[sc->state_of[s]] + sc->bias[s] + sc->sigma[s] * scenario_gauss(sc);
    }
    return sc->k;
}

unsigned char *scenario_checkpoint(const fkf *f, size_t *size)
{
    *size = fkf_checkpoint_size(f);
    unsigned char *buf = malloc(*size);
    if (buf && fkf_checkpoint(f, buf, *size, NULL) != FKF_OK) {
        free(buf);
        return NULL;
    }
    return buf;
}

int scenario_same_state(const fkf *a, const fkf *b)
{
    size_t sa, sb;
    unsigned char *pa = scenario_checkpoint(a, &sa), *pb = scenario_checkpoint(b, &sb);
    int same = pa && pb && sa == sb && memcmp(pa, pb, sa) == 0;
    free(pa);
    free(pb);
    return same;
}
