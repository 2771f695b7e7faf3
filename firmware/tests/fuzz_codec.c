/* Fuzz target of the C codec: LLVMFuzzerTestOneInput (libFuzzer's entry; tests/fuzz_main.c drives it under gcc).
 *
 * Properties checked on every input (abort() on a violation, so a fuzzer reports it like a crash):
 * - the receiver never reads or writes out of bounds (ASan) nor hits undefined behaviour (UBSan);
 * - chunking invariance: the input fed in one block, byte by byte and in uneven chunks gives the same
 *   events and counters (PROTOCOL.md, "Chunking invariance");
 * - every decoded message re-encodes to a frame that decodes to the same message;
 * - the encoder, given a message built from the input's bytes, writes at most IOB_MAX_FRAME bytes and
 *   what it writes decodes back to the same frame.
 * The one exception PROTOCOL.md states ("Consequences"): a frame whose own bytes hold a complete valid
 * frame (here: a vector copied into a payload) is lost as truncated; that is the expected answer then.
 */
#include <stdlib.h>
#include <string.h>

#include "iob_decoder.h"

#define MAX_INPUT 4096u
#define TRANSCRIPT_BYTES (MAX_INPUT * (3u + IOB_MAX_FRAME))

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

typedef struct {
    uint8_t bytes[TRANSCRIPT_BYTES];
    size_t len;
    iob_decoder_stats_t stats;
    uint8_t pending;
} transcript_t;

static transcript_t block, single, uneven;

static void require(int ok)
{
    if (!ok) abort();
}

/* Decode the frame ``frame[0, n)`` alone: 1 and ``back`` filled, or 0 when it holds a smaller valid frame. */
static int decode_frame(const uint8_t *frame, size_t n, iob_msg_t *back)
{
    iob_decoder_t d;
    iob_error_t err;
    iob_event_t ev;
    iob_decoder_init(&d, IOB_ACCEPT_HOST | IOB_ACCEPT_BOARD);
    require(iob_decoder_receive(&d, frame, n) == n);
    ev = iob_decoder_next(&d, back, &err);
    require(ev == IOB_EV_MESSAGE ? d.len == 0 : ev == IOB_EV_ERROR && err == IOB_ERR_TRUNCATED);
    return ev == IOB_EV_MESSAGE;
}

/* Re-encode ``m`` into ``frame``, decode that, and require the same frame again; returns its length. */
static size_t reencode(const iob_msg_t *m, uint8_t *frame)
{
    iob_msg_t back;
    uint8_t again[IOB_MAX_FRAME];
    size_t n = iob_encode(m, m->seq, frame, IOB_MAX_FRAME);
    require(n >= IOB_FRAME_OVERHEAD && n <= IOB_MAX_FRAME);
    if (decode_frame(frame, n, &back)) {
        require(back.type == m->type && iob_encode(&back, back.seq, again, sizeof again) == n && memcmp(again, frame, n) == 0);
    }
    return n;
}

/* Decode ``data`` in chunks of ``chunk(i)`` bytes into ``t``: per event its kind, error or re-encoded frame. */
static void decode(const uint8_t *data, size_t size, uint8_t accept, size_t (*chunk)(size_t), transcript_t *t)
{
    iob_decoder_t d;
    iob_msg_t m;
    iob_error_t err;
    iob_event_t ev;
    size_t fed = 0, i = 0;
    iob_decoder_init(&d, accept);
    t->len = 0;
    while (fed < size) {
        size_t want = chunk(i++), n;
        if (want > size - fed) want = size - fed;
        n = iob_decoder_receive(&d, data + fed, want);
        require(n > 0); /* after draining there is always room */
        fed += n;
        while ((ev = iob_decoder_next(&d, &m, &err)) != IOB_EV_NONE) {
            require(t->len + 2 + IOB_MAX_FRAME <= sizeof t->bytes);
            t->bytes[t->len++] = (uint8_t)ev;
            if (ev == IOB_EV_ERROR) {
                t->bytes[t->len++] = (uint8_t)err;
            } else {
                require(iob_type_accepted(m.type, accept));
                t->len += reencode(&m, t->bytes + t->len);
            }
        }
        require(d.len < IOB_MAX_FRAME);
    }
    t->stats = d.stats;
    t->pending = d.len;
}

static size_t whole(size_t i) { return (void)i, MAX_INPUT; }
static size_t one(size_t i) { return (void)i, 1; }
static size_t jagged(size_t i) { return 1 + (i * 7919u) % 23u; }

static int same(const transcript_t *a, const transcript_t *b)
{
    return a->len == b->len && memcmp(a->bytes, b->bytes, a->len) == 0 && memcmp(&a->stats, &b->stats, sizeof a->stats) == 0 &&
           a->pending == b->pending;
}

/* A message whose fields come from ``data`` (any values, including out-of-range counts and kinds). */
static void encode_from_bytes(const uint8_t *data, size_t size)
{
    static const uint8_t types[] = {IOB_REQUEST_SAMPLE, IOB_COMMAND, IOB_CONFIGURE, IOB_HELLO, IOB_CONFIGURE_OUTPUT,
                                    IOB_SAMPLE, IOB_ACK, IOB_INFO, 0x00, 0x7F};
    iob_msg_t m;
    uint8_t frame[IOB_MAX_FRAME + 1];
    if (size < 2) return;
    memset(&m, 0, sizeof m);
    memcpy(&m.u, data + 2, size - 2 < sizeof m.u ? size - 2 : sizeof m.u);
    m.type = types[data[0] % sizeof types];
    m.seq = (uint16_t)(data[1] * 257u);
    frame[IOB_MAX_FRAME] = 0xEE; /* guard: nothing written past a maximal frame */
    if (iob_encode(&m, m.seq, frame, IOB_MAX_FRAME) != 0) reencode(&m, frame);
    require(frame[IOB_MAX_FRAME] == 0xEE);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static const uint8_t sides[] = {IOB_ACCEPT_HOST, IOB_ACCEPT_BOARD, IOB_ACCEPT_HOST | IOB_ACCEPT_BOARD};
    uint8_t s;
    if (size > MAX_INPUT) return 0;
    for (s = 0; s < sizeof sides; s++) {
        decode(data, size, sides[s], whole, &block);
        decode(data, size, sides[s], one, &single);
        decode(data, size, sides[s], jagged, &uneven);
        require(same(&block, &single) && same(&block, &uneven));
    }
    encode_from_bytes(data, size);
    return 0;
}
