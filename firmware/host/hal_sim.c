/* The simulated board (hal_sim.h): iob_hal.h on host-controlled state, one sim_board_t per board. */
#include "hal_sim.h"

#include <stdlib.h>
#include <string.h>

#include "iob_dac.h"
#include "iob_hal.h"

#define FIFO_BYTES 4096u

struct sim_board {
    uint64_t t_us;
    uint8_t rx[FIFO_BYTES], tx[FIFO_BYTES];
    size_t rx_head, rx_len, tx_len;
    volatile iob_quad_t enc[IOB_BOARD_ENCODERS];
    uint8_t a[IOB_BOARD_ENCODERS], b[IOB_BOARD_ENCODERS]; /* line levels */
    sim_output_t out[IOB_BOARD_OUTPUTS];
    sim_position_fn on_latch;
    void *latch_context;
    uint8_t estop;
    uint32_t read_tick_us;
};

static sim_board_t first_board;
static sim_board_t *sim = &first_board; /* the board the HAL calls act on (sim_select) */

sim_board_t *sim_create(void)
{
    sim_board_t *board = malloc(sizeof *board), *previous = sim;
    if (!board) return NULL;
    sim = board;
    sim_init();
    sim = previous;
    return board;
}

void sim_destroy(sim_board_t *board)
{
    if (board == sim) sim = &first_board;
    if (board != &first_board) free(board);
}

void sim_select(sim_board_t *board) { sim = board; }

void sim_init(void)
{
    uint8_t i;
    memset(sim, 0, sizeof *sim);
    for (i = 0; i < IOB_BOARD_ENCODERS; i++) iob_quad_init(&sim->enc[i], 0, 0);
    for (i = 0; i < IOB_BOARD_OUTPUTS; i++) sim->out[i].dac_code = IOB_DAC_ZERO;
}

void sim_set_time_us(uint64_t t_us)
{
    if (t_us > sim->t_us) sim->t_us = t_us;
}

void sim_set_read_tick_us(uint32_t tick_us) { sim->read_tick_us = tick_us; }

void sim_receive(const uint8_t *data, size_t n)
{
    size_t i;
    if (sim->rx_len == 0) sim->rx_head = 0;
    if (sim->rx_head + sim->rx_len + n > FIFO_BYTES) { /* compact */
        memmove(sim->rx, sim->rx + sim->rx_head, sim->rx_len);
        sim->rx_head = 0;
    }
    for (i = 0; i < n && sim->rx_len < FIFO_BYTES; i++) sim->rx[sim->rx_head + sim->rx_len++] = data[i]; /* overrun: dropped */
}

size_t sim_take_transmitted(uint8_t *out, size_t cap)
{
    size_t n = sim->tx_len < cap ? sim->tx_len : cap;
    memcpy(out, sim->tx, n);
    memmove(sim->tx, sim->tx + n, sim->tx_len - n);
    sim->tx_len -= n;
    return n;
}

/* One legal edge of encoder ``i``: forward (A leads: 00 → 01 → 11 → 10) or backward. */
static void edge(uint8_t i, int forward)
{
    uint8_t state = (uint8_t)(sim->a[i] << 1 | sim->b[i]);
    static const uint8_t next[4] = {1, 3, 0, 2}, prev[4] = {2, 0, 3, 1};
    state = forward ? next[state] : prev[state];
    sim->a[i] = (uint8_t)(state >> 1);
    sim->b[i] = (uint8_t)(state & 1u);
    iob_quad_update(&sim->enc[i], sim->a[i], sim->b[i]); /* the pin-change ISR */
}

void sim_move_encoder(uint8_t i, int32_t target)
{
    uint32_t ahead = (uint32_t)target - sim->enc[i].count; /* modulo 2^32 */
    int forward = ahead < 0x80000000ul;
    uint32_t steps = forward ? ahead : (uint32_t)(0u - ahead);
    if (steps > SIM_MAX_EDGES) {
        uint32_t run = (uint32_t)SIM_MAX_EDGES;
        sim->enc[i].count = forward ? (uint32_t)target - run : (uint32_t)target + run;
        steps = run;
    }
    while (steps--) edge(i, forward);
}

void sim_glitch_encoder(uint8_t i)
{
    sim->a[i] ^= 1u;
    sim->b[i] ^= 1u;
    iob_quad_update(&sim->enc[i], sim->a[i], sim->b[i]);
}

void sim_on_latch(sim_position_fn fn, void *context)
{
    sim->on_latch = fn;
    sim->latch_context = context;
}

void sim_set_estop(uint8_t pressed) { sim->estop = pressed; }

const sim_output_t *sim_output(uint8_t i) { return &sim->out[i]; }

int16_t sim_output_value(uint8_t i)
{
    const sim_output_t *o = &sim->out[i];
    if (o->drive == IOB_DRIVE_PWM) return o->pwm_connected ? (int16_t)(o->pwm_ocr / SIM_PWM_TICKS_PER_US) : 0;
    return o->drive == IOB_DRIVE_ANALOG ? o->value : 0;
}

const volatile iob_quad_t *sim_encoder(uint8_t i) { return &sim->enc[i]; }

/* -- iob_hal.h ------------------------------------------------------------------------------------ */

uint32_t hal_micros(void) { return (uint32_t)(sim->t_us & 0xFFFFFFFFu); }

size_t hal_serial_read(uint8_t *buf, size_t cap)
{
    size_t n = sim->rx_len < cap ? sim->rx_len : cap;
    memcpy(buf, sim->rx + sim->rx_head, n);
    sim->rx_head += n;
    sim->rx_len -= n;
    if (n) sim->t_us += sim->read_tick_us;
    return n;
}

void hal_serial_write(const uint8_t *buf, size_t n)
{
    if (n > FIFO_BYTES - sim->tx_len) n = FIFO_BYTES - sim->tx_len; /* nobody reading: dropped */
    memcpy(sim->tx + sim->tx_len, buf, n);
    sim->tx_len += n;
}

void hal_encoders_latch(int32_t *counts, uint32_t *t_us)
{
    uint8_t i;
    if (sim->on_latch) {
        int32_t target[IOB_BOARD_ENCODERS];
        for (i = 0; i < IOB_BOARD_ENCODERS; i++) target[i] = iob_quad_count(&sim->enc[i]); /* a callback that writes none: put */
        sim->on_latch(sim->latch_context, target);
        for (i = 0; i < IOB_BOARD_ENCODERS; i++) sim_move_encoder(i, target[i]);
    }
    for (i = 0; i < IOB_BOARD_ENCODERS; i++) counts[i] = iob_quad_count(&sim->enc[i]);
    *t_us = hal_micros();
}

void hal_output(uint8_t index, uint8_t drive, int16_t value)
{
    sim_output_t *o = &sim->out[index];
    o->drive = drive;
    o->value = value;
    o->pwm_connected = drive == IOB_DRIVE_PWM;
    o->pwm_ocr = drive == IOB_DRIVE_PWM ? (uint16_t)((uint16_t)value * SIM_PWM_TICKS_PER_US) : 0;
    if (index < 2u) o->dac_code = drive == IOB_DRIVE_ANALOG ? iob_dac_code(value) : IOB_DAC_ZERO;
}

uint8_t hal_estop_pressed(void) { return sim->estop; }
