/* Host unit tests of the firmware core: CRC, watchdog (injected time), quadrature decoding (simulated edge
 * sequences, illegal transitions), the DAC chain's arithmetic, and the board application on the simulated
 * HAL (hal_sim.c): power-up, HELLO, CONFIGURE(_OUTPUT) refusals, COMMAND clamping, the watchdog trip,
 * rx_errors, wrapping counters and clock. Prints the number of tests and checks; exit 1 on a failure.
 */
#include <string.h>

#include "check.h"
#include "hal_sim.h"
#include "iob_dac.h"
#include "iob_hal.h"

static unsigned tests_run;

/* -- CRC, watchdog, quadrature, DAC --------------------------------------------------------------- */

static void test_crc_check_value(void)
{
    CHECK_EQ(iob_crc16((const uint8_t *)"123456789", 9), 0x29B1);
    CHECK_EQ(iob_crc16(NULL, 0), 0xFFFF);
}

static void test_watchdog_trips_once_at_exactly_its_timeout(void)
{
    iob_watchdog_t w;
    iob_watchdog_init(&w);
    CHECK_EQ(w.timeout_us, 100000);
    CHECK_EQ(iob_watchdog_remaining_us(&w, 0), -1);
    CHECK(!iob_watchdog_expired(&w, 1000000)); /* disarmed at power-up */
    iob_watchdog_kick(&w, 5000, 1);
    CHECK_EQ(iob_watchdog_remaining_us(&w, 5000), 100000);
    CHECK(!iob_watchdog_expired(&w, 104999));
    CHECK_EQ(iob_watchdog_remaining_us(&w, 104999), 1);
    CHECK(iob_watchdog_expired(&w, 105000));
    CHECK(!iob_watchdog_expired(&w, 105001)); /* once */
    CHECK_EQ(iob_watchdog_remaining_us(&w, 105001), -1);
}

static void test_watchdog_limits_disarm_and_clock_wrap(void)
{
    iob_watchdog_t w;
    iob_watchdog_init(&w);
    CHECK_EQ(iob_watchdog_configure(&w, 9), -1);
    CHECK_EQ(w.timeout_us, 100000);
    CHECK_EQ(iob_watchdog_configure(&w, 60001), -1);
    CHECK_EQ(iob_watchdog_configure(&w, 10), 0);
    CHECK_EQ(w.timeout_us, 10000);
    CHECK_EQ(iob_watchdog_configure(&w, 60000), 0);
    CHECK_EQ(w.timeout_us, 60000000ul);
    iob_watchdog_configure(&w, 50);
    iob_watchdog_kick(&w, 0xFFFFFF00ul, 1); /* 256 µs before the 32-bit clock wraps */
    CHECK(!iob_watchdog_expired(&w, 49743u));
    CHECK_EQ(iob_watchdog_remaining_us(&w, 49743u), 1);
    CHECK(iob_watchdog_expired(&w, 49744u)); /* 0xFFFFFF00 + 50000 mod 2^32 */
    iob_watchdog_kick(&w, 0, 1);
    iob_watchdog_kick(&w, 40000, 0); /* a COMMAND with ENABLE clear disarms */
    CHECK(!iob_watchdog_expired(&w, 1000000));
}

/* Feed a decoder the line levels of ``states`` (A << 1 | B). */
static void feed(volatile iob_quad_t *q, const uint8_t *states, size_t n)
{
    size_t i;
    for (i = 0; i < n; i++) iob_quad_update(q, states[i] >> 1, states[i] & 1u);
}

static void test_quadrature_counts_every_edge_both_ways(void)
{
    static const uint8_t forward[] = {1, 3, 2, 0, 1, 3, 2, 0}, backward[] = {2, 3, 1, 0};
    static const uint8_t bounce[] = {1, 1, 0, 1, 0, 1}; /* a contact bounce: forth, (no change), back, forth, back, forth */
    iob_quad_t q;
    iob_quad_init(&q, 0, 0);
    feed(&q, forward, sizeof forward);
    CHECK_EQ(iob_quad_count(&q), 8);
    feed(&q, backward, sizeof backward);
    CHECK_EQ(iob_quad_count(&q), 4);
    feed(&q, bounce, sizeof bounce);
    CHECK_EQ(iob_quad_count(&q), 5); /* nets the one step it really made */
    CHECK_EQ(q.illegal, 0);
}

static void test_quadrature_counts_illegal_transitions_and_keeps_the_count(void)
{
    static const uint8_t jumps[] = {3, 0, 1, 2, 0}; /* 00→11, 11→00: illegal; 00→01: +1; 01→10: illegal; 10→00: +1 */
    iob_quad_t q;
    iob_quad_init(&q, 0, 0);
    feed(&q, jumps, sizeof jumps);
    CHECK_EQ(q.illegal, 3);
    CHECK_EQ(iob_quad_count(&q), 2);
}

static void test_quadrature_wraps_like_a_32_bit_counter(void)
{
    iob_quad_t q;
    iob_quad_init(&q, 0, 0);
    q.count = 0x7FFFFFFFul;
    iob_quad_update(&q, 0, 1);
    CHECK_EQ(iob_quad_count(&q), -2147483647LL - 1);
    iob_quad_update(&q, 0, 0);
    CHECK_EQ(iob_quad_count(&q), 2147483647LL);
}

static void test_simulated_edges_go_through_the_decoder(void)
{
    sim_init();
    sim_move_encoder(0, 1000);
    sim_move_encoder(1, -37);
    CHECK_EQ(iob_quad_count(sim_encoder(0)), 1000);
    CHECK_EQ(iob_quad_count(sim_encoder(1)), -37);
    sim_move_encoder(0, 998);
    CHECK_EQ(iob_quad_count(sim_encoder(0)), 998);
    sim_glitch_encoder(2);
    sim_glitch_encoder(2);
    CHECK_EQ(sim_encoder(2)->illegal, 2);
    CHECK_EQ(iob_quad_count(sim_encoder(2)), 0);
    sim_move_encoder(2, 5); /* the line levels stayed consistent through the glitches */
    CHECK_EQ(iob_quad_count(sim_encoder(2)), 5);
    CHECK_EQ(sim_encoder(2)->illegal, 2);
    sim_move_encoder(1, 2147483647);  /* the shortest way: backwards through the wrap */
    CHECK_EQ(iob_quad_count(sim_encoder(1)), 2147483647LL);
}

static void test_dac_codes_of_the_level_shifted_chain(void)
{
    CHECK_EQ(iob_dac_code(0), 2048);
    CHECK_EQ(iob_dac_code(-6000), 0);
    CHECK_EQ(iob_dac_code(6000), 4095); /* one code short of +6 V: +5.997 V */
    CHECK_EQ(iob_dac_code(3), 2049);    /* 2.93 mV per code, to the nearest */
    CHECK_EQ(iob_dac_code(-1), 2048);
    CHECK_EQ(iob_dac_code(-2), 2047);
    CHECK_EQ(iob_dac_code(-32768), 0);
    CHECK_EQ(iob_dac_code(32767), 4095);
    CHECK_EQ(iob_dac_word(0, 2048), 0x1800);
    CHECK_EQ(iob_dac_word(1, 4095), 0x9FFF);
}

/* -- the board application on the simulated HAL --------------------------------------------------- */

static iob_board_t board;
static uint16_t host_seq;

static void power_up(void)
{
    sim_init();
    sim_on_latch(NULL, NULL);
    iob_board_init(&board);
    host_seq = 0;
}

/* Send ``m`` at ``t_us`` and run one main-loop pass; returns the board's first answer's type (0: none) in ``reply``. */
static uint8_t exchange(iob_msg_t *m, uint64_t t_us, iob_msg_t *reply)
{
    uint8_t frame[IOB_MAX_FRAME], tx[256];
    size_t n = iob_encode(m, ++host_seq, frame, sizeof frame), got;
    iob_decoder_t host;
    iob_error_t err;
    sim_set_time_us(t_us);
    sim_receive(frame, n);
    iob_board_poll(&board);
    got = sim_take_transmitted(tx, sizeof tx);
    iob_decoder_init(&host, IOB_ACCEPT_BOARD);
    iob_decoder_receive(&host, tx, got);
    if (iob_decoder_next(&host, reply, &err) != IOB_EV_MESSAGE) return 0;
    CHECK_EQ(reply->seq, host_seq);
    return reply->type;
}

static uint8_t ack(uint8_t type, const iob_msg_t *m, uint64_t t_us)
{
    iob_msg_t copy = *m, reply;
    copy.type = type;
    if (exchange(&copy, t_us, &reply) != IOB_ACK) return 0xFF;
    CHECK_EQ(reply.u.ack.acked_type, type);
    return reply.u.ack.code;
}

static uint8_t configure_output(uint8_t index, uint8_t kind, int16_t minimum, int16_t maximum, int16_t safe)
{
    iob_msg_t m;
    iob_configure_output_t c;
    c.index = index;
    c.kind = kind;
    c.minimum = minimum;
    c.maximum = maximum;
    c.safe = safe;
    m.u.configure_output = c;
    return ack(IOB_CONFIGURE_OUTPUT, &m, 0);
}

static void command(uint64_t t_us, uint8_t enable, uint8_t n, const int16_t *values)
{
    iob_msg_t m, reply;
    m.type = IOB_COMMAND;
    m.u.command.enable = enable;
    m.u.command.n = n;
    if (n) memcpy(m.u.command.values, values, n * sizeof *values);
    CHECK_EQ(exchange(&m, t_us, &reply), 0);
}

static iob_sample_t sample(uint64_t t_us)
{
    iob_msg_t m, reply;
    m.type = IOB_REQUEST_SAMPLE;
    CHECK_EQ(exchange(&m, t_us, &reply), IOB_SAMPLE);
    return reply.u.sample;
}

static void test_board_powers_up_driving_nothing_and_says_who_it_is(void)
{
    iob_msg_t m, reply;
    uint8_t i;
    power_up();
    for (i = 0; i < IOB_BOARD_OUTPUTS; i++) {
        CHECK_EQ(sim_output(i)->drive, IOB_DRIVE_OFF);
        CHECK(!sim_output(i)->pwm_connected);
        CHECK_EQ(sim_output_value(i), 0);
    }
    CHECK_EQ(sim_output(0)->dac_code, IOB_DAC_ZERO); /* 0 V at the amplifier */
    m.type = IOB_HELLO;
    CHECK_EQ(exchange(&m, 10, &reply), IOB_INFO);
    CHECK_EQ(reply.u.info.protocol_version, 2);
    CHECK_EQ(reply.u.info.n_encoders, 3);
    CHECK_EQ(reply.u.info.n_outputs, 8);
    CHECK(reply.u.info.outputs[1].analog && reply.u.info.outputs[1].pwm && !reply.u.info.outputs[2].analog);
    CHECK_EQ(reply.u.info.outputs[5].pwm_frame_hz, 400);
    CHECK_EQ(reply.u.info.outputs[6].pwm_frame_hz, 50);
}

static void test_configure_output_rules_and_safe_value_at_once(void)
{
    int16_t on[1] = {1500};
    power_up();
    CHECK_EQ(configure_output(8, IOB_KIND_PWM, 1000, 2000, 1000), IOB_ACK_BAD_VALUE);  /* no such output */
    CHECK_EQ(configure_output(2, IOB_KIND_ANALOG, -1000, 1000, 0), IOB_ACK_BAD_VALUE); /* PWM only */
    CHECK_EQ(configure_output(0, IOB_KIND_PWM, 2000, 1000, 1500), IOB_ACK_BAD_VALUE);  /* min ≥ max */
    CHECK_EQ(configure_output(0, IOB_KIND_PWM, 1000, 2000, 900), IOB_ACK_BAD_VALUE);   /* safe outside */
    CHECK_EQ(configure_output(0, IOB_KIND_PWM, 400, 2000, 1000), IOB_ACK_BAD_VALUE);   /* below 500 µs */
    CHECK_EQ(configure_output(0, IOB_KIND_PWM, 1000, 2500, 1000), IOB_ACK_BAD_VALUE);  /* 2500 µs · 400 Hz = 1 s */
    CHECK_EQ(configure_output(6, IOB_KIND_PWM, 1000, 2500, 1000), IOB_ACK_OK);         /* fits a 50-Hz frame */
    CHECK_EQ(configure_output(0, IOB_KIND_ANALOG, -6001, 6000, 0), IOB_ACK_BAD_VALUE); /* beyond ±6 V */
    CHECK_EQ(sim_output(0)->drive, IOB_DRIVE_OFF);
    CHECK_EQ(configure_output(0, IOB_KIND_ANALOG, -6000, 6000, -1500), IOB_ACK_OK);
    CHECK_EQ(sim_output(0)->drive, IOB_DRIVE_ANALOG); /* its safe value, at once */
    CHECK_EQ(sim_output_value(0), -1500);
    CHECK_EQ(sim_output(0)->dac_code, iob_dac_code(-1500));
    CHECK_EQ(configure_output(3, IOB_KIND_PWM, 1000, 2000, 1100), IOB_ACK_OK);
    CHECK(sim_output(3)->pwm_connected);
    CHECK_EQ(sim_output(3)->pwm_ocr, 2200); /* 0.5-µs ticks */
    command(100, 1, 1, on);
    CHECK_EQ(configure_output(3, IOB_KIND_PWM, 1000, 2000, 1000), IOB_ACK_BUSY); /* ENABLED: disable first */
    CHECK_EQ(sim_output_value(3), 1100);
}

static void test_configure_watchdog_range(void)
{
    iob_msg_t m;
    power_up();
    m.u.configure.watchdog_ms = 9;
    CHECK_EQ(ack(IOB_CONFIGURE, &m, 0), IOB_ACK_BAD_VALUE);
    m.u.configure.watchdog_ms = 60001;
    CHECK_EQ(ack(IOB_CONFIGURE, &m, 0), IOB_ACK_BAD_VALUE);
    CHECK_EQ(board.watchdog.timeout_us, 100000);
    m.u.configure.watchdog_ms = 250;
    CHECK_EQ(ack(IOB_CONFIGURE, &m, 0), IOB_ACK_OK);
    CHECK_EQ(board.watchdog.timeout_us, 250000);
}

static void test_command_clamps_names_safe_values_and_disable(void)
{
    int16_t values[4] = {2500, 900, 1234, 7};
    iob_sample_t s;
    power_up();
    configure_output(0, IOB_KIND_PWM, 1000, 2000, 1000);
    configure_output(1, IOB_KIND_PWM, 1000, 2000, 1000);
    configure_output(2, IOB_KIND_PWM, 1000, 2000, 1500);
    command(1000, 1, 2, values);
    CHECK_EQ(sim_output_value(0), 2000);
    CHECK_EQ(sim_output_value(1), 1000);
    CHECK_EQ(sim_output_value(2), 1500); /* not named: safe */
    s = sample(1500);
    CHECK_EQ(s.status, IOB_STATUS_ENABLED | IOB_STATUS_OUTPUT_CLAMPED);
    CHECK_EQ(s.last_command_seq, host_seq - 1);
    values[0] = 1200;
    values[1] = 1300;
    command(2000, 1, 3, values);
    CHECK_EQ(sample(2500).status, IOB_STATUS_ENABLED); /* applied exactly */
    CHECK_EQ(sim_output_value(2), 1234);
    command(3000, 1, 4, values); /* output 3 is not configured: ignored, reported */
    CHECK_EQ(sample(3500).status, IOB_STATUS_ENABLED | IOB_STATUS_OUTPUT_CLAMPED);
    CHECK_EQ(sim_output(3)->drive, IOB_DRIVE_OFF);
    values[3] = 0; /* 0 is what its line holds: a gap a host fills (COMMAND names outputs 0..n-1), exact */
    command(3600, 1, 4, values);
    CHECK_EQ(sample(3700).status, IOB_STATUS_ENABLED);
    values[3] = 7;
    command(4000, 0, 4, values); /* ENABLE clear: every output safe, values ignored, clamped cleared */
    CHECK_EQ(sample(4500).status, 0);
    CHECK_EQ(sim_output_value(0), 1000);
    CHECK_EQ(sim_output_value(2), 1500);
}

/* Power-up, a 50-ms watchdog and output 0 analog in ±6 V (safe 0 mV): what the watchdog tests start from. */
static void watchdog_50ms_and_analog_output_0(void)
{
    iob_msg_t m;
    power_up();
    m.u.configure.watchdog_ms = 50;
    ack(IOB_CONFIGURE, &m, 0);
    configure_output(0, IOB_KIND_ANALOG, -6000, 6000, 0);
}

static void test_watchdog_forces_safe_values_at_its_expiry(void)
{
    int16_t values[2] = {4000, 1800};
    iob_sample_t s;
    watchdog_50ms_and_analog_output_0();
    configure_output(1, IOB_KIND_PWM, 1000, 2000, 1000);
    command(1000000, 1, 2, values);
    CHECK_EQ(iob_watchdog_remaining_us(&board.watchdog, 1000000), 50000);
    sim_set_time_us(1049999);
    iob_board_poll(&board);
    CHECK_EQ(sim_output_value(0), 4000);
    sim_set_time_us(1050000);
    iob_board_poll(&board); /* no bytes: the main loop alone trips it */
    CHECK_EQ(sim_output_value(0), 0);
    CHECK_EQ(sim_output_value(1), 1000);
    CHECK_EQ(sim_output(2)->drive, IOB_DRIVE_OFF); /* unconfigured stays off */
    s = sample(1060000);
    CHECK_EQ(s.status, IOB_STATUS_WATCHDOG);
    CHECK_EQ(s.t_us, 1060000);
    sim_set_time_us(5000000);
    iob_board_poll(&board);
    CHECK_EQ(sim_output_value(0), 0); /* stays safe until a COMMAND with ENABLE */
    command(5000000, 0, 0, values); /* any COMMAND clears WATCHDOG; disabled, the watchdog does not run */
    CHECK_EQ(sample(9000000).status, 0);
    command(9000000, 1, 2, values);
    CHECK_EQ(sample(9040000).status, IOB_STATUS_ENABLED);
    CHECK_EQ(sim_output_value(0), 4000);
}

static void test_a_flood_of_bytes_does_not_hold_off_the_watchdog(void)
{
    int16_t values[1] = {4000};
    uint8_t garbage[4000];
    size_t i;
    watchdog_50ms_and_analog_output_0();
    command(1000000, 1, 1, values);
    for (i = 0; i < sizeof garbage; i++) garbage[i] = (uint8_t)(i % 2 ? 0x5A : 0xA5); /* sync after sync: a CRC each */
    sim_receive(garbage, sizeof garbage);
    sim_set_read_tick_us(1000); /* bytes keep coming as fast as they are handled: 1 ms a read */
    iob_board_poll(&board);     /* one pass, ~54 reads: past the 50-ms timeout inside it */
    sim_set_read_tick_us(0);
    CHECK(hal_micros() > 1050000);
    CHECK_EQ(sim_output_value(0), 0); /* safe within that pass, not at the next one */
    CHECK_EQ(sample(hal_micros()).status & IOB_STATUS_WATCHDOG, IOB_STATUS_WATCHDOG);
}

static void test_hello_returns_to_power_up_but_keeps_counters(void)
{
    int16_t values[1] = {3000};
    iob_msg_t m, reply;
    iob_sample_t s;
    uint8_t junk[3] = {0xA5, 0x5A, 0x01};
    power_up();
    m.u.configure.watchdog_ms = 500;
    ack(IOB_CONFIGURE, &m, 0);
    configure_output(0, IOB_KIND_ANALOG, -6000, 6000, 0);
    command(10, 1, 1, values);
    sim_receive(junk, sizeof junk);
    sim_receive((const uint8_t *)"\xa5\x5a\x01\x00\x00\x00\x00\x00", 8); /* a REQUEST_SAMPLE with a bad CRC, and the junk: errors */
    sim_move_encoder(1, -77);
    m.type = IOB_HELLO;
    CHECK_EQ(exchange(&m, 20, &reply), IOB_INFO);
    CHECK_EQ(sim_output(0)->drive, IOB_DRIVE_OFF);
    CHECK_EQ(board.watchdog.timeout_us, 100000);
    CHECK(!iob_board_enabled(&board));
    s = sample(30);
    CHECK_EQ(s.status, 0);
    CHECK_EQ(s.counts[1], -77);
    CHECK_EQ(s.last_command_seq, 3); /* the COMMAND's */
    CHECK(s.rx_errors >= 1);
    CHECK_EQ(configure_output(0, IOB_KIND_ANALOG, -6000, 6000, 0), IOB_ACK_OK); /* not busy */
    CHECK_EQ(sim_output_value(0), 0);
}

static void test_rx_errors_and_clock_wrap_at_their_widths(void)
{
    static const uint8_t bad[8] = {0xA5, 0x5A, 0x01, 0x00, 0x00, 0x00, 0x00, 0x00}; /* CRC mismatch */
    iob_sample_t s;
    unsigned long i;
    power_up();
    for (i = 0; i < 65537ul; i++) {
        sim_receive(bad, sizeof bad);
        iob_board_poll(&board);
    }
    CHECK_EQ(iob_board_rx_errors(&board), 65537);
    s = sample(4294967296ull + 25); /* 2^32 µs + 25: 71.6 min after power-up */
    CHECK_EQ(s.rx_errors, 1);
    CHECK_EQ(s.t_us, 25);
    CHECK_EQ(s.n_enc, 3);
}

static void test_estop_is_reported(void)
{
    power_up();
    sim_set_estop(1);
    CHECK_EQ(sample(1).status, IOB_STATUS_ESTOP);
    sim_set_estop(0);
    CHECK_EQ(sample(2).status, 0);
}

static void test_bytes_one_at_a_time_get_the_same_answers(void)
{
    iob_msg_t m;
    uint8_t stream[3 * IOB_MAX_FRAME + 4], block[512], single[512];
    size_t n = 0, i, got_block, got_single;
    m.type = IOB_HELLO;
    n += iob_encode(&m, 1, stream + n, sizeof stream - n);
    stream[n++] = 0xA5; /* a stray sync */
    stream[n++] = 0x5A;
    m.type = IOB_REQUEST_SAMPLE;
    n += iob_encode(&m, 2, stream + n, sizeof stream - n);
    n += iob_encode(&m, 3, stream + n, sizeof stream - n);
    power_up();
    sim_receive(stream, n);
    iob_board_poll(&board);
    got_block = sim_take_transmitted(block, sizeof block);
    power_up();
    for (i = 0; i < n; i++) {
        sim_receive(stream + i, 1);
        iob_board_poll(&board);
    }
    got_single = sim_take_transmitted(single, sizeof single);
    CHECK_EQ(got_single, got_block);
    CHECK(got_block > 0 && memcmp(block, single, got_block) == 0);
    CHECK_EQ(iob_board_rx_errors(&board), 1); /* the stray sync takes the next sync as type and length (0x5A > 64): one length error */
}

int main(void)
{
    RUN(test_crc_check_value);
    RUN(test_watchdog_trips_once_at_exactly_its_timeout);
    RUN(test_watchdog_limits_disarm_and_clock_wrap);
    RUN(test_quadrature_counts_every_edge_both_ways);
    RUN(test_quadrature_counts_illegal_transitions_and_keeps_the_count);
    RUN(test_quadrature_wraps_like_a_32_bit_counter);
    RUN(test_simulated_edges_go_through_the_decoder);
    RUN(test_dac_codes_of_the_level_shifted_chain);
    RUN(test_board_powers_up_driving_nothing_and_says_who_it_is);
    RUN(test_configure_output_rules_and_safe_value_at_once);
    RUN(test_configure_watchdog_range);
    RUN(test_command_clamps_names_safe_values_and_disable);
    RUN(test_watchdog_forces_safe_values_at_its_expiry);
    RUN(test_a_flood_of_bytes_does_not_hold_off_the_watchdog);
    RUN(test_hello_returns_to_power_up_but_keeps_counters);
    RUN(test_rx_errors_and_clock_wrap_at_their_widths);
    RUN(test_estop_is_reported);
    RUN(test_bytes_one_at_a_time_get_the_same_answers);
    printf("test-units: %u tests, %lu checks, %lu failures\n", tests_run, check_count, check_failures);
    return check_failures ? 1 : 0;
}
