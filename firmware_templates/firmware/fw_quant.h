/*
 * fw_quant.h - exact wire quantisation, mirrored by hil/wire.py.
 *
 * Written so C and Python produce the same IEEE doubles: floor(x*scale + 0.5) with power-of-two
 * scales, and one correctly rounded division by an exactly representable constant.
 */
#ifndef FW_QUANT_H
#define FW_QUANT_H

#include <math.h>
#include <stdint.h>

#define FW_UNIT_SCALE 16384.0  /* int16, 2^-14 per LSB: heading, goal vector, command */
#define FW_HAZARD_SCALE 32768.0 /* uint16, 2^-15 per LSB */

static inline double fw_clip_unit(double x)
{
    if (x != x) {
        return 0.0; /* NaN from the network never reaches the motors */
    }
    if (x < -1.0) {
        return -1.0;
    }
    if (x > 1.0) {
        return 1.0;
    }
    return x;
}

static inline long fw_q_round(double x, double scale, long lo, long hi)
{
    double y;
    if (x != x) {
        x = 0.0;
    }
    y = floor(x * scale + 0.5);
    if (!(y >= (double)lo)) {
        return lo;
    }
    if (y > (double)hi) {
        return hi;
    }
    return (long)y;
}

static inline int16_t fw_unit_to_raw(double x)
{
    return (int16_t)fw_q_round(x, FW_UNIT_SCALE, -16384L, 16384L);
}

static inline double fw_raw_to_unit(int16_t raw)
{
    return (double)raw / FW_UNIT_SCALE;
}

#endif
