"""The Braccio firmware in simavr: boot banner, framing errors, resync, NAKs, idempotence.

No motion here (no INITIALIZE), so this module needs no soft start and runs in seconds.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from roboeye.control.frames import (
    Capability,
    ErrorCode,
    MsgType,
    Nak,
    State,
    TrajBegin,
    encode_frame,
)

from .simlink import BRACCIO_ELF, SimFirmware, running

pytestmark = pytest.mark.firmware


@pytest.fixture(scope="module")
def sim() -> Iterator[SimFirmware]:
    with running(BRACCIO_ELF) as firmware:
        yield firmware


def test_boot_banner_reports_version_capabilities_and_capacity(sim: SimFirmware) -> None:
    banner = sim.banner()
    assert banner.protocol_version == 1
    assert banner.capabilities == (
        Capability.POINTWISE | Capability.KEYPOINTS | Capability.WATCHDOG | Capability.SOFT_START
    )
    assert banner.n_joints == 6
    assert banner.max_points == 170
    assert banner.home == (90, 90, 90, 90, 90, 73)
    assert banner.limit_min == (0, 15, 0, 0, 0, 10)
    assert banner.limit_max == (180, 165, 180, 180, 180, 73)
    assert (banner.watchdog_ms, banner.min_delta_t_ms, banner.max_delta_t_ms) == (1000, 10, 30)
    status = sim.status()
    assert status.state == State.NOP
    assert status.free_capacity == 170
    assert status.joints == (90, 90, 90, 90, 90, 10)  # assumed at the release pose


def test_corrupted_frame_is_nakked_and_garbage_resynchronises(sim: SimFirmware) -> None:
    seq = sim.next_seq()
    bad = bytearray(encode_frame(seq, MsgType.STATUS, b""))
    bad[-1] ^= 0x55
    sim.write(bytes(bad))
    nak = Nak.decode(sim.reply(seq).payload)
    assert nak.error == ErrorCode.BAD_CRC
    # A real frame behind garbage with false start bytes is still found.
    seq = sim.next_seq()
    sim.write(b"\x00\xa5\x07\x01\xff\xa5" + encode_frame(seq, MsgType.STATUS, b""))
    assert sim.reply(seq).msg_type == MsgType.STATUS_REPLY


def test_command_errors_are_nakked_with_codes(sim: SimFirmware) -> None:
    assert sim.nak(MsgType.HOME) == Nak(ErrorCode.BAD_STATE, State.NOP)
    assert sim.nak(MsgType.INITIALIZE, b"\x00").error == ErrorCode.BAD_LENGTH
    assert sim.nak(0x18).error == ErrorCode.BAD_TYPE
    begin = TrajBegin(2, 1, 20, 1).encode()
    assert sim.nak(MsgType.TRAJ_BEGIN, begin).error == ErrorCode.BAD_STATE
    assert sim.status().last_error == ErrorCode.BAD_STATE


def test_retransmission_gets_the_stored_reply(sim: SimFirmware) -> None:
    seq = sim.send(MsgType.HOME)
    first = sim.reply(seq)
    sim.request(MsgType.STATUS)  # real-time commands do not disturb the memory
    again = sim.request(MsgType.HOME, seq=seq)
    assert again == first
    assert Nak.decode(again.payload).error == ErrorCode.BAD_STATE
