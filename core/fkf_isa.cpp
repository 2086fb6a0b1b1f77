/*
 * fkf_isa.cpp - which instruction set this copy of the core was compiled
 * for, from the compiler's own macros: the plain build compiles the core
 * once per variant (Makefile, "instruction-set variants"), and each copy
 * answers for itself, so that a dispatch calling the wrong copy shows.
 */
#include "fkf.h"

extern "C" const char *fkf_isa(void)
{
#if defined(__AVX512F__) && defined(__AVX512BW__) && defined(__AVX512CD__) &&                     \
    defined(__AVX512DQ__) && defined(__AVX512VL__)
    return "x86-64-v4";
#elif defined(__AVX2__) && defined(__FMA__) && defined(__BMI2__)
    return "x86-64-v3";
#else
    return "baseline";
#endif
}
