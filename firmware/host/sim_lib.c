/* libioboard-sim (sim_lib.h): one simulated board per handle, one call per exchange. */
#include "sim_lib.h"

#include <stdlib.h>
#include <string.h>

#include "iob_hal.h"

struct iob_sim {
    sim_board_t *hardware;
    iob_board_t board;
    iob_sim_report_t last; /* the previous exchange's report: what changed since */
};

size_t iob_sim_report_bytes(void) { return sizeof(iob_sim_report_t); }

iob_sim_t *iob_sim_open(sim_position_fn on_latch, void *context)
{
    iob_sim_t *s = calloc(1, sizeof *s);
    if (!s) return NULL;
    s->hardware = sim_create();
    if (!s->hardware) {
        free(s);
        return NULL;
    }
    sim_select(s->hardware);
    sim_on_latch(on_latch, context);
    iob_board_init(&s->board);
    return s;
}

void iob_sim_close(iob_sim_t *s)
{
    if (!s) return;
    sim_destroy(s->hardware);
    free(s);
}

size_t iob_sim_info(uint8_t *frame, size_t cap)
{
    iob_msg_t info;
    info.type = IOB_INFO;
    info.u.info = iob_board_info;
    return iob_encode(&info, 0, frame, cap);
}

static void fill_report(const iob_board_t *b, const iob_sim_report_t *last, iob_sim_report_t *r)
{
    uint8_t i;
    memset(r, 0, sizeof *r);
    r->status = b->status;
    r->last_command_seq = b->last_command_seq;
    r->rx_errors = iob_board_rx_errors(b);
    r->watchdog_us = b->watchdog.timeout_us;
    r->due_in_us = iob_watchdog_remaining_us(&b->watchdog, hal_micros());
    for (i = 0; i < IOB_BOARD_OUTPUTS; i++) {
        r->outputs[i] = sim_output_value(i);
        r->configured[i] = b->configured[i] ? 1u : 0u;
        if (r->configured[i]) {
            r->kind[i] = (uint8_t)b->config[i].kind;
            r->minimum[i] = b->config[i].minimum;
            r->maximum[i] = b->config[i].maximum;
            r->safe[i] = b->config[i].safe;
        }
    }
    for (i = 0; i < IOB_BOARD_ENCODERS; i++) r->illegal[i] = sim_encoder(i)->illegal;
    r->outputs_changed = memcmp(r->outputs, last->outputs, sizeof r->outputs) != 0;
    r->config_changed = memcmp(r->configured, last->configured, sizeof r->configured) != 0
                        || memcmp(r->kind, last->kind, sizeof r->kind) != 0
                        || memcmp(r->minimum, last->minimum, sizeof r->minimum) != 0
                        || memcmp(r->maximum, last->maximum, sizeof r->maximum) != 0
                        || memcmp(r->safe, last->safe, sizeof r->safe) != 0;
}

size_t iob_sim_exchange(iob_sim_t *s, uint64_t t_us, const uint8_t *data, size_t n, uint8_t *tx, size_t cap,
                        iob_sim_report_t *report)
{
    size_t sent;
    sim_select(s->hardware);
    sim_set_time_us(t_us);
    if (n) sim_receive(data, n);
    iob_board_poll(&s->board);
    sent = sim_take_transmitted(tx, cap);
    fill_report(&s->board, &s->last, report);
    s->last = *report;
    return sent;
}
