/* I/O board protocol v2 (drivers/ioboard/PROTOCOL.md): constants, messages, CRC, payload codec, frame encoder.
 *
 * Portable C99, no dynamic allocation, no board dependency. Mirrors drivers/ioboard/codec.py, the
 * reference implementation; firmware/vectors/ holds frames both must decode and re-encode identically.
 * Multi-byte fields are little-endian on the wire whatever the CPU's byte order.
 */
#ifndef IOB_CODEC_H
#define IOB_CODEC_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define IOB_SYNC1 0xA5u
#define IOB_SYNC2 0x5Au
#define IOB_HEADER_END 6u      /* sync(2) type(1) len(1) seq(2): offset of the payload */
#define IOB_FRAME_OVERHEAD 8u  /* header + CRC */
#define IOB_MAX_PAYLOAD 64u
#define IOB_MAX_FRAME (IOB_FRAME_OVERHEAD + IOB_MAX_PAYLOAD)
#define IOB_MAX_ENCODERS 8u
#define IOB_MAX_OUTPUTS 8u
#define IOB_PROTOCOL_VERSION 2u

#define IOB_PWM_MIN_US 500   /* pulse widths a board accepts in CONFIGURE_OUTPUT [µs] */
#define IOB_PWM_MAX_US 2500

/* message types (bit 7 set = sent by the board) */
#define IOB_REQUEST_SAMPLE 0x01u
#define IOB_COMMAND 0x02u
#define IOB_CONFIGURE 0x03u
#define IOB_HELLO 0x04u
#define IOB_CONFIGURE_OUTPUT 0x05u
#define IOB_SAMPLE 0x81u
#define IOB_ACK 0x82u
#define IOB_INFO 0x84u

/* SAMPLE status bits (false = healthy) */
#define IOB_STATUS_WATCHDOG 0x01u
#define IOB_STATUS_ENABLED 0x02u
#define IOB_STATUS_ESTOP 0x04u
#define IOB_STATUS_OUTPUT_CLAMPED 0x08u

/* ACK codes */
#define IOB_ACK_OK 0u
#define IOB_ACK_BAD_VALUE 1u
#define IOB_ACK_UNKNOWN_TYPE 2u /* v1 code, reserved */
#define IOB_ACK_BUSY 3u

/* output kinds (CONFIGURE_OUTPUT) and INFO capability bits */
#define IOB_KIND_ANALOG 0u /* voltage [mV] */
#define IOB_KIND_PWM 1u    /* pulse width [µs] */
#define IOB_CAP_ANALOG 0x01u
#define IOB_CAP_PWM 0x02u

typedef struct {
    uint8_t enable;            /* flags bit 0 */
    uint8_t n;                 /* values, 0–8 */
    int16_t values[IOB_MAX_OUTPUTS]; /* per output, in its configured unit [mV or µs] */
} iob_command_t;

typedef struct {
    uint16_t watchdog_ms; /* [ms], a board accepts 10–60000 */
} iob_configure_t;

typedef struct {
    uint8_t index;
    uint8_t kind; /* IOB_KIND_ANALOG or IOB_KIND_PWM */
    int16_t minimum, maximum, safe; /* [mV or µs, per kind] */
} iob_configure_output_t;

typedef struct {
    uint32_t t_us; /* board clock when the counts were latched [µs], wraps at 2^32 */
    uint8_t n_enc;
    int32_t counts[IOB_MAX_ENCODERS]; /* [counts], wrapping */
    uint8_t status;
    uint16_t last_command_seq;
    uint16_t rx_errors;
} iob_sample_t;

typedef struct {
    uint8_t acked_type;
    uint8_t code;
} iob_ack_t;

typedef struct {
    uint8_t analog, pwm;          /* capabilities (booleans) */
    int16_t analog_min_mv, analog_max_mv; /* electrical range as analog [mV] */
    uint16_t pwm_frame_hz;        /* PWM frame rate [Hz] */
} iob_output_info_t;

typedef struct {
    uint8_t protocol_version;
    uint8_t n_encoders;
    uint8_t n_outputs;
    iob_output_info_t outputs[IOB_MAX_OUTPUTS];
} iob_info_t;

/* One message; ``type`` selects the member of ``u`` (REQUEST_SAMPLE and HELLO have none). */
typedef struct {
    uint8_t type;
    uint16_t seq;
    union {
        iob_command_t command;
        iob_configure_t configure;
        iob_configure_output_t configure_output;
        iob_sample_t sample;
        iob_ack_t ack;
        iob_info_t info;
    } u;
} iob_msg_t;

/* Which message types a receiver expects (FrameDecoder's ``accept``). */
#define IOB_ACCEPT_HOST 0x01u  /* host → board messages: what the board expects */
#define IOB_ACCEPT_BOARD 0x02u /* board → host messages: what the host expects */

/* CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) of ``n`` bytes; check value of "123456789" = 0x29B1. */
uint16_t iob_crc16(const uint8_t *data, size_t n);

/* Whether ``type`` is a message of one of the directions in ``accept``. */
int iob_type_accepted(uint8_t type, uint8_t accept);

/* Decode ``len`` payload bytes of a frame of ``type`` into ``msg``; 0 on success, -1 when the payload
 * does not fit the type (PROTOCOL.md's payload error). ``type`` must be a known type. */
int iob_parse_payload(uint8_t type, uint16_t seq, const uint8_t *payload, uint8_t len, iob_msg_t *msg);

/* Encode ``msg`` as one complete frame with sequence number ``seq`` into ``out`` (``cap`` bytes).
 * Returns the frame's length, or 0 when the message cannot be sent: an unknown type, a count beyond
 * the protocol's maxima, a kind other than 0/1, or ``cap`` too small. */
size_t iob_encode(const iob_msg_t *msg, uint16_t seq, uint8_t *out, size_t cap);

/* Why a board refuses ``config`` with ACK code 1 (PROTOCOL.md, CONFIGURE_OUTPUT; Info.check_output):
 * 0 when it accepts it, otherwise a nonzero reason (IOB_REFUSE_*). */
enum {
    IOB_ACCEPTED = 0,
    IOB_REFUSE_NO_SUCH_OUTPUT,
    IOB_REFUSE_KIND,
    IOB_REFUSE_RANGE_ORDER,
    IOB_REFUSE_SAFE_OUTSIDE,
    IOB_REFUSE_PWM_LIMITS,
    IOB_REFUSE_PWM_FRAME,
    IOB_REFUSE_ANALOG_RANGE
};
int iob_check_output(const iob_info_t *info, const iob_configure_output_t *config);

#ifdef __cplusplus
}
#endif

#endif
