/*
 * skeleton.h - the skeleton bus's part of a link and of a sensor
 * (skeleton.c explains how to start a new bus from it).
 */
#ifndef FKFD_SKELETON_H
#define FKFD_SKELETON_H

#include "bus.h"

typedef struct skel_link_cfg {
    double period;             /* s between samples */
} skel_link_cfg;

typedef struct skel_sensor_cfg {
    double value;              /* the raw value delivered */
} skel_sensor_cfg;

static inline const skel_link_cfg *skel_link_of(const cfg_link *l)
{
    return (const skel_link_cfg *)(const void *)l->bus_data;
}

static inline const skel_sensor_cfg *skel_sensor_of(const cfg_sensor *s)
{
    return (const skel_sensor_cfg *)(const void *)s->bus_data;
}

/* Not in bus.c's table: an example, and a test of the table's hooks. */
extern const fkfd_bus bus_skeleton;

#endif
