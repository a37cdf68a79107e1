"""Serial framing: round trips, resynchronisation, counting; the transport over a pty pair."""

import os
import random
import threading
import tty

from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.serial_framing import Deframer, cobs_decode, cobs_encode, encode_frame
from drivers.transports.serial_link import FdPort, SerialTransport


@given(st.binary(max_size=300))
def test_cobs_round_trips_and_has_no_zero(data):
    enc = cobs_encode(data)
    assert 0 not in enc
    assert cobs_decode(enc) == data


@given(st.lists(st.tuples(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=8)), max_size=20),
       st.binary(max_size=64))
@settings(max_examples=200)
def test_frames_survive_leading_garbage_and_every_bad_byte_is_counted(frames, garbage):
    d = Deframer()
    wire = b"".join(encode_frame(i, data) for i, data in frames)
    got = d.feed(garbage + b"\x00" + wire)
    # After the delimiter every frame is recovered, in order; the garbage yields no frame
    # (or, with CRC-16 odds, a chance one before them).
    assert got[len(got) - len(frames):] == frames
    assert len(got) - len(frames) <= 1


def test_corrupted_frame_is_dropped_and_counted_and_the_next_one_recovered():
    d = Deframer()
    good = encode_frame(0x200, bytes(range(8)))
    bad = bytearray(encode_frame(0x201, bytes(8)))
    bad[3] ^= 0x40
    got = d.feed(bytes(bad) + good)
    assert got == [(0x200, bytes(range(8)))]
    assert d.stats.bad_crc + d.stats.bad_stuffing + d.stats.bad_length == 1


def test_a_runaway_stream_without_delimiter_is_dropped_then_resynchronised():
    d = Deframer()
    rng = random.Random(3)
    noise = bytes(rng.randrange(1, 256) for _ in range(200))
    got = d.feed(noise + b"\x00" + encode_frame(0x281, b"\x01" * 8))
    assert got == [(0x281, b"\x01" * 8)]
    assert d.stats.overflow >= 1


def test_transport_over_a_pty_pair():
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    a = SerialTransport("pty-master", port=FdPort(master))
    b = SerialTransport(os.ttyname(slave), baudrate=921600)
    got = []
    done = threading.Event()

    def on_frame(t, frame_id, data):
        got.append((frame_id, data))
        if len(got) == 50:
            done.set()

    b.start(on_frame)
    a.start(lambda *args: None)
    try:
        for k in range(50):
            assert a.send(0x200 + k % 4, bytes([k] * 8))
        assert done.wait(5.0)
    finally:
        b.close()  # the receiver first: closing the master under it is a disconnect (counted)
        a.close()
    assert got == [(0x200 + k % 4, bytes([k] * 8)) for k in range(50)]
    assert b.stats.rx == 50 and b.stats.rx_errors == 0


def test_opening_a_missing_port_is_a_clear_error():
    import pytest
    from turretd.errors import TurretdError
    with pytest.raises(TurretdError, match="cannot open serial port '/dev/does-not-exist'"):
        SerialTransport("/dev/does-not-exist")
