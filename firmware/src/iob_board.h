/* The board application: the board's side of protocol v2 on top of the HAL (iob_hal.h).
 *
 * Behaviour as PROTOCOL.md and drivers/ioboard/emulator.py: HELLO answers INFO and returns to the
 * power-up state (outputs unconfigured, ENABLED clear, watchdog 100 ms, status clear; encoder counts,
 * the clock, rx_errors and last_command_seq keep running); CONFIGURE sets the watchdog; CONFIGURE_OUTPUT
 * is refused busy while ENABLED and by iob_check_output's rules, else the output goes to its safe value
 * at once; COMMAND applies clamped values (OUTPUT_CLAMPED when one was clamped or named no configured
 * output), safe values for outputs it does not name and for all on ENABLE clear; the watchdog drives
 * safe values and sets WATCHDOG when no COMMAND came in time. Each main-loop pass is iob_board_poll().
 */
#ifndef IOB_BOARD_H
#define IOB_BOARD_H

#include "iob_decoder.h"
#include "iob_watchdog.h"

#ifdef __cplusplus
extern "C" {
#endif

#define IOB_BOARD_ENCODERS 3u
#define IOB_BOARD_OUTPUTS 8u

/* The board's INFO: 3 counters; outputs 0–1 analog (±6 V amplifier inputs) or PWM at 400 Hz, 2–5 PWM at
 * 400 Hz (ESCs), 6–7 PWM at 50 Hz (analog servos). firmware/README.md, "Wiring", gives the pins. */
extern const iob_info_t iob_board_info;

typedef struct {
    iob_decoder_t rx;
    iob_watchdog_t watchdog;
    uint8_t configured[IOB_BOARD_OUTPUTS];
    iob_configure_output_t config[IOB_BOARD_OUTPUTS];
    int16_t value[IOB_BOARD_OUTPUTS]; /* what each output drives [its unit]; 0 while unconfigured */
    uint8_t status;                   /* WATCHDOG, ENABLED, OUTPUT_CLAMPED (ESTOP is read live) */
    uint16_t last_command_seq;
} iob_board_t;

/* Power-up: every output unconfigured (driven off through the HAL), watchdog 100 ms, nothing received. */
void iob_board_init(iob_board_t *b);

/* One main-loop pass: run the watchdog, take what the serial line received, answer each frame. */
void iob_board_poll(iob_board_t *b);

/* Whether outputs are ENABLED (driven by COMMAND values). */
uint8_t iob_board_enabled(const iob_board_t *b);

/* Frames dropped so far (SAMPLE's rx_errors before its 16-bit wrap). */
uint32_t iob_board_rx_errors(const iob_board_t *b);

#ifdef __cplusplus
}
#endif

#endif
