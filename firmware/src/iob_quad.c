/* Quadrature decoder (iob_quad.h). */
#include "iob_quad.h"

#define ILLEGAL 2 /* table marker: both channels changed */

/* index = (old state << 2) | new state; states are (A << 1) | B in Gray order 00 → 01 → 11 → 10 (+1 each). */
static const int8_t STEP[16] = {
    /* old 00 → */ 0, +1, -1, ILLEGAL,
    /* old 01 → */ -1, 0, ILLEGAL, +1,
    /* old 10 → */ +1, ILLEGAL, 0, -1,
    /* old 11 → */ ILLEGAL, -1, +1, 0,
};

void iob_quad_init(volatile iob_quad_t *q, uint8_t a, uint8_t b)
{
    q->count = 0;
    q->illegal = 0;
    q->state = (uint8_t)(((a ? 1u : 0u) << 1) | (b ? 1u : 0u));
}

void iob_quad_update(volatile iob_quad_t *q, uint8_t a, uint8_t b)
{
    uint8_t now = (uint8_t)(((a ? 1u : 0u) << 1) | (b ? 1u : 0u));
    int8_t step = STEP[(q->state << 2) | now];
    q->state = now;
    if (step == ILLEGAL) {
        q->illegal++;
    } else {
        q->count += (uint32_t)(int32_t)step; /* modulo 2^32: wraps like the hardware counter */
    }
}

int32_t iob_quad_count(const volatile iob_quad_t *q)
{
    uint32_t u = q->count;
    return u <= 0x7FFFFFFFul ? (int32_t)u : (int32_t)(u - 0x80000000ul) + INT32_MIN;
}
