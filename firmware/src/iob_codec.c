/* I/O board protocol v2: CRC, payload parsing, frame encoding, the CONFIGURE_OUTPUT rules (iob_codec.h). */
#include "iob_codec.h"

uint16_t iob_crc16(const uint8_t *data, size_t n)
{
    uint16_t crc = 0xFFFFu;
    size_t i;
    for (i = 0; i < n; i++) {
        uint8_t bit;
        crc ^= (uint16_t)((uint16_t)data[i] << 8);
        for (bit = 0; bit < 8u; bit++) {
            uint16_t shifted = (uint16_t)(crc << 1);
            crc = (crc & 0x8000u) ? (uint16_t)(shifted ^ 0x1021u) : shifted;
        }
    }
    return crc;
}

int iob_type_accepted(uint8_t type, uint8_t accept)
{
    switch (type) {
    case IOB_REQUEST_SAMPLE:
    case IOB_COMMAND:
    case IOB_CONFIGURE:
    case IOB_HELLO:
    case IOB_CONFIGURE_OUTPUT:
        return (accept & IOB_ACCEPT_HOST) != 0;
    case IOB_SAMPLE:
    case IOB_ACK:
    case IOB_INFO:
        return (accept & IOB_ACCEPT_BOARD) != 0;
    default:
        return 0;
    }
}

/* -- little-endian field access (byte by byte: any CPU, any alignment) -------------------------- */

static uint16_t get_u16(const uint8_t *p) { return (uint16_t)(p[0] | ((uint16_t)p[1] << 8)); }
static int16_t get_i16(const uint8_t *p) { return (int16_t)get_u16(p); }
static uint32_t get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
static int32_t get_i32(const uint8_t *p)
{
    uint32_t u = get_u32(p); /* two's complement without implementation-defined conversion */
    return u <= 0x7FFFFFFFul ? (int32_t)u : (int32_t)(u - 0x80000000ul) + INT32_MIN;
}
static uint8_t *put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)(v >> 8);
    return p + 2;
}
static uint8_t *put_i16(uint8_t *p, int16_t v) { return put_u16(p, (uint16_t)v); }
static uint8_t *put_u32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)((v >> 8) & 0xFFu);
    p[2] = (uint8_t)((v >> 16) & 0xFFu);
    p[3] = (uint8_t)(v >> 24);
    return p + 4;
}

/* -- payloads ------------------------------------------------------------------------------------- */

int iob_parse_payload(uint8_t type, uint16_t seq, const uint8_t *p, uint8_t len, iob_msg_t *msg)
{
    uint8_t i, n;
    msg->type = type;
    msg->seq = seq;
    switch (type) {
    case IOB_REQUEST_SAMPLE:
    case IOB_HELLO:
        return len == 0 ? 0 : -1;
    case IOB_COMMAND: {
        iob_command_t *c = &msg->u.command;
        if (len < 2u) return -1;
        n = p[1];
        if (n > IOB_MAX_OUTPUTS || len != 2u + 2u * n) return -1;
        c->enable = (uint8_t)(p[0] & 1u); /* bits 1–7 reserved, ignored */
        c->n = n;
        for (i = 0; i < n; i++) c->values[i] = get_i16(p + 2 + 2 * i);
        return 0;
    }
    case IOB_CONFIGURE:
        if (len != 2u) return -1;
        msg->u.configure.watchdog_ms = get_u16(p);
        return 0;
    case IOB_CONFIGURE_OUTPUT: {
        iob_configure_output_t *c = &msg->u.configure_output;
        if (len != 8u || p[1] > IOB_KIND_PWM) return -1;
        c->index = p[0];
        c->kind = p[1];
        c->minimum = get_i16(p + 2);
        c->maximum = get_i16(p + 4);
        c->safe = get_i16(p + 6);
        return 0;
    }
    case IOB_SAMPLE: {
        iob_sample_t *s = &msg->u.sample;
        if (len < 5u) return -1;
        n = p[4];
        if (n > IOB_MAX_ENCODERS || len != 10u + 4u * n) return -1;
        s->t_us = get_u32(p);
        s->n_enc = n;
        for (i = 0; i < n; i++) s->counts[i] = get_i32(p + 5 + 4 * i);
        s->status = p[5 + 4 * n];
        s->last_command_seq = get_u16(p + 6 + 4 * n);
        s->rx_errors = get_u16(p + 8 + 4 * n);
        return 0;
    }
    case IOB_ACK:
        if (len != 2u) return -1;
        msg->u.ack.acked_type = p[0];
        msg->u.ack.code = p[1];
        return 0;
    case IOB_INFO: {
        iob_info_t *info = &msg->u.info;
        if (len < 3u) return -1;
        if (p[1] > IOB_MAX_ENCODERS || p[2] > IOB_MAX_OUTPUTS || len != 3u + 7u * p[2]) return -1;
        info->protocol_version = p[0];
        info->n_encoders = p[1];
        info->n_outputs = p[2];
        for (i = 0; i < info->n_outputs; i++) {
            const uint8_t *q = p + 3 + 7 * i;
            iob_output_info_t *o = &info->outputs[i];
            o->analog = (uint8_t)((q[0] & IOB_CAP_ANALOG) != 0); /* bits 2–7 reserved, ignored */
            o->pwm = (uint8_t)((q[0] & IOB_CAP_PWM) != 0);
            o->analog_min_mv = get_i16(q + 1);
            o->analog_max_mv = get_i16(q + 3);
            o->pwm_frame_hz = get_u16(q + 5);
        }
        return 0;
    }
    default:
        return -1;
    }
}

/* The payload of ``msg`` written at ``p`` (room for IOB_MAX_PAYLOAD bytes); returns its end or NULL. */
static uint8_t *put_payload(const iob_msg_t *msg, uint8_t *p)
{
    uint8_t i;
    switch (msg->type) {
    case IOB_REQUEST_SAMPLE:
    case IOB_HELLO:
        return p;
    case IOB_COMMAND: {
        const iob_command_t *c = &msg->u.command;
        if (c->n > IOB_MAX_OUTPUTS) return NULL;
        *p++ = c->enable ? 1u : 0u;
        *p++ = c->n;
        for (i = 0; i < c->n; i++) p = put_i16(p, c->values[i]);
        return p;
    }
    case IOB_CONFIGURE:
        return put_u16(p, msg->u.configure.watchdog_ms);
    case IOB_CONFIGURE_OUTPUT: {
        const iob_configure_output_t *c = &msg->u.configure_output;
        if (c->kind > IOB_KIND_PWM) return NULL;
        *p++ = c->index;
        *p++ = c->kind;
        p = put_i16(p, c->minimum);
        p = put_i16(p, c->maximum);
        return put_i16(p, c->safe);
    }
    case IOB_SAMPLE: {
        const iob_sample_t *s = &msg->u.sample;
        if (s->n_enc > IOB_MAX_ENCODERS) return NULL;
        p = put_u32(p, s->t_us);
        *p++ = s->n_enc;
        for (i = 0; i < s->n_enc; i++) p = put_u32(p, (uint32_t)s->counts[i]);
        *p++ = s->status;
        p = put_u16(p, s->last_command_seq);
        return put_u16(p, s->rx_errors);
    }
    case IOB_ACK:
        *p++ = msg->u.ack.acked_type;
        *p++ = msg->u.ack.code;
        return p;
    case IOB_INFO: {
        const iob_info_t *info = &msg->u.info;
        if (info->n_encoders > IOB_MAX_ENCODERS || info->n_outputs > IOB_MAX_OUTPUTS) return NULL;
        *p++ = info->protocol_version;
        *p++ = info->n_encoders;
        *p++ = info->n_outputs;
        for (i = 0; i < info->n_outputs; i++) {
            const iob_output_info_t *o = &info->outputs[i];
            *p++ = (uint8_t)((o->analog ? IOB_CAP_ANALOG : 0u) | (o->pwm ? IOB_CAP_PWM : 0u));
            p = put_i16(p, o->analog_min_mv);
            p = put_i16(p, o->analog_max_mv);
            p = put_u16(p, o->pwm_frame_hz);
        }
        return p;
    }
    default:
        return NULL;
    }
}

size_t iob_encode(const iob_msg_t *msg, uint16_t seq, uint8_t *out, size_t cap)
{
    uint8_t frame[IOB_MAX_FRAME];
    uint8_t *end = put_payload(msg, frame + IOB_HEADER_END);
    size_t len, size, i;
    uint16_t crc;
    if (end == NULL) return 0;
    len = (size_t)(end - (frame + IOB_HEADER_END));
    size = IOB_FRAME_OVERHEAD + len;
    if (size > cap) return 0;
    frame[0] = IOB_SYNC1;
    frame[1] = IOB_SYNC2;
    frame[2] = msg->type;
    frame[3] = (uint8_t)len;
    put_u16(frame + 4, seq);
    crc = iob_crc16(frame + 2, 4 + len);
    put_u16(frame + IOB_HEADER_END + len, crc);
    for (i = 0; i < size; i++) out[i] = frame[i];
    return size;
}

int iob_check_output(const iob_info_t *info, const iob_configure_output_t *c)
{
    const iob_output_info_t *out;
    if (c->index >= info->n_outputs) return IOB_REFUSE_NO_SUCH_OUTPUT;
    out = &info->outputs[c->index];
    if (!(c->kind == IOB_KIND_ANALOG ? out->analog : c->kind == IOB_KIND_PWM && out->pwm)) return IOB_REFUSE_KIND;
    if (c->minimum >= c->maximum) return IOB_REFUSE_RANGE_ORDER;
    if (c->safe < c->minimum || c->safe > c->maximum) return IOB_REFUSE_SAFE_OUTSIDE;
    if (c->kind == IOB_KIND_PWM) {
        if (c->minimum < IOB_PWM_MIN_US || c->maximum > IOB_PWM_MAX_US) return IOB_REFUSE_PWM_LIMITS;
        if ((int32_t)c->maximum * (int32_t)out->pwm_frame_hz >= 1000000l) return IOB_REFUSE_PWM_FRAME;
    } else if (c->minimum < out->analog_min_mv || c->maximum > out->analog_max_mv) {
        return IOB_REFUSE_ANALOG_RANGE;
    }
    return IOB_ACCEPTED;
}
