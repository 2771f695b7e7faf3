"""MAVLink 2 signing as a security boundary: what a signed link must refuse, the far-future lock-out, restarts."""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from drivers.mavlink_fc import codec

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
GCS, FC = (255, codec.GCS_COMPONENT_ID), (1, 1)
N = 100


def gcs(key: bytes | None = KEY, link_id: int = 0, **kw) -> codec.MavlinkCodec:
    return codec.MavlinkCodec(*GCS, key, link_id=link_id, **kw)


def commands(sender: codec.MavlinkCodec, n: int = N) -> list[bytes]:
    """``n`` actuator commands, one frame each, as a ground station sends them."""
    return [sender.encode(codec.actuator_controls(FC, k, [0.1] * 4)) for k in range(n)]


def accepted(receiver: codec.MavlinkCodec, frames: list[bytes]) -> int:
    """How many of ``frames`` the receiver delivers as messages."""
    count = 0
    for frame in frames:
        receiver.receive_data(frame)
        count += sum(1 for e in receiver.events() if not isinstance(e, codec.ParseError))
    return count


def fc() -> codec.MavlinkCodec:
    return codec.MavlinkCodec(*FC, KEY)


def test_legitimate_signed_commands_all_pass() -> None:
    receiver = fc()
    assert accepted(receiver, commands(gcs())) == N and receiver.stats.signature_errors == 0


@pytest.mark.parametrize(
    ("attack", "frames"),
    [
        ("unsigned", lambda: commands(gcs(key=None))),
        ("wrong key", lambda: commands(gcs(key=OTHER_KEY))),
        ("other link", lambda: commands(gcs(link_id=3))),
    ],
)
def test_every_forged_command_is_refused(attack, frames) -> None:
    receiver = fc()
    assert accepted(receiver, frames()) == 0, attack
    assert receiver.stats.signature_errors == N


def test_every_replayed_command_is_refused() -> None:
    receiver = fc()
    recorded = commands(gcs())
    assert accepted(receiver, recorded) == N
    assert accepted(receiver, recorded) == 0  # the same frames again: timestamps not above the stream's newest
    assert receiver.stats.signature_errors == N


def forged_far_future(frame: bytes) -> bytes:
    """``frame`` with its signature timestamp set a year ahead and a signature the forger cannot compute."""
    future = int((time.time() - codec.SIGNING_EPOCH_S + 365 * 86400) * 1e5)
    forged = bytearray(frame)
    forged[-12:-6] = future.to_bytes(6, "little")
    forged[-6:] = b"\x00" * 6
    return bytes(forged)


def test_a_forged_far_future_timestamp_does_not_lock_the_legitimate_sender_out() -> None:
    sender = gcs()
    receiver = fc()
    assert accepted(receiver, commands(sender, 3)) == 3
    assert accepted(receiver, [forged_far_future(commands(sender, 1)[0])]) == 0
    assert accepted(receiver, commands(sender, N)) == N  # still accepted after the forgery
    assert receiver.stats.signature_errors == 1


def test_stock_pymavlink_is_locked_out_by_that_forgery_which_is_why_the_codec_checks_first() -> None:
    stock = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    stock.signing.secret_key, stock.signing.sign_outgoing = KEY, True
    stock.signing.timestamp = int((time.time() - codec.SIGNING_EPOCH_S) * 1e5)
    stock.robust_parsing = True
    sender = gcs()

    def delivered(frames: list[bytes]) -> int:
        return sum(1 for f in frames for m in (stock.parse_buffer(f) or ()) if not isinstance(m, mavlink.MAVLink_bad_data))

    assert delivered(commands(sender, 3)) == 3
    assert delivered([forged_far_future(commands(sender, 1)[0])]) == 0
    assert delivered(commands(sender, 10)) == 0  # locked out: pymavlink stored the forged timestamp first


def test_the_outgoing_timestamp_resumes_above_the_stored_one_after_a_restart(tmp_path, monkeypatch) -> None:
    stamp = tmp_path / "fc.key.timestamp"
    first = gcs(timestamp_file=stamp)
    commands(first, 10)
    first.save_timestamp()
    saved = int(stamp.read_text())
    assert saved == first.mav.signing.timestamp and (stamp.stat().st_mode & 0o777) == 0o600
    monkeypatch.setattr(time, "time", lambda: codec.SIGNING_EPOCH_S + 10.0)  # the wall clock came back wrong (no RTC)
    restarted = gcs(timestamp_file=stamp)
    assert restarted.mav.signing.timestamp == saved + 1
    receiver = fc()
    assert accepted(receiver, commands(first, 1)) == 1
    assert accepted(receiver, commands(restarted, 5)) == 5  # its frames are newer than any the receiver saw
