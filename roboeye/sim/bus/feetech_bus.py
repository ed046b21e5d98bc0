"""A chain of Feetech STS3215s answering the SCS/STS protocol (Feetech's FT-SCS
communication protocol): PING 0x01, READ 0x02, WRITE 0x03, REG_WRITE 0x04, ACTION 0x05,
SYNC_READ 0x82 and SYNC_WRITE 0x83.

- Response Status Level(8): 0 answers PING and READ only, 1 every instruction; a broadcast
  is answered only for SYNC_READ (each servo named, in turn).
- The status byte of a reply is the servo's Servo Status(65).
- A reply comes from the ID the instruction addressed, also when it wrote a new ID.
- A packet whose checksum fails is ignored.
"""

from __future__ import annotations

from roboeye.sim.bus.chain import BusChain
from roboeye.sim.bus.feetech_packet import BROADCAST_ID, Packet, PacketReader, encode
from roboeye.sim.bus.feetech_servo import FeetechServo
from roboeye.sim.bus.servo import Servo

PING, READ, WRITE, REG_WRITE, ACTION, SYNC_READ, SYNC_WRITE = 0x01, 0x02, 0x03, 0x04, 0x05, \
    0x82, 0x83


class FeetechChain(BusChain):
    PROTOCOL = "feetech"

    SERVO_CLASS = FeetechServo
    READER_CLASS = PacketReader
    BROADCAST_ID = BROADCAST_ID

    @staticmethod
    def _status(servo: FeetechServo, params: bytes = b"", reply_id: int | None = None) -> bytes:
        return encode(servo.servo_id if reply_id is None else reply_id, servo.status_byte,
                      params)

    def _intact(self, packet: Packet) -> bool:
        return packet.checksum_ok

    def _addressed(self, servo: Servo, packet: Packet, now: float) -> list[bytes]:
        assert isinstance(servo, FeetechServo)
        inst, params = packet.instruction, packet.params
        data = self._unicast(servo, inst, params, now)
        if data is None:
            return []
        if inst in (PING, READ) or servo.table.get("response_status_level") >= 1:
            # from the ID addressed, even when the write changed it
            return [self._status(servo, data, reply_id=packet.servo_id)]
        return []

    def _unicast(self, servo: FeetechServo, inst: int, params: bytes,
                 now: float) -> bytes | None:
        """The reply's parameters, or None when the servo does not answer."""
        if inst == PING:
            return b""
        if inst == READ:
            if len(params) != 2:
                return None
            data = servo.table.read(params[0], params[1])
            return data if data is not None else None
        if inst in (WRITE, REG_WRITE) and len(params) >= 2:
            if inst == REG_WRITE:
                servo.registered = (params[0], bytes(params[1:]))
                servo.advance(now)
            else:
                servo.write(params[0], params[1:], now)  # a refused write is ignored
            return b""
        if inst == ACTION:
            if servo.registered is not None:
                address, data = servo.registered
                servo.registered = None
                servo.write(address, data, now)
            return b""
        return None

    def _broadcast(self, inst: int, params: bytes, now: float) -> list[bytes]:
        if inst in (WRITE, REG_WRITE, ACTION):
            for servo in self.listeners(now):
                self._unicast(servo, inst, params, now)  # type: ignore[arg-type]
            return []
        if inst not in (SYNC_READ, SYNC_WRITE) or len(params) < 2:
            return []
        address, length = params[0], params[1]
        body = params[2:]
        if inst == SYNC_READ:
            replies = []
            for servo_id in body:
                servo = self.answering(servo_id, now)
                data = servo.table.read(address, length) if servo is not None else None
                if data is not None:
                    replies.append(self._status(servo, data))  # type: ignore[arg-type]
            return replies
        for at in range(0, len(body) - length, length + 1):
            servo = self.answering(body[at], now)
            if servo is not None:
                servo.write(address, body[at + 1: at + 1 + length], now)
        return []
