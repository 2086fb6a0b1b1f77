/* lcmplant.c - see lcmplant.h */
#include "lcmplant.h"

#include "testplant.h"

#include <stdio.h>
#include <stdlib.h>

static const char *const PLANT =
    "block_period = 0.1;\n"
    "states = ( { name = \"level\"; initial_sigma = 10.0; process_noise = 0.01; },\n"
    "           { name = \"temp\"; initial = 50.0; initial_sigma = 100.0;\n"
    "             process_noise = 0.05; } );\n"
    "dynamics = [1.0, 0.0, 0.0, 1.0];\n"
    "links = ( { name = \"a\"; type = \"tcp\"; port = 15990; },\n"
    "          { name = \"b\"; type = \"tcp\"; port = 15991; poll_period = 0.05; } );\n"
    "sensors = (\n"
    "  { name = \"L0\"; link = \"a\"; address = 0; sigma = 0.01; measures = { level = 1.0; };\n"
    "    reference = true; },\n"
    "  { name = \"L1\"; link = \"b\"; address = 0; sigma = 0.02; measures = { level = 1.0; };\n"
    "    bias = 0.5; drift = 0.001; },\n"
    "  { name = \"T0\"; link = \"a\"; address = 2; sigma = 0.1; measures = { temp = 1.0; };\n"
    "    reference = true; range = [0.0, 100.0]; },\n"
    "  { name = \"T1_with_a_name_as_long_as_names_get_xxxxxxxxxx\"; link = \"b\"; address = 2;\n"
    "    sigma = 0.2; measures = { temp = 1.0; }; bias = 5.0; gain = 0.05; }\n"
    ");\n"
    "modbus_server = { enabled = false; };\n";

const fkfd_config *lcmplant_config(const char *lcm_group)
{
    return tp_load("%slcm = { %s };\n", PLANT, lcm_group);
}

const char *lcmplant_tmpdir(void)
{
    static char dir[64];
    snprintf(dir, sizeof dir, "/tmp/fkfd-lcm-test-XXXXXX");
    return mkdtemp(dir);
}
