/* The hardware layer the board application runs on: clock, serial line, encoder counters, outputs, e-stop.
 *
 * Two implementations: firmware/arduino/ioboard/hal_arduino.cpp (ATmega2560: timers, external interrupts,
 * MCP4922 DAC) and firmware/host/hal_sim.c (simulated time, encoder edges, PWM registers and DAC, for the
 * host build that serves the protocol to the Python tests). Both implement the output layout of
 * iob_board_info (iob_board.h).
 */
#ifndef IOB_HAL_H
#define IOB_HAL_H

#include <stddef.h>
#include <stdint.h>

#include "iob_codec.h"

#ifdef __cplusplus
extern "C" {
#endif

/* What an output drives (iob_board decides, the HAL does it). */
#define IOB_DRIVE_OFF 0u    /* unconfigured: line at 0 V, no PWM pulses, amplifier input 0 mV */
#define IOB_DRIVE_ANALOG 1u /* ``value`` [mV] at the amplifier input */
#define IOB_DRIVE_PWM 2u    /* pulses of ``value`` [µs], from the start of the next PWM frame */

/* Free-running board clock [µs], wrapping at 2^32. */
uint32_t hal_micros(void);

/* Up to ``cap`` bytes received from the host (0 if none); never blocks. */
size_t hal_serial_read(uint8_t *buf, size_t cap);

/* Send ``n`` bytes to the host. */
void hal_serial_write(const uint8_t *buf, size_t n);

/* Latch every encoder counter (``counts[0 … n_encoders − 1]``, [counts]) and the clock [µs] at one instant. */
void hal_encoders_latch(int32_t *counts, uint32_t *t_us);

/* Drive output ``index`` as ``drive`` (IOB_DRIVE_*) with ``value`` [mV or µs]. */
void hal_output(uint8_t index, uint8_t drive, int16_t value);

/* Whether the hardware emergency stop is pressed. */
uint8_t hal_estop_pressed(void);

#ifdef __cplusplus
}
#endif

#endif
