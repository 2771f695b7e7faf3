"""Generate the shared test vectors of the I/O board codec from the Python reference (drivers/ioboard/codec.py).

Run deliberately, from the repository root, and commit the output:

    .venv/bin/python firmware/vectors/generate.py

Each vector file pair holds one frame per line as hex (``NAME.hex``) and, on
the same line of ``NAME.jsonl``, what decoding it gives (``codec_json``):

- ``frames``: one valid frame per line, every message type, boundary values
  and seeded random messages; decoded expecting any type, re-encoded byte for byte.
- ``to-board``: what the board receives (host messages expected): bad CRC,
  bad length, unknown and board-only types, malformed payloads, truncated
  frames, garbage, split frames, reserved bits. Decoded only.
- ``to-host``: the same for the host's receiver (board messages expected).

tests/firmware/test_vectors.py checks that these files still match the codec
(drift), and that the C codec (the host-built test and ``ioboard-codec``)
agrees with them.
"""

from __future__ import annotations

import random
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))

from drivers.ioboard import codec, codec_json  # noqa: E402
from drivers.ioboard.codec import OutputKind  # noqa: E402

ACCEPT = {"frames": "all", "to-board": "host", "to-host": "board"}  # file → decoder side (codec_json.ACCEPT)
I16, I32 = (-(2**15), 2**15 - 1), (-(2**31), 2**31 - 1)
AMPLIFIER = codec.OutputInfo(analog=True, analog_min_mv=-6000, analog_max_mv=6000)
ESC = codec.OutputInfo(pwm=True, pwm_frame_hz=400)
SERVO = codec.OutputInfo(pwm=True, pwm_frame_hz=50)
BOTH = codec.OutputInfo(analog=True, pwm=True, analog_min_mv=-6000, analog_max_mv=6000, pwm_frame_hz=400)
RANDOM_FRAMES = 200
SEED = 15


def frame(mtype: int, payload: bytes, seq: int) -> bytes:
    """A frame with any type and payload (valid CRC), for payloads the message classes would refuse to build."""
    body = codec.HEADER.pack(mtype, len(payload), seq) + payload
    return codec.SYNC + body + codec.crc16(body).to_bytes(2, "little")


def valid_messages(rng: random.Random) -> list[tuple[codec.Message, int]]:
    """(message, seq): PROTOCOL.md's examples, every type at its boundaries, then seeded random messages."""
    out: list[tuple[codec.Message, int]] = [
        (codec.RequestSample(), 0x0102), (codec.RequestSample(), 0), (codec.RequestSample(), 0xFFFF),
        (codec.Hello(), 0x0001),
        (codec.Command(values=(1200, 1350, 1500, 1620)), 0x002B),
        (codec.Command(values=(), enable=False), 0x002C), (codec.Command(values=()), 7),
        (codec.Command(values=(I16[0], I16[1]) * 4), 0xFFFF), (codec.Command(values=(-1,) * 8, enable=False), 1),
        (codec.Configure(watchdog_ms=250), 3), (codec.Configure(watchdog_ms=0), 4), (codec.Configure(watchdog_ms=10), 5),
        (codec.Configure(watchdog_ms=60000), 6), (codec.Configure(watchdog_ms=65535), 7),
        (codec.ConfigureOutput(index=0, kind=OutputKind.PWM, minimum=1000, maximum=2000, safe=1000), 2),
        (codec.ConfigureOutput(index=3, kind=OutputKind.PWM, minimum=800, maximum=2200, safe=1500), 0x10),
        (codec.ConfigureOutput(index=0, kind=OutputKind.ANALOG, minimum=-6000, maximum=6000, safe=0), 0x11),
        (codec.ConfigureOutput(index=255, kind=OutputKind.ANALOG, minimum=I16[1], maximum=I16[0], safe=-1), 0x12),
        (codec.Sample(t_us=0x12345678, counts=(1000, -2, I32[1]), status=codec.STATUS_ENABLED, last_command_seq=0x29, rx_errors=1), 0x2A),
        (codec.Sample(t_us=0, counts=(), status=0, last_command_seq=0, rx_errors=0), 7),
        (codec.Sample(t_us=2**32 - 1, counts=(I32[1], I32[0], 0, 1, -1, 2, -3, 4), status=0xFF, last_command_seq=65535, rx_errors=65535), 0xFFFF),
        *((codec.Ack(acked_type=t, code=c), 0x40 + 4 * i + c) for i, t in enumerate((codec.Configure.TYPE, codec.ConfigureOutput.TYPE)) for c in range(4)),
        (codec.Info(n_encoders=3, outputs=(AMPLIFIER, AMPLIFIER)), 1),
        (codec.Info(n_encoders=3, outputs=(ESC, ESC, SERVO, SERVO)), 1),
        (codec.Info(n_encoders=0, outputs=()), 2),
        (codec.Info(n_encoders=3, outputs=(BOTH,) * 8), 3),
        (codec.Info(protocol_version=255, n_encoders=8, outputs=(codec.OutputInfo(analog=True, pwm=True, analog_min_mv=I16[0], analog_max_mv=I16[1], pwm_frame_hz=65535),) * 8), 0xFFFF),
    ]
    return out + [(random_message(rng), rng.randrange(65536)) for _ in range(RANDOM_FRAMES)]


def random_message(rng: random.Random) -> codec.Message:
    """One message of a random type with random field values (any that fit the wire)."""
    i16 = lambda: rng.randint(*I16)  # noqa: E731
    kind = rng.choice(list(codec_json.ALL_MESSAGES.values()))
    if kind is codec.Command:
        return codec.Command(values=tuple(i16() for _ in range(rng.randint(0, 8))), enable=rng.random() < 0.5)
    if kind is codec.Configure:
        return codec.Configure(watchdog_ms=rng.randrange(65536))
    if kind is codec.ConfigureOutput:
        return codec.ConfigureOutput(index=rng.randrange(256), kind=rng.choice(list(OutputKind)), minimum=i16(), maximum=i16(), safe=i16())
    if kind is codec.Sample:
        return codec.Sample(t_us=rng.randrange(2**32), counts=tuple(rng.randint(*I32) for _ in range(rng.randint(0, 8))),
                            status=rng.randrange(256), last_command_seq=rng.randrange(65536), rx_errors=rng.randrange(65536))
    if kind is codec.Ack:
        return codec.Ack(acked_type=rng.randrange(256), code=rng.randrange(256))
    if kind is codec.Info:
        outputs = tuple(codec.OutputInfo(analog=rng.random() < 0.5, pwm=rng.random() < 0.5, analog_min_mv=i16(), analog_max_mv=i16(),
                                         pwm_frame_hz=rng.randrange(65536)) for _ in range(rng.randint(0, 8)))
        return codec.Info(protocol_version=rng.randrange(256), n_encoders=rng.randint(0, 8), outputs=outputs)
    return kind()


def damaged(good: bytes, index: int, xor: int = 0x01) -> bytes:
    """``good`` with byte ``index`` flipped by ``xor``."""
    out = bytearray(good)
    out[index] ^= xor
    return bytes(out)


def to_board() -> list[bytes]:
    """Streams as the board's receiver sees them: every error kind, resynchronisation, reserved bits."""
    request = codec.encode(codec.RequestSample(), 0x0102)
    command = codec.encode(codec.Command(values=(1200, 1350)), 0x002B)
    stray = bytes.fromhex("a55a81300700")  # PROTOCOL.md: a stray sync claiming 48 payload bytes
    return [
        damaged(request, -1), damaged(request, -2, 0x80), damaged(command, 8), damaged(command, 4),  # CRC
        damaged(request, 3, 0x41), frame(0x01, b"", 0)[:3] + b"\xff" + frame(0x01, b"", 0)[4:],  # length 65, 255
        frame(0x00, b"", 1), frame(0x06, b"", 2), frame(0x7F, b"\x01\x02", 3), frame(0xFF, b"", 4),  # unknown types
        codec.encode(codec.Sample(t_us=1, counts=(1, 2, 3), status=0, last_command_seq=0, rx_errors=0), 5),  # board → board
        codec.encode(codec.Ack(acked_type=3, code=0), 6), codec.encode(codec.Info(n_encoders=3, outputs=(ESC,)), 7),
        frame(0x01, b"\x00", 8), frame(0x04, b"\x00\x00", 9),  # payloads: REQUEST_SAMPLE / HELLO take none
        frame(0x02, b"\x01", 10), frame(0x02, b"\x01\x09" + bytes(18), 11), frame(0x02, b"\x01\x02\x00\x00", 12),  # COMMAND
        frame(0x03, b"\x0a", 13), frame(0x03, b"\x0a\x00\x00", 14),  # CONFIGURE
        frame(0x05, b"\x00\x02\xe8\x03\xd0\x07\xe8\x03", 15), frame(0x05, b"\x00\x01\xe8\x03\xd0\x07\xe8", 16),  # CONFIGURE_OUTPUT
        frame(0x02, b"\xfe\x01\x10\x27", 17), frame(0x02, b"\x03\x00", 18),  # reserved flag bits: ignored
        stray + request, stray + command, b"\x00noise" + request, request + command, request + b"\xa5",  # resync
        b"\xa5\x5a\xa5\x5a" + request, request[:5], request[:-1], b"\x5a\xa5",  # stray syncs, incomplete
        command[:7] + request + command[7:],  # a frame spliced into another: the outer one's CRC fails, the inner one decodes
    ]


def to_host() -> list[bytes]:
    """Streams as the host's receiver sees them: malformed board payloads, host-only types, reserved bits."""
    sample = codec.encode(codec.Sample(t_us=0x12345678, counts=(1000, -2, I32[1]), status=2, last_command_seq=0x29, rx_errors=1), 0x2A)
    return [
        damaged(sample, 10), damaged(sample, -1),  # CRC
        codec.encode(codec.RequestSample(), 1), codec.encode(codec.Command(values=(1,)), 2), frame(0x83, b"", 3),  # unknown types
        frame(0x81, b"\x00\x00\x00\x00", 4), frame(0x81, b"\x00\x00\x00\x00\x09" + bytes(41), 5),  # SAMPLE: short, 9 counters
        frame(0x81, b"\x00\x00\x00\x00\x03" + bytes(9), 6),  # SAMPLE: n_enc 3 but 0 counts
        frame(0x82, b"\x03", 7), frame(0x82, b"\x03\x00\x00", 8),  # ACK
        frame(0x84, b"\x02\x03", 9), frame(0x84, b"\x02\x03\x01" + bytes(6), 10), frame(0x84, b"\x02\x09\x00", 11),  # INFO
        frame(0x84, b"\x02\x03\x01\xfd\x00\x00\x00\x00\x90\x01", 12),  # INFO: reserved capability bits ignored
        b"\xa5\x5a\x81\x30\x07\x00" + sample, sample + sample, b"\xff" * 3 + sample,  # resync
    ]


def build() -> dict[str, list[tuple[str, str]]]:
    """File stem → lines of (hex, JSON) as they belong in ``STEM.hex`` and ``STEM.jsonl``."""
    rng = random.Random(SEED)
    streams = {
        "frames": [codec.encode(m, seq) for m, seq in valid_messages(rng)],
        "to-board": to_board(),
        "to-host": to_host(),
    }
    return {stem: [(data.hex(), codec_json.dumps(codec_json.decode_line(data, ACCEPT[stem]))) for data in lines] for stem, lines in streams.items()}


def write(folder: Path = HERE) -> None:
    """Write every ``STEM.hex`` / ``STEM.jsonl`` pair into ``folder``."""
    for stem, lines in build().items():
        (folder / f"{stem}.hex").write_text("".join(h + "\n" for h, _ in lines))
        (folder / f"{stem}.jsonl").write_text("".join(j + "\n" for _, j in lines))


if __name__ == "__main__":
    write()
    print(", ".join(f"{stem}: {len(lines)}" for stem, lines in build().items()))
