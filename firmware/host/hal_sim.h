/* The simulated board under the board application (host build): clock, serial FIFOs, encoder lines, timers, DAC.
 *
 * Implements iob_hal.h like the ATmega2560 bindings do, but on state the host controls: the time is set,
 * encoder motion becomes the quadrature edge sequence of each A/B pair fed one edge at a time through
 * the real ISR decoder (iob_quad_update), PWM outputs are timer compare registers in the Mega's 0.5-µs
 * ticks with their output pin connected or not, analog outputs are MCP4922 codes (iob_dac.h).
 */
#ifndef IOB_HAL_SIM_H
#define IOB_HAL_SIM_H

#include <stddef.h>
#include <stdint.h>

#include "iob_board.h"
#include "iob_quad.h"

#define SIM_PWM_TICKS_PER_US 2u /* 16 MHz / prescaler 8 */
#define SIM_MAX_EDGES (1ul << 24) /* a longer move in one step is preloaded into the counter (no encoder moves that far between samples) */

/* One output's registers. */
typedef struct {
    uint8_t drive;      /* IOB_DRIVE_* last asked for */
    int16_t value;      /* [mV or µs] last asked for */
    uint8_t pwm_connected; /* compare output drives the pin (pulses) */
    uint16_t pwm_ocr;   /* compare register [0.5-µs ticks]: the next frame's pulse */
    uint16_t dac_code;  /* MCP4922 code (outputs 0–1 only; 2048 = 0 V) */
} sim_output_t;

/* Encoder positions wanted when the board latches its counters (the plant's, in counts). */
typedef void (*sim_position_fn)(void *context, int32_t *counts);

/* One simulated board's state. A program's first board needs no creating: the HAL acts on it until
   sim_select picks another (a process serving several boards selects each before running it). */
typedef struct sim_board sim_board_t;

/* A new board, powered up (sim_init), not selected; NULL when out of memory. */
sim_board_t *sim_create(void);

/* Free a board from sim_create (the first board then serves the HAL if ``board`` was selected). */
void sim_destroy(sim_board_t *board);

/* The board every sim_* and hal_* call below acts on. */
void sim_select(sim_board_t *board);

/* Power-up: time 0, FIFOs empty, lines low, counters 0, outputs off, e-stop released. */
void sim_init(void);

/* The simulated clock [µs since power-up]; never goes back. */
void sim_set_time_us(uint64_t t_us);

/* Bytes arriving from the host. */
void sim_receive(const uint8_t *data, size_t n);

/* Each hal_serial_read that returns bytes advances the clock this much [µs] (0, the default: time stands still
   within a main-loop pass): a line that delivers bytes as fast as the board handles them. */
void sim_set_read_tick_us(uint32_t tick_us);

/* Bytes the board sent since the last call (up to ``cap``). */
size_t sim_take_transmitted(uint8_t *out, size_t cap);

/* Move encoder ``i`` to ``target`` [counts, wrapping] through the shortest run of legal edges. */
void sim_move_encoder(uint8_t i, int32_t target);

/* Both lines of encoder ``i`` change at once (a missed edge): one illegal transition. */
void sim_glitch_encoder(uint8_t i);

/* Called by hal_encoders_latch for the positions to move to first (NULL: the encoders stay put). */
void sim_on_latch(sim_position_fn fn, void *context);

/* Press (1) or release (0) the emergency stop. */
void sim_set_estop(uint8_t pressed);

/* The registers of output ``i``. */
const sim_output_t *sim_output(uint8_t i);

/* Output ``i`` as the plant sees it [mV or µs]: 0 while off; PWM read back from the compare register. */
int16_t sim_output_value(uint8_t i);

/* The decoder of encoder ``i`` (count, illegal transitions). */
const volatile iob_quad_t *sim_encoder(uint8_t i);

#endif
