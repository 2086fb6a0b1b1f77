/*
 * fkf_run - reference-test driver: feeds a problem file to the real core and
 * prints everything the core outputs, one "key v v ..." line per item.
 *
 *   fkf_run PROBLEM            (or "-" / no argument: stdin)
 *
 * Problem file (whitespace-separated tokens; numbers as strtod reads them,
 * so "nan", "inf", "1e300" are fine).  Any number of runs, each:
 *
 *   model N M K                 starts a new filter (fkf_model_init defaults)
 *   KEY VALUE...                any of: max_rows max_terms dynamics window
 *                               forgetting snoop_threshold snoop_max_iter
 *                               fault_blocks reweight reweight_min
 *                               reweight_max min_redundancy readmit_blocks
 *                               arena (0/1), A Q P0 (N*N values), x0 (N),
 *                               c0 c_sigma c_walk (M), bias_col (K integers,
 *                               -1 none)
 *   end                         creates the filter
 *   block R                     one fkf_step with R rows, each:
 *   row SENSOR VALUE SIGMA h_1..h_N NTERMS (COL KIND COEF)*NTERMS
 *                               a term of KIND 2 (FKF_TERM_PRODUCT) is
 *                               followed by its g_1..g_N
 *   forecast G                  fkf_forecast over G blocks (a downtime gap)
 *   reopen COL VAR              fkf_reopen(COL, VAR) before the next block
 *
 * Output: "run I check RC memsize BYTES create RC", then per block
 * "block T" ... "end" (see print_block), per forecast "forecast G",
 * "rc RC", the same getters, "end"; per reopen "reopen COL RC".  Doubles
 * are printed with %.17g.  On stderr, first: "fkf_run: core ISA" (fkf_isa:
 * the instruction-set variant that runs; tests/ref/test_isa.py), or
 * "fkf_run: core refused: WHY" (FKF_ISA named one it cannot run).
 */
#include "fkf.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static FILE *in;

static void die(const char *what)
{
    fprintf(stderr, "fkf_run: bad input: %s\n", what);
    exit(2);
}

static void *xcalloc(size_t n, size_t size)
{
    void *p = calloc(n ? n : 1, size);
    if (!p)
        die("out of memory");
    return p;
}

static double rd_d(void)
{
    double v;
    if (fscanf(in, "%lf", &v) != 1)
        die("expected a number");
    return v;
}

static unsigned long rd_u(void)
{
    unsigned long v;
    if (fscanf(in, "%lu", &v) != 1)
        die("expected an unsigned integer");
    return v;
}

static double *rd_vec(size_t n)
{
    double *v = xcalloc(n, sizeof *v);
    for (size_t i = 0; i < n; i++)
        v[i] = rd_d();
    return v;
}

static void pvec(const char *key, const double *v, size_t n)
{
    fputs(key, stdout);
    for (size_t i = 0; i < n; i++)
        printf(" %.17g", v[i]);
    putchar('\n');
}

static void psum(const char *key, const fkf_summary *s)
{
    printf("%s %llu %u %u %u %u %u %u %.17g %.17g %.17g %.17g\n", key,
           (unsigned long long)s->block, s->status, s->rows_in, s->rows_used,
           s->rows_skipped, s->rows_rejected, s->snoop_iterations, s->chi2,
           s->redundancy, s->chi2_window, s->dof_window);
}

static void print_block(const fkf *f, size_t n, size_t m, size_t k)
{
    double *s = xcalloc(n, sizeof *s), *cs = xcalloc(n * n, sizeof *cs);
    double *c = xcalloc(m, sizeof *c), *cc = xcalloc(m * m, sizeof *cc);
    double *csd = xcalloc(m, sizeof *csd), *csc = xcalloc(n * m, sizeof *csc);
    double *D = xcalloc(n * m, sizeof *D);
    double *x = xcalloc(n, sizeof *x), *C = xcalloc(n * n, sizeof *C);
    fkf_sensor_result *sr = xcalloc(k, sizeof *sr);
    fkf_summary sum;
    fkf_counters cnt;
    memset(&sum, 0, sizeof sum);
    memset(&cnt, 0, sizeof cnt);

    int rc[10];
    rc[0] = fkf_get_summary(f, &sum);
    fkf_row_result *rr = xcalloc(sum.rows_in, sizeof *rr);
    rc[1] = fkf_get_state(f, s, cs);
    rc[2] = fkf_get_cal(f, c, cc);
    rc[3] = fkf_get_cal_sd(f, csd);
    rc[4] = fkf_get_cross(f, csc);
    rc[5] = fkf_get_sensitivity(f, D);
    rc[6] = fkf_get_bias_free(f, x, C);
    rc[7] = fkf_get_rows(f, rr, sum.rows_in);
    rc[8] = fkf_get_sensors(f, sr, (uint32_t)k);
    rc[9] = fkf_get_counters(f, &cnt);
    printf("get_rc");
    for (int i = 0; i < 10; i++)
        printf(" %d", rc[i]);
    putchar('\n');

    psum("summary", &sum);
    pvec("s", s, n);
    pvec("cov_s", cs, n * n);
    pvec("c", c, m);
    pvec("cov_c", cc, m * m);
    pvec("c_sd", csd, m);
    pvec("cov_sc", csc, n * m);
    pvec("D", D, n * m);
    pvec("x", x, n);
    pvec("C", C, n * n);
    for (uint32_t j = 0; j < sum.rows_in; j++)
        printf("row %u %u %.17g %.17g %.17g %.17g %.17g %.17g\n", j,
               rr[j].reason, rr[j].corrected, rr[j].corrected_sd,
               rr[j].residual, rr[j].redundancy, rr[j].w, rr[j].mdb);
    for (size_t j = 0; j < k; j++)
        printf("sensor %zu %.17g %.17g %u %u %llu %llu %llu %u %u %.17g %.17g %llu %llu\n", j,
               sr[j].variance_factor, sr[j].redundancy_window,
               sr[j].consecutive_rejected, sr[j].faulty,
               (unsigned long long)sr[j].rows_used,
               (unsigned long long)sr[j].rows_rejected,
               (unsigned long long)sr[j].rows_skipped, sr[j].readmitted, sr[j].step,
               sr[j].step_size, sr[j].step_sd, (unsigned long long)sr[j].readmissions,
               (unsigned long long)sr[j].steps);
    printf("counters %llu %llu", (unsigned long long)cnt.blocks,
           (unsigned long long)cnt.rows);
    for (int i = 0; i < FKF_ROW_REASONS; i++)
        printf(" %llu", (unsigned long long)cnt.rows_reason[i]);
    printf(" %llu %llu %llu\n", (unsigned long long)cnt.step_errors,
           (unsigned long long)cnt.resums, (unsigned long long)cnt.low_rank);
    puts("end");

    free(s); free(cs); free(c); free(cc); free(csd); free(csc); free(D);
    free(x); free(C); free(sr); free(rr);
}

int main(int argc, char **argv)
{
    in = stdin;
    if (argc > 1 && strcmp(argv[1], "-") != 0 && !(in = fopen(argv[1], "r"))) {
        perror(argv[1]);
        return 2;
    }

    fkf *f = NULL;
    void *arena = NULL;
    double *arr[7] = {0}; /* A Q P0 x0 c0 c_sigma c_walk */
    int32_t *bias_col = NULL;
    size_t n = 0, m = 0, k = 0;
    int have_model = 0;
    unsigned long run = 0, blk = 0;
    char tok[64];

    const char *isa = fkf_isa();
    if (isa)
        fprintf(stderr, "fkf_run: core %s\n", isa);
    else
        fprintf(stderr, "fkf_run: core refused: %s\n", fkf_strerror(FKF_EISA));

    while (fscanf(in, "%63s", tok) == 1) {
        if (strcmp(tok, "model") == 0) {
            fkf_destroy(f);
            f = NULL;
            free(arena);
            arena = NULL;
            for (int i = 0; i < 7; i++) {
                free(arr[i]);
                arr[i] = NULL;
            }
            free(bias_col);
            bias_col = NULL;
            fkf_model mod;
            fkf_model_init(&mod);
            n = rd_u(), m = rd_u(), k = rd_u();
            have_model = 1;
            mod.n_states = (uint32_t)n;
            mod.n_cal = (uint32_t)m;
            mod.n_sensors = (uint32_t)k;
            int use_arena = 0;
            for (;;) {
                if (fscanf(in, "%63s", tok) != 1)
                    die("model without end");
                if (strcmp(tok, "end") == 0) break;
                else if (!strcmp(tok, "max_rows")) mod.max_rows = (uint32_t)rd_u();
                else if (!strcmp(tok, "max_terms")) mod.max_terms = (uint32_t)rd_u();
                else if (!strcmp(tok, "dynamics")) mod.dynamics = (enum fkf_dynamics)rd_u();
                else if (!strcmp(tok, "window")) mod.window = (uint32_t)rd_u();
                else if (!strcmp(tok, "forgetting")) mod.forgetting = rd_d();
                else if (!strcmp(tok, "snoop_threshold")) mod.snoop_threshold = rd_d();
                else if (!strcmp(tok, "snoop_max_iter")) mod.snoop_max_iter = (uint32_t)rd_u();
                else if (!strcmp(tok, "fault_blocks")) mod.fault_blocks = (uint32_t)rd_u();
                else if (!strcmp(tok, "reweight")) mod.reweight = (int)rd_u();
                else if (!strcmp(tok, "reweight_min")) mod.reweight_min = rd_d();
                else if (!strcmp(tok, "reweight_max")) mod.reweight_max = rd_d();
                else if (!strcmp(tok, "min_redundancy")) mod.min_redundancy = rd_d();
                else if (!strcmp(tok, "readmit_blocks")) mod.readmit_blocks = (uint32_t)rd_u();
                else if (!strcmp(tok, "bias_col")) {
                    free(bias_col);
                    bias_col = xcalloc(k, sizeof *bias_col);
                    for (size_t i = 0; i < k; i++)
                        bias_col[i] = (int32_t)rd_d();
                    mod.bias_col = bias_col;
                }
                else if (!strcmp(tok, "arena")) use_arena = (int)rd_u();
                else if (!strcmp(tok, "A")) mod.A = arr[0] = rd_vec(n * n);
                else if (!strcmp(tok, "Q")) mod.Q = arr[1] = rd_vec(n * n);
                else if (!strcmp(tok, "P0")) mod.P0 = arr[2] = rd_vec(n * n);
                else if (!strcmp(tok, "x0")) mod.x0 = arr[3] = rd_vec(n);
                else if (!strcmp(tok, "c0")) mod.c0 = arr[4] = rd_vec(m);
                else if (!strcmp(tok, "c_sigma")) mod.c_sigma = arr[5] = rd_vec(m);
                else if (!strcmp(tok, "c_walk")) mod.c_walk = arr[6] = rd_vec(m);
                else die(tok);
            }
            int check = fkf_model_check(&mod);
            size_t size = fkf_memory_size(&mod);
            int crc;
            if (use_arena) {
                size_t asz = (size + 63) / 64 * 64;
                arena = aligned_alloc(64, asz ? asz : 64);
                if (!arena)
                    die("out of memory");
                crc = fkf_create(&mod, arena, size, &f);
            } else {
                crc = fkf_create(&mod, NULL, 0, &f);
            }
            if (crc != FKF_OK)
                f = NULL;
            printf("run %lu check %d memsize %zu create %d\n", run++, check,
                   size, crc);
            blk = 0;
        } else if (strcmp(tok, "block") == 0) {
            if (!have_model)
                die("block before model");
            uint32_t nr = (uint32_t)rd_u();
            fkf_row *rows = xcalloc(nr, sizeof *rows);
            double *h = xcalloc((size_t)nr * n, sizeof *h);
            fkf_term **terms = xcalloc(nr, sizeof *terms);
            double **gs = xcalloc(nr, sizeof *gs);
            for (uint32_t j = 0; j < nr; j++) {
                if (fscanf(in, "%63s", tok) != 1 || strcmp(tok, "row") != 0)
                    die("expected row");
                rows[j].sensor = (uint32_t)rd_u();
                rows[j].value = rd_d();
                rows[j].sigma = rd_d();
                for (size_t i = 0; i < n; i++)
                    h[j * n + i] = rd_d();
                rows[j].h = h + j * n;
                rows[j].n_terms = (uint32_t)rd_u();
                terms[j] = xcalloc(rows[j].n_terms, sizeof *terms[j]);
                gs[j] = xcalloc((size_t)rows[j].n_terms * n, sizeof *gs[j]);
                for (uint32_t t = 0; t < rows[j].n_terms; t++) {
                    terms[j][t].col = (uint32_t)rd_u();
                    terms[j][t].kind = (uint32_t)rd_u();
                    terms[j][t].coef = rd_d();
                    if (terms[j][t].kind == FKF_TERM_PRODUCT) {
                        for (size_t i = 0; i < n; i++)
                            gs[j][t * n + i] = rd_d();
                        terms[j][t].g = gs[j] + t * n;
                    }
                }
                rows[j].terms = terms[j];
            }
            printf("block %lu\n", ++blk);
            if (!f) {
                puts("rc nofilter\nend");
            } else {
                fkf_summary ss;
                memset(&ss, 0, sizeof ss);
                int rc = fkf_step(f, rows, nr, &ss);
                printf("rc %d\n", rc);
                psum("step_summary", &ss);
                print_block(f, n, m, k);
            }
            for (uint32_t j = 0; j < nr; j++) {
                free(terms[j]);
                free(gs[j]);
            }
            free(terms);
            free(gs);
            free(h);
            free(rows);
        } else if (strcmp(tok, "forecast") == 0) {
            if (!have_model)
                die("forecast before model");
            unsigned long long g;
            if (fscanf(in, "%llu", &g) != 1)
                die("expected the forecast's blocks");
            printf("forecast %llu\n", g);
            if (!f) {
                puts("rc nofilter\nend");
            } else {
                printf("rc %d\n", fkf_forecast(f, (uint64_t)g));
                print_block(f, n, m, k);
            }
        } else if (strcmp(tok, "reopen") == 0) {
            if (!have_model)
                die("reopen before model");
            unsigned long col = rd_u();
            double var = rd_d();
            printf("reopen %lu %d\n", col, f ? fkf_reopen(f, (uint32_t)col, var) : 1);
        } else {
            die(tok);
        }
    }
    fkf_destroy(f);
    free(arena);
    for (int i = 0; i < 7; i++)
        free(arr[i]);
    free(bias_col);
    if (in != stdin)
        fclose(in);
    return 0;
}
