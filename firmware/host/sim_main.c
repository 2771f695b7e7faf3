/* ioboard-sim: the board application on the simulated hardware (hal_sim.c), driven over stdin/stdout.
 *
 * drivers/ioboard/firmware_sim.py runs it as a device emulator. One exchange per input line:
 *
 *   in   T <t_us> <hex|->        advance the clock to t_us [µs since power-up], deliver the host's bytes,
 *                                run one main-loop pass (iob_board_poll)
 *   out  P?                      (only when the board latches its counters) where are the encoders?
 *   in   P <c0> <c1> <c2>        their positions [counts]: the HAL moves each there edge by edge
 *   out  {"tx": hex, ...}        one JSON line: the bytes the board sent, status, rx_errors, watchdog,
 *                                each output as the plant sees it and its configuration, encoder state
 *
 * At start it prints {"info": hex}: the board's INFO frame. It exits at end of input, 1 on a bad line.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "hal_sim.h"
#include "iob_hal.h"

#define LINE_CHARS 8192

static char line[LINE_CHARS];

static void put_hex(const uint8_t *data, size_t n)
{
    size_t i;
    if (n == 0) fputs("\"\"", stdout);
    else {
        putchar('"');
        for (i = 0; i < n; i++) printf("%02x", data[i]);
        putchar('"');
    }
}

static int fail(const char *why)
{
    fprintf(stderr, "ioboard-sim: %s\n", why);
    exit(1);
}

/* hal_encoders_latch asks the host for the plant's encoder positions. */
static void ask_positions(void *context, int32_t *counts)
{
    long c[IOB_BOARD_ENCODERS];
    uint8_t i;
    (void)context;
    fputs("P?\n", stdout);
    fflush(stdout);
    if (!fgets(line, sizeof line, stdin) || sscanf(line, "P %ld %ld %ld", &c[0], &c[1], &c[2]) != 3) fail("expected P c0 c1 c2");
    for (i = 0; i < IOB_BOARD_ENCODERS; i++) counts[i] = (int32_t)c[i];
}

static void report(const iob_board_t *b)
{
    uint8_t tx[4096];
    size_t n = sim_take_transmitted(tx, sizeof tx);
    uint8_t i;
    fputs("{\"tx\":", stdout);
    put_hex(tx, n);
    printf(",\"status\":%u,\"rx_errors\":%lu,\"watchdog_us\":%lu,\"due_in_us\":%ld,\"outputs\":[", (unsigned)b->status,
           (unsigned long)iob_board_rx_errors(b), (unsigned long)b->watchdog.timeout_us,
           (long)iob_watchdog_remaining_us(&b->watchdog, hal_micros()));
    for (i = 0; i < IOB_BOARD_OUTPUTS; i++) printf("%s%d", i ? "," : "", sim_output_value(i));
    fputs("],\"config\":[", stdout);
    for (i = 0; i < IOB_BOARD_OUTPUTS; i++) {
        const iob_configure_output_t *c = &b->config[i];
        if (i) putchar(',');
        if (b->configured[i]) printf("[%u,%d,%d,%d]", (unsigned)c->kind, c->minimum, c->maximum, c->safe);
        else fputs("null", stdout);
    }
    fputs("],\"illegal\":[", stdout);
    for (i = 0; i < IOB_BOARD_ENCODERS; i++) printf("%s%lu", i ? "," : "", (unsigned long)sim_encoder(i)->illegal);
    printf("],\"last_command_seq\":%u}\n", (unsigned)b->last_command_seq);
    fflush(stdout);
}

int main(void)
{
    static iob_board_t board;
    iob_msg_t info;
    uint8_t frame[IOB_MAX_FRAME];
    sim_init();
    sim_on_latch(ask_positions, NULL);
    iob_board_init(&board);
    info.type = IOB_INFO;
    info.u.info = iob_board_info;
    fputs("{\"info\":", stdout);
    put_hex(frame, iob_encode(&info, 0, frame, sizeof frame));
    puts("}");
    fflush(stdout);
    while (fgets(line, sizeof line, stdin)) {
        char *end, *hex;
        unsigned long long t;
        if (line[0] != 'T' || line[1] != ' ') fail("expected T <t_us> <hex|->");
        t = strtoull(line + 2, &end, 10);
        if (end == line + 2 || *end != ' ') fail("expected T <t_us> <hex|->");
        hex = end + 1;
        hex[strcspn(hex, "\r\n")] = '\0';
        sim_set_time_us((uint64_t)t);
        if (strcmp(hex, "-") != 0) {
            size_t len = strlen(hex), i;
            if (len % 2) fail("odd hex");
            for (i = 0; i < len; i += 2) {
                unsigned int byte;
                uint8_t one;
                if (sscanf(hex + i, "%2x", &byte) != 1) fail("bad hex");
                one = (uint8_t)byte;
                sim_receive(&one, 1);
            }
        }
        iob_board_poll(&board);
        report(&board);
    }
    return 0;
}
