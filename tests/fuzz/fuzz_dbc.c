/*
 * fuzz_dbc.c - the DBC parser (drivers/can/dbc.c), then every signal it
 * accepted decoded (drivers/can/can_decode.c) from a frame of its
 * message's length, as the CAN driver would.
 *
 * Checked: a refusal says where ("fuzz.dbc:LINE: ..."); what is accepted
 * is usable: names and units terminated, every signal in a message that
 * exists, its factor and offset finite, its bits inside a message of a
 * known length (issue 10 defect 11: a NaN factor, or a signal past its
 * message, would give NaN or a "bad frame" on every frame of a valid
 * bus), the lookups finding what the parser stored.
 */
#include "fuzz.h"

#include "can/can_decode.h"
#include "can/dbc.h"

#include <math.h>

int LLVMFuzzerInitialize(int *argc, char ***argv);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    (void)argc, (void)argv;
    fuzz_init();
    return 0;
}

static void check_signal(const dbc_file *d, uint32_t i)
{
    const dbc_signal *s = &d->signals[i];
    FUZZ_CHECK(s->message < d->n_messages, "signal %u in message %u of %u", i, s->message,
               d->n_messages);
    const dbc_message *m = &d->messages[s->message];
    FUZZ_CHECK(memchr(s->name, 0, sizeof s->name) && memchr(s->unit, 0, sizeof s->unit),
               "signal %u: name or unit not terminated", i);
    FUZZ_CHECK(dbc_signal_index(d, s->message, s->name) == (int)i, "signal %s not found",
               s->name);
    FUZZ_CHECK(isfinite(s->factor) && s->factor != 0 && isfinite(s->offset),
               "line %d: %s accepted with factor %g, offset %g", s->line, s->name, s->factor,
               s->offset);
    FUZZ_CHECK(s->length >= 1 && s->length <= 64 && s->byte_order <= 1,
               "line %d: %s: length %u, byte order %u", s->line, s->name, s->length,
               s->byte_order);
    if (s->mux == 1)
        FUZZ_CHECK(dbc_multiplexor(d, s->message) == (int)i, "multiplexor %s not found", s->name);
    /* a frame of the message's length (0: not said; any length then) */
    uint8_t frame[CD_MAX_PAYLOAD];
    memset(frame, 0xA5, sizeof frame);
    cd_signal cs = {s->start_bit, s->length, s->byte_order, s->is_signed, s->factor, s->offset};
    double v;
    int rc = cd_decode(frame, m->dlc ? m->dlc : CD_MAX_PAYLOAD, &cs, &v);
    FUZZ_CHECK(rc == CD_OK || (m->dlc == 0 && rc == CD_EBOUNDS),
               "line %d: signal %s (bit %u, %u bits, %s) accepted but does not fit message %s "
               "(%u bytes): %d",
               s->line, s->name, s->start_bit, s->length, s->byte_order ? "motorola" : "intel",
               m->name, m->dlc, rc);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    char err[256];
    char *text = fuzz_text(data, size);
    err[0] = 0;
    dbc_file *d = dbc_parse(text, "fuzz.dbc", err, sizeof err);
    free(text);
    if (!d) {
        FUZZ_CHECK(strncmp(err, "fuzz.dbc:", 9) == 0, "refused without saying where: %s", err);
        return 0;
    }
    FUZZ_CHECK(d->n_messages <= DBC_MAX_MESSAGES && d->n_signals <= DBC_MAX_SIGNALS,
               "%u messages, %u signals", d->n_messages, d->n_signals);
    for (uint32_t i = 0; i < d->n_messages; i++) {
        const dbc_message *m = &d->messages[i];
        FUZZ_CHECK(memchr(m->name, 0, sizeof m->name) && dbc_message_index(d, m->name) == (int)i,
                   "message %u not found by its name", i);
        FUZZ_CHECK(m->dlc <= 64 && m->id <= (m->extended ? 0x1FFFFFFFu : 0x7FFu),
                   "message %s: id %u, %u bytes", m->name, m->id, m->dlc);
    }
    for (uint32_t i = 0; i < d->n_signals; i++)
        check_signal(d, i);
    dbc_free(d);
    return 0;
}
