/* The protocol's receiver: rules 1–4 of PROTOCOL.md, "Receiving and resynchronisation" (iob_decoder.h). */
#include "iob_decoder.h"

void iob_decoder_init(iob_decoder_t *d, uint8_t accept)
{
    iob_decoder_stats_t zero = {0, 0, 0, 0, 0, 0, 0};
    d->len = 0;
    d->accept = accept;
    d->stats = zero;
}

size_t iob_decoder_receive(iob_decoder_t *d, const uint8_t *data, size_t n)
{
    size_t room = sizeof d->buf - d->len, i;
    if (n > room) n = room;
    for (i = 0; i < n; i++) d->buf[d->len + i] = data[i];
    d->len = (uint8_t)(d->len + n);
    return n;
}

uint32_t iob_decoder_errors(const iob_decoder_stats_t *s)
{
    return s->crc_errors + s->length_errors + s->truncated + s->unknown_type + s->payload_errors;
}

const char *iob_error_name(iob_error_t err)
{
    switch (err) {
    case IOB_ERR_CRC: return "crc";
    case IOB_ERR_LENGTH: return "length";
    case IOB_ERR_TRUNCATED: return "truncated";
    case IOB_ERR_UNKNOWN_TYPE: return "unknown_type";
    case IOB_ERR_PAYLOAD: return "payload";
    }
    return "?";
}

/* Drop the first ``k`` bytes of the buffer. */
static void drop(iob_decoder_t *d, uint8_t k)
{
    uint8_t i;
    for (i = k; i < d->len; i++) d->buf[i - k] = d->buf[i];
    d->len = (uint8_t)(d->len - k);
}

static int is_sync(const uint8_t *b, uint8_t at) { return b[at] == IOB_SYNC1 && b[at + 1] == IOB_SYNC2; }

/* Whether the frame in buf[start, end) carries the CRC of its header and payload. */
static int crc_ok(const uint8_t *b, uint8_t start, uint8_t end)
{
    uint16_t crc = iob_crc16(b + start + 2, (size_t)(end - start - 4));
    return crc == (uint16_t)(b[end - 2] | ((uint16_t)b[end - 1] << 8));
}

/* Rule 3: a complete, CRC-valid frame starts at or after ``start`` and ends at or before ``limit``. */
static int valid_frame_within(const uint8_t *b, uint8_t start, uint8_t limit)
{
    uint8_t p;
    for (p = start; p + IOB_FRAME_OVERHEAD <= limit; p++) {
        if (is_sync(b, p)) {
            uint8_t length = b[p + 3];
            if (length <= IOB_MAX_PAYLOAD && p + IOB_FRAME_OVERHEAD + length <= limit &&
                crc_ok(b, p, (uint8_t)(p + IOB_FRAME_OVERHEAD + length))) {
                return 1;
            }
        }
    }
    return 0;
}

static iob_event_t error(iob_decoder_t *d, iob_error_t kind, uint32_t *counter, iob_error_t *err, uint8_t drop_bytes)
{
    drop(d, drop_bytes);
    ++*counter;
    *err = kind;
    return IOB_EV_ERROR;
}

iob_event_t iob_decoder_next(iob_decoder_t *d, iob_msg_t *msg, iob_error_t *err)
{
    uint8_t *b = d->buf;
    uint8_t start = 0, length, end, type, limit;
    uint16_t seq;
    /* rule 1: skip to the first sync (a trailing A5 is kept) */
    while (start + 1u < d->len && !is_sync(b, start)) start++;
    if (start + 1u >= d->len) {
        uint8_t keep = (uint8_t)(d->len > 0 && b[d->len - 1] == IOB_SYNC1);
        start = (uint8_t)(d->len - keep);
    }
    if (start) {
        d->stats.skipped_bytes += start;
        drop(d, start);
    }
    /* rule 2: the header */
    if (d->len < IOB_HEADER_END) return IOB_EV_NONE;
    type = b[2];
    length = b[3];
    seq = (uint16_t)(b[4] | ((uint16_t)b[5] << 8));
    if (length > IOB_MAX_PAYLOAD) return error(d, IOB_ERR_LENGTH, &d->stats.length_errors, err, 1);
    end = (uint8_t)(IOB_FRAME_OVERHEAD + length);
    /* rule 3: only bytes before `end` are looked at, so this is settled before the candidate is complete */
    limit = (uint8_t)(end - 1u < d->len ? end - 1u : d->len);
    if (valid_frame_within(b, 1, limit)) return error(d, IOB_ERR_TRUNCATED, &d->stats.truncated, err, 1);
    /* rule 4: the complete candidate */
    if (d->len < end) return IOB_EV_NONE;
    if (!crc_ok(b, 0, end)) return error(d, IOB_ERR_CRC, &d->stats.crc_errors, err, 1);
    if (!iob_type_accepted(type, d->accept)) return error(d, IOB_ERR_UNKNOWN_TYPE, &d->stats.unknown_type, err, end);
    if (iob_parse_payload(type, seq, b + IOB_HEADER_END, length, msg) != 0) {
        return error(d, IOB_ERR_PAYLOAD, &d->stats.payload_errors, err, end);
    }
    drop(d, end);
    d->stats.frames++;
    return IOB_EV_MESSAGE;
}
