/* Quadrature decoder, 4× (every edge of A and B counts), with illegal transitions counted.
 *
 * Called from the pin-change interrupt of either channel with the levels of both: the previous and
 * new (A, B) states index a 16-entry table giving +1, −1, 0 (no change: a bounce seen as two edges),
 * or illegal (both channels changed: an edge was missed, the count is unknown by ±2 and left as is).
 * The count wraps at ±2^31 like the protocol's counter. Portable; the board's ISRs and the simulated
 * HAL (firmware/host/hal_sim.c) call the same function.
 */
#ifndef IOB_QUAD_H
#define IOB_QUAD_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    uint32_t count;    /* [counts], two's complement; read as int32 via iob_quad_count() */
    uint32_t illegal;  /* transitions where A and B changed at once [-] */
    uint8_t state;     /* last (A << 1) | B */
} iob_quad_t;

/* A decoder whose channels read ``a`` and ``b`` now, at count 0. */
void iob_quad_init(volatile iob_quad_t *q, uint8_t a, uint8_t b);

/* The channels now read ``a`` and ``b`` (ISR context). */
void iob_quad_update(volatile iob_quad_t *q, uint8_t a, uint8_t b);

/* The count as the protocol's i32 (read it with the encoder interrupts masked on an 8-bit CPU). */
int32_t iob_quad_count(const volatile iob_quad_t *q);

#ifdef __cplusplus
}
#endif

#endif
