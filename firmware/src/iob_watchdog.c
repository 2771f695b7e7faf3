/* The command watchdog state machine (iob_watchdog.h). */
#include "iob_watchdog.h"

void iob_watchdog_init(iob_watchdog_t *w)
{
    w->timeout_us = IOB_WATCHDOG_POWER_UP_MS * 1000ul;
    w->last_kick_us = 0;
    w->armed = 0;
}

int iob_watchdog_configure(iob_watchdog_t *w, uint16_t timeout_ms)
{
    if (timeout_ms < IOB_WATCHDOG_MIN_MS || timeout_ms > IOB_WATCHDOG_MAX_MS) return -1;
    w->timeout_us = (uint32_t)timeout_ms * 1000ul;
    return 0;
}

void iob_watchdog_kick(iob_watchdog_t *w, uint32_t now_us, uint8_t enable)
{
    w->last_kick_us = now_us;
    w->armed = enable ? 1u : 0u;
}

int iob_watchdog_expired(iob_watchdog_t *w, uint32_t now_us)
{
    if (!w->armed || (uint32_t)(now_us - w->last_kick_us) < w->timeout_us) return 0;
    w->armed = 0;
    return 1;
}

int32_t iob_watchdog_remaining_us(const iob_watchdog_t *w, uint32_t now_us)
{
    uint32_t elapsed = (uint32_t)(now_us - w->last_kick_us);
    if (!w->armed) return -1;
    return elapsed >= w->timeout_us ? 0 : (int32_t)(w->timeout_us - elapsed);
}
