/*
 * dbc.h - the BO_ / SG_ subset of Vector's DBC format: messages and their
 * signals, enough to take a sensor's id, bit position, byte order, sign,
 * factor, offset and multiplexor from a vendor's file instead of copying
 * them by hand.  Every other line is ignored.
 */
#ifndef FKFD_DRIVERS_DBC_H
#define FKFD_DRIVERS_DBC_H

#include <stddef.h>
#include <stdint.h>

#define DBC_NAME_MAX 64
#define DBC_UNIT_MAX 16
/* a DBC file for one plant is small; these bound memory, not real files */
#define DBC_MAX_MESSAGES 512
#define DBC_MAX_SIGNALS 4096
/* DBC marks a 29-bit id with bit 31 */
#define DBC_EXTENDED_FLAG 0x80000000u

typedef struct dbc_signal {
    char name[DBC_NAME_MAX];
    uint32_t message;        /* index into dbc_file.messages */
    uint16_t start_bit;
    uint8_t length;
    uint8_t byte_order;      /* enum can_byte_order: 0 intel (@1), 1 motorola (@0) */
    int is_signed;
    int mux;                 /* 0 plain, 1 the multiplexor (M), 2 multiplexed (m<k>) */
    uint32_t mux_value;      /* mux == 2: the k of m<k> */
    double factor, offset, min, max;
    char unit[DBC_UNIT_MAX];
    int line;
} dbc_signal;

typedef struct dbc_message {
    char name[DBC_NAME_MAX];
    uint32_t id;             /* without DBC_EXTENDED_FLAG */
    int extended;
    uint8_t dlc;
    int line;
} dbc_message;

typedef struct dbc_file {
    uint32_t n_messages, n_signals;
    dbc_message messages[DBC_MAX_MESSAGES];
    dbc_signal signals[DBC_MAX_SIGNALS];
} dbc_file;

/* Parse text (name used in messages).  Returns a heap dbc_file or NULL
 * with "NAME:LINE: reason" in err. */
dbc_file *dbc_parse(const char *text, const char *name, char *err, size_t err_size);
/* Read and parse a file. */
dbc_file *dbc_load(const char *path, char *err, size_t err_size);
void dbc_free(dbc_file *d);

int dbc_message_index(const dbc_file *d, const char *name);
/* The signal of that name in message msg, or -1. */
int dbc_signal_index(const dbc_file *d, uint32_t msg, const char *name);
/* The multiplexor (M) signal of message msg, or -1. */
int dbc_multiplexor(const dbc_file *d, uint32_t msg);

#endif
