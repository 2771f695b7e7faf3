/* The protocol's receiver (PROTOCOL.md, "Receiving and resynchronisation"): bytes in → messages and frame errors.
 *
 * The C twin of codec.FrameDecoder: the buffer always starts at the candidate (the earliest A5 5A not
 * yet rejected) and rules 1–4 are applied to it, so any chunking of a stream gives the same events and
 * counters. The buffer holds one frame at most (72 bytes): after iob_decoder_next() has returned
 * IOB_EV_NONE it holds fewer than 72, so iob_decoder_receive() always takes at least one byte then.
 */
#ifndef IOB_DECODER_H
#define IOB_DECODER_H

#include "iob_codec.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef enum { IOB_EV_NONE = 0, IOB_EV_MESSAGE, IOB_EV_ERROR } iob_event_t;

typedef enum {
    IOB_ERR_CRC = 1,
    IOB_ERR_LENGTH,
    IOB_ERR_TRUNCATED,
    IOB_ERR_UNKNOWN_TYPE,
    IOB_ERR_PAYLOAD
} iob_error_t;

/* Counters since the decoder was made (DecoderStats). */
typedef struct {
    uint32_t frames, crc_errors, length_errors, truncated, unknown_type, payload_errors, skipped_bytes;
} iob_decoder_stats_t;

typedef struct {
    uint8_t buf[IOB_MAX_FRAME];
    uint8_t len;    /* bytes held */
    uint8_t accept; /* IOB_ACCEPT_HOST and/or IOB_ACCEPT_BOARD */
    iob_decoder_stats_t stats;
} iob_decoder_t;

/* An empty decoder expecting the message types of ``accept``. */
void iob_decoder_init(iob_decoder_t *d, uint8_t accept);

/* Append up to ``n`` received bytes; returns how many were taken (the rest: call again after draining). */
size_t iob_decoder_receive(iob_decoder_t *d, const uint8_t *data, size_t n);

/* The next event: IOB_EV_MESSAGE (``msg`` filled), IOB_EV_ERROR (``err`` set), or IOB_EV_NONE when
 * more bytes are needed. */
iob_event_t iob_decoder_next(iob_decoder_t *d, iob_msg_t *msg, iob_error_t *err);

/* All malformed frames (CRC, length, truncated, unknown type, payload): the board's rx_errors. */
uint32_t iob_decoder_errors(const iob_decoder_stats_t *s);

/* The name codec.py gives an error kind ("crc", "length", "truncated", "unknown_type", "payload"). */
const char *iob_error_name(iob_error_t err);

#ifdef __cplusplus
}
#endif

#endif
