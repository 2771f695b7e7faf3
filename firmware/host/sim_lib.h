/* libioboard-sim: the board application on the simulated hardware (hal_sim.c) as a shared library.
 *
 * drivers/ioboard/firmware_sim.py loads it with ctypes and runs it as a device emulator in the host's own
 * process: one call per exchange, no pipes and no text. Each handle is one board (its own hal_sim state
 * and iob_board_t); a call selects its board first, so a process may run several, one call at a time.
 */
#ifndef IOB_SIM_LIB_H
#define IOB_SIM_LIB_H

#include <stddef.h>
#include <stdint.h>

#include "hal_sim.h"
#include "iob_board.h"

/* The board as the host sees it after an exchange. */
typedef struct {
    uint8_t status;                       /* SAMPLE's status bits, e-stop included */
    uint8_t outputs_changed;              /* 1 when ``outputs`` differ from the previous exchange's */
    uint8_t config_changed;               /* 1 when an output's configuration differs from the previous exchange's */
    uint8_t configured[IOB_BOARD_OUTPUTS]; /* 1: output i has a configuration */
    uint8_t kind[IOB_BOARD_OUTPUTS];      /* its IOB_KIND_* */
    int16_t minimum[IOB_BOARD_OUTPUTS];   /* [mV or µs] */
    int16_t maximum[IOB_BOARD_OUTPUTS];
    int16_t safe[IOB_BOARD_OUTPUTS];
    int16_t outputs[IOB_BOARD_OUTPUTS];   /* each output as the plant sees it [mV or µs] (sim_output_value) */
    uint16_t last_command_seq;
    uint32_t rx_errors;                   /* frames dropped so far */
    uint32_t watchdog_us;                 /* the command watchdog's timeout [µs] */
    int32_t due_in_us;                    /* µs until it expires (0: due), -1 while disarmed */
    uint32_t illegal[IOB_BOARD_ENCODERS]; /* illegal quadrature transitions per encoder */
} iob_sim_report_t;

typedef struct iob_sim iob_sim_t;

/* sizeof(iob_sim_report_t) [bytes]: a caller's copy of its layout checks itself against it. */
size_t iob_sim_report_bytes(void);

/* A board at power-up; ``on_latch`` gives the plant's encoder positions [counts] each time it latches its
   counters (NULL: the encoders stay put). NULL when out of memory. */
iob_sim_t *iob_sim_open(sim_position_fn on_latch, void *context);

/* Free a board from iob_sim_open. */
void iob_sim_close(iob_sim_t *s);

/* The board's INFO frame (seq 0) into ``frame``; its length [bytes], 0 if ``cap`` is too small. */
size_t iob_sim_info(uint8_t *frame, size_t cap);

/* One exchange: the clock to ``t_us`` [µs since power-up; never back], the host's
   ``n`` bytes delivered, one main-loop pass (iob_board_poll). Writes the bytes the board sent (up to ``cap``)
   to ``tx`` and returns their count; fills ``report``. */
size_t iob_sim_exchange(iob_sim_t *s, uint64_t t_us, const uint8_t *data, size_t n, uint8_t *tx, size_t cap,
                        iob_sim_report_t *report);

#endif
