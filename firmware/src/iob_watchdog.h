/* The command watchdog (PROTOCOL.md, "Watchdog"): armed while ENABLED, restarted by every COMMAND.
 *
 * Time is injected (µs of a free-running 32-bit clock that wraps every 71.6 min), so the state machine
 * is tested on the host. Differences of the wrapping clock are taken modulo 2^32, which is right as long
 * as the board looks at the watchdog more often than every 71 minutes.
 */
#ifndef IOB_WATCHDOG_H
#define IOB_WATCHDOG_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define IOB_WATCHDOG_MIN_MS 10u
#define IOB_WATCHDOG_MAX_MS 60000u
#define IOB_WATCHDOG_POWER_UP_MS 100u

typedef struct {
    uint32_t timeout_us;    /* [µs] */
    uint32_t last_kick_us;  /* time of the last COMMAND [µs] */
    uint8_t armed;          /* outputs are ENABLED: the watchdog runs */
} iob_watchdog_t;

/* Power-up state: 100 ms, disarmed. */
void iob_watchdog_init(iob_watchdog_t *w);

/* Set the timeout [ms]; returns 0, or -1 (and keeps the old one) outside 10–60000 ms (ACK code 1). */
int iob_watchdog_configure(iob_watchdog_t *w, uint16_t timeout_ms);

/* A COMMAND arrived at ``now_us``: restart, armed if it set ENABLE, disarmed if it cleared it. */
void iob_watchdog_kick(iob_watchdog_t *w, uint32_t now_us, uint8_t enable);

/* Whether the watchdog expires at ``now_us``; when it does, it disarms (it trips once). */
int iob_watchdog_expired(iob_watchdog_t *w, uint32_t now_us);

/* µs from ``now_us`` until it expires (0 if due), or -1 while disarmed. */
int32_t iob_watchdog_remaining_us(const iob_watchdog_t *w, uint32_t now_us);

#ifdef __cplusplus
}
#endif

#endif
