/* The board application: protocol v2's board side on the HAL (iob_board.h). */
#include "iob_board.h"

#include "iob_hal.h"

#define ANALOG_PWM_400 {1, 1, -6000, 6000, 400} /* amplifier input via the DAC, or ESC pulses */
#define PWM_400 {0, 1, 0, 0, 400}               /* ESC */
#define PWM_50 {0, 1, 0, 0, 50}                 /* analog servo */

const iob_info_t iob_board_info = {
    IOB_PROTOCOL_VERSION,
    IOB_BOARD_ENCODERS,
    IOB_BOARD_OUTPUTS,
    {ANALOG_PWM_400, ANALOG_PWM_400, PWM_400, PWM_400, PWM_400, PWM_400, PWM_50, PWM_50},
};

/* Output ``i`` drives ``value``: in its configured kind, or off while unconfigured. */
static void drive(iob_board_t *b, uint8_t i, int16_t value)
{
    uint8_t mode = !b->configured[i] ? IOB_DRIVE_OFF
                   : b->config[i].kind == IOB_KIND_ANALOG ? IOB_DRIVE_ANALOG : IOB_DRIVE_PWM;
    b->value[i] = b->configured[i] ? value : 0;
    hal_output(i, mode, b->value[i]);
}

/* Every configured output to its safe value, every unconfigured one off. */
static void drive_safe(iob_board_t *b)
{
    uint8_t i;
    for (i = 0; i < IOB_BOARD_OUTPUTS; i++) drive(b, i, b->config[i].safe);
}

/* The power-up state (HELLO returns to it): counters, clock, rx_errors, last_command_seq untouched. */
static void reset(iob_board_t *b)
{
    uint8_t i;
    iob_watchdog_init(&b->watchdog);
    for (i = 0; i < IOB_BOARD_OUTPUTS; i++) b->configured[i] = 0;
    b->status = 0;
    drive_safe(b);
}

void iob_board_init(iob_board_t *b)
{
    uint8_t i;
    iob_decoder_init(&b->rx, IOB_ACCEPT_HOST);
    for (i = 0; i < IOB_BOARD_OUTPUTS; i++) {
        iob_configure_output_t none = {0, 0, 0, 0, 0};
        none.index = i;
        b->config[i] = none;
    }
    b->last_command_seq = 0;
    reset(b);
}

uint8_t iob_board_enabled(const iob_board_t *b) { return (uint8_t)((b->status & IOB_STATUS_ENABLED) != 0); }

uint32_t iob_board_rx_errors(const iob_board_t *b) { return iob_decoder_errors(&b->rx.stats); }

static void command(iob_board_t *b, const iob_command_t *c, uint16_t seq, uint32_t now_us)
{
    uint8_t i, clamped = 0;
    b->status &= (uint8_t)~(IOB_STATUS_WATCHDOG | IOB_STATUS_OUTPUT_CLAMPED | IOB_STATUS_ENABLED);
    for (i = 0; i < IOB_BOARD_OUTPUTS; i++) {
        const iob_configure_output_t *cfg = &b->config[i];
        int16_t value = cfg->safe;
        if (c->enable && i < c->n && b->configured[i]) {
            value = c->values[i] < cfg->minimum ? cfg->minimum : c->values[i] > cfg->maximum ? cfg->maximum : c->values[i];
            if (value != c->values[i]) clamped = 1;
        }
        drive(b, i, value);
    }
    if (c->enable) {
        for (i = 0; i < c->n; i++) {
            /* no such output, or a value the unconfigured line (held at 0) does not take */
            if (i >= IOB_BOARD_OUTPUTS || (!b->configured[i] && c->values[i] != 0)) clamped = 1;
        }
        b->status |= IOB_STATUS_ENABLED;
        if (clamped) b->status |= IOB_STATUS_OUTPUT_CLAMPED;
    }
    iob_watchdog_kick(&b->watchdog, now_us, c->enable);
    b->last_command_seq = seq;
}

static uint8_t configure_output(iob_board_t *b, const iob_configure_output_t *c)
{
    if (iob_board_enabled(b)) return IOB_ACK_BUSY;
    if (iob_check_output(&iob_board_info, c) != IOB_ACCEPTED) return IOB_ACK_BAD_VALUE;
    b->configured[c->index] = 1;
    b->config[c->index] = *c;
    drive(b, c->index, c->safe);
    return IOB_ACK_OK;
}

/* The answer to ``m`` (filled into ``reply``), or 0 when it has none. */
static int handle(iob_board_t *b, const iob_msg_t *m, uint32_t now_us, iob_msg_t *reply)
{
    switch (m->type) {
    case IOB_REQUEST_SAMPLE: {
        iob_sample_t *s = &reply->u.sample;
        reply->type = IOB_SAMPLE;
        hal_encoders_latch(s->counts, &s->t_us);
        s->n_enc = IOB_BOARD_ENCODERS;
        s->status = (uint8_t)(b->status | (hal_estop_pressed() ? IOB_STATUS_ESTOP : 0u));
        s->last_command_seq = b->last_command_seq;
        s->rx_errors = (uint16_t)(iob_board_rx_errors(b) & 0xFFFFu);
        return 1;
    }
    case IOB_COMMAND:
        command(b, &m->u.command, m->seq, now_us);
        return 0;
    case IOB_CONFIGURE:
        reply->type = IOB_ACK;
        reply->u.ack.acked_type = IOB_CONFIGURE;
        reply->u.ack.code = (uint8_t)(iob_watchdog_configure(&b->watchdog, m->u.configure.watchdog_ms) == 0 ? IOB_ACK_OK : IOB_ACK_BAD_VALUE);
        return 1;
    case IOB_CONFIGURE_OUTPUT:
        reply->type = IOB_ACK;
        reply->u.ack.acked_type = IOB_CONFIGURE_OUTPUT;
        reply->u.ack.code = configure_output(b, &m->u.configure_output);
        return 1;
    case IOB_HELLO:
        reply->type = IOB_INFO;
        reply->u.info = iob_board_info;
        reset(b);
        return 1;
    default:
        return 0;
    }
}

static void check_watchdog(iob_board_t *b, uint32_t now)
{
    if (iob_watchdog_expired(&b->watchdog, now)) {
        drive_safe(b);
        b->status = (uint8_t)((b->status | IOB_STATUS_WATCHDOG) & ~IOB_STATUS_ENABLED);
    }
}

void iob_board_poll(iob_board_t *b)
{
    uint32_t now = hal_micros();
    uint8_t chunk[IOB_MAX_FRAME];
    size_t got;
    check_watchdog(b, now);
    /* after draining, the decoder has room for at least one byte (iob_decoder.h). Bytes may arrive as fast as they
       are handled (a stream of garbage costs a CRC per sync byte), so the watchdog is checked again after each
       chunk: a flood on the serial line never keeps enabled outputs past their timeout. */
    while ((got = hal_serial_read(chunk, sizeof chunk - b->rx.len)) > 0) {
        iob_msg_t m, reply;
        iob_error_t err;
        iob_event_t ev;
        now = hal_micros();
        check_watchdog(b, now);
        iob_decoder_receive(&b->rx, chunk, got);
        while ((ev = iob_decoder_next(&b->rx, &m, &err)) != IOB_EV_NONE) {
            if (ev == IOB_EV_MESSAGE && handle(b, &m, now, &reply)) {
                uint8_t frame[IOB_MAX_FRAME];
                size_t n = iob_encode(&reply, m.seq, frame, sizeof frame);
                hal_serial_write(frame, n);
            }
        }
    }
}
