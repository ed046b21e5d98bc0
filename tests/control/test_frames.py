"""The frame codec: known CRC values, payload round trips, and hypothesis properties of the
decoder (never crashes, round trips, resynchronises, never accepts a corrupted frame)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from roboeye.control.frames import (
    MAX_PAYLOAD,
    SOF,
    Ack,
    Banner,
    Frame,
    FrameDecoder,
    MsgType,
    Nak,
    PayloadError,
    StateEvent,
    Status,
    TrajBegin,
    TrajData,
    TrajDone,
    TrajExec,
    crc16_ccitt,
    decode_payload,
    encode_frame,
    points_crc,
)

frames_st = st.builds(
    Frame,
    seq=st.integers(0, 255),
    msg_type=st.integers(0, 255),
    payload=st.binary(max_size=MAX_PAYLOAD),
)
joints_st = st.tuples(*[st.integers(0, 180)] * 6)


def test_crc_check_value() -> None:
    # The catalogued check value of CRC-16/CCITT-FALSE.
    assert crc16_ccitt(b"123456789") == 0x29B1
    assert crc16_ccitt(b"") == 0xFFFF


def test_encode_layout() -> None:
    wire = encode_frame(7, MsgType.ACK, b"\x03\x01")
    assert wire[:4] == bytes((SOF, 2, 7, 0x80))
    assert wire[4:6] == b"\x03\x01"
    assert int.from_bytes(wire[6:], "little") == crc16_ccitt(wire[1:6])


@pytest.mark.parametrize(
    ("seq", "msg_type", "payload"),
    [(256, 0x10, b""), (-1, 0x10, b""), (1, 300, b""), (1, 0x10, bytes(65))],
)
def test_encode_rejects_out_of_range(seq: int, msg_type: int, payload: bytes) -> None:
    with pytest.raises(ValueError):
        encode_frame(seq, msg_type, payload)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_any_stream_never_crashes(data: bytes) -> None:
    decoder = FrameDecoder()
    for frame in decoder.feed(data):
        # Anything accepted re-encodes to bytes present in the stream.
        assert encode_frame(frame.seq, frame.msg_type, frame.payload) in data


@settings(max_examples=200, deadline=None)
@given(st.lists(frames_st, max_size=8), st.integers(1, 17))
def test_frames_round_trip_in_any_chunking(frames: list[Frame], chunk: int) -> None:
    wire = b"".join(encode_frame(f.seq, f.msg_type, f.payload) for f in frames)
    decoder = FrameDecoder()
    got: list[Frame] = []
    for i in range(0, len(wire), chunk):
        got += decoder.feed(wire[i : i + chunk])
    assert got == frames
    assert decoder.errors == 0


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.binary(max_size=40), frames_st), min_size=1, max_size=6))
def test_garbage_before_and_between_frames_resynchronises(
    pieces: list[tuple[bytes, Frame]],
) -> None:
    # Garbage without SOF bytes never hides a frame: every frame comes out, in order.
    wire = b"".join(
        garbage.replace(bytes((SOF,)), b"") + encode_frame(f.seq, f.msg_type, f.payload)
        for garbage, f in pieces
    )
    assert FrameDecoder().feed(wire) == [f for _, f in pieces]


@settings(max_examples=200, deadline=None)
@given(st.lists(frames_st, min_size=1, max_size=4), st.binary(min_size=1, max_size=30))
def test_garbage_with_sof_bytes_still_finds_the_next_frames(
    frames: list[Frame], garbage: bytes
) -> None:
    # Garbage may contain SOF and claim a long frame that swallows real ones; the CRC rescan
    # finds them anyway once enough bytes have arrived (a trailing flush of zero bytes
    # completes any bogus frame).
    wire = garbage + b"".join(encode_frame(f.seq, f.msg_type, f.payload) for f in frames)
    got = FrameDecoder().feed(wire + bytes(MAX_PAYLOAD + 6))
    # Accepted frames contain the real ones as a subsequence, in order.
    it = iter(got)
    assert all(any(g == f for g in it) for f in frames)


@settings(max_examples=300, deadline=None)
@given(frames_st, st.data())
def test_corrupted_frame_is_never_accepted(frame: Frame, data: st.DataObject) -> None:
    wire = bytearray(encode_frame(frame.seq, frame.msg_type, frame.payload))
    index = data.draw(st.integers(1, len(wire) - 1), label="index")
    flip = data.draw(st.integers(1, 255), label="xor")
    wire[index] ^= flip
    got = FrameDecoder().feed(bytes(wire) + bytes(MAX_PAYLOAD + 6))
    assert frame not in got
    # A frame that did get through must be a sub-frame hidden in the payload bytes.
    for other in got:
        assert encode_frame(other.seq, other.msg_type, other.payload) in bytes(wire)


def test_counts_errors_by_reason() -> None:
    good = encode_frame(1, MsgType.HEARTBEAT, b"")
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    decoder = FrameDecoder()
    assert decoder.feed(bytes((SOF, 200)) + bytes(bad_crc) + b"xy" + good) == [
        Frame(1, MsgType.HEARTBEAT, b"")
    ]
    assert decoder.stats.bad_length == 1
    assert decoder.stats.bad_crc == 1
    assert decoder.errors == 2


def test_stale_partial_frame_times_out() -> None:
    now = [0.0]
    decoder = FrameDecoder(clock=lambda: now[0])
    good = encode_frame(3, MsgType.STATUS, b"")
    # A SOF and a LEN that claims 60 bytes, then silence.
    assert decoder.feed(bytes((SOF, 60, 0))) == []
    now[0] = 0.2
    assert decoder.feed(good) == [Frame(3, MsgType.STATUS, b"")]
    assert decoder.stats.timeouts == 1
    # Within the timeout a slow frame still completes.
    assert decoder.feed(good[:3]) == []
    now[0] = 0.22
    assert decoder.feed(good[3:]) == [Frame(3, MsgType.STATUS, b"")]
    assert decoder.stats.timeouts == 1


payloads_st = st.one_of(
    st.builds(Ack, st.integers(0, 9), st.integers(0, 255)),
    st.builds(Nak, st.integers(0, 10), st.integers(0, 9)),
    st.builds(
        Banner,
        st.just(1),
        st.integers(0, 31),
        st.just(6),
        st.integers(0, 65535),
        joints_st,
        joints_st,
        joints_st,
        st.integers(0, 65535),
        st.integers(0, 65535),
        st.integers(0, 65535),
    ),
    st.builds(
        Status,
        st.integers(0, 9),
        st.integers(0, 10),
        joints_st,
        *[st.integers(0, 65535)] * 4,
        st.integers(0, 2**32 - 1),
    ),
    st.builds(StateEvent, st.integers(0, 9), st.integers(0, 9), st.integers(0, 10)),
    st.builds(TrajDone, st.integers(0, 65535), st.integers(0, 10), joints_st),
    st.builds(TrajBegin, st.integers(1, 2), *[st.integers(0, 65535)] * 3),
    st.builds(
        TrajData, st.integers(0, 65535), st.lists(joints_st, min_size=1, max_size=10).map(tuple)
    ),
    st.builds(TrajExec, st.integers(0, 65535), st.integers(0, 65535)),
)

_TYPE_OF = {
    Ack: MsgType.ACK,
    Nak: MsgType.NAK,
    Banner: MsgType.BANNER,
    Status: MsgType.STATUS_REPLY,
    StateEvent: MsgType.STATE,
    TrajDone: MsgType.TRAJ_DONE,
    TrajBegin: MsgType.TRAJ_BEGIN,
    TrajData: MsgType.TRAJ_DATA,
    TrajExec: MsgType.TRAJ_EXEC,
}


@settings(max_examples=200, deadline=None)
@given(payloads_st)
def test_payloads_round_trip(message) -> None:
    payload = message.encode()
    assert len(payload) <= MAX_PAYLOAD
    assert decode_payload(Frame(1, _TYPE_OF[type(message)], payload)) == message


def test_payload_sizes_match_protocol() -> None:
    zeros = (0,) * 6
    assert len(Banner(1, 3, 6, 170, zeros, zeros, zeros, 1000, 10, 30).encode()) == 29
    assert len(Status(3, 0, zeros, 0, 0, 0, 0, 0).encode()) == 20
    assert len(TrajDone(1, 0, zeros).encode()) == 9
    assert len(TrajBegin(2, 3, 10, 1).encode()) == 7
    assert len(TrajData(0, (zeros,) * 10).encode()) == 62


@pytest.mark.parametrize(
    ("msg_type", "payload"),
    [
        (MsgType.ACK, b"\x01"),
        (MsgType.STATUS_REPLY, bytes(19)),
        (MsgType.TRAJ_DATA, bytes(2)),
        (MsgType.TRAJ_DATA, bytes(2 + 6 * 11)[:64]),
        (MsgType.TRAJ_DATA, bytes(9)),
        (MsgType.HOME, b"\x00"),
        (0x42, b""),
    ],
)
def test_bad_payloads_raise(msg_type: int, payload: bytes) -> None:
    with pytest.raises(PayloadError):
        decode_payload(Frame(1, msg_type, payload))


def test_points_crc_is_crc_of_point_bytes() -> None:
    points = [(1, 2, 3, 4, 5, 6), (90, 90, 90, 90, 90, 73)]
    assert points_crc(points) == crc16_ccitt(bytes([1, 2, 3, 4, 5, 6, 90, 90, 90, 90, 90, 73]))
