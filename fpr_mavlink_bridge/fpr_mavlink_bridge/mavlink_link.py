"""The relay's MAVLink link: a pymavlink connection polled without blocking, with counters."""

from __future__ import annotations

import os

# pymavlink picks MAVLink 1 or 2 when first imported; this relay speaks MAVLink 2 only.
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from fpr_mavlink_bridge.px4_events import signature_ok  # noqa: E402
from fpr_mavlink_bridge.relay_config import (  # noqa: E402
    ConfigError,
    _require_mavlink2,
    parse_connection,
)

# a lost serial device (USB adapter unplugged) is reopened after this delay [s], doubled after
# each failed attempt up to the maximum: quick after a glitch, no busy loop when it stays away
SERIAL_REOPEN_FIRST_S = 0.1
SERIAL_REOPEN_MAX_S = 2.0


# --- the MAVLink link -------------------------------------------------------------------------
def sign_and_refuse_unsigned(conn, signing_key: bytes, parameter: str = "signing_key_file") -> None:
    """MAVLink 2 signing on pymavlink connection `conn` (the relay's link, the emulated PX4's
    endpoint): outgoing packets signed, unsigned and badly signed ones refused and counted in
    conn.mav.signing.reject_count (a callback that refuses everything makes pymavlink count
    them instead of dropping them silently). ConfigError naming `parameter` for a bad key."""
    if len(signing_key) != 32:
        raise ConfigError(f"{parameter}: key must be 32 bytes, got {len(signing_key)}")
    conn.setup_signing(
        signing_key, sign_outgoing=True, allow_unsigned_callback=lambda _mav, _id: False
    )


class MavlinkLink:
    """A pymavlink connection polled without blocking, with counters for what went wrong.

    Robust parsing is on, so garbage becomes BAD_DATA (counted) instead of an exception. On UDP a
    datagram holds whole frames, so bytes left over after parsing one datagram are a truncated
    frame: they are dropped instead of being glued to the next datagram (which would corrupt
    valid packets behind it).
    """

    def __init__(
        self,
        connection: str,
        source_system: int,
        source_component: int,
        signing_key: bytes | None = None,
    ) -> None:
        _require_mavlink2()
        device, baud = parse_connection(connection)
        kwargs = {"baud": baud} if baud is not None else {}
        try:
            self.conn = mavutil.mavlink_connection(
                device,
                source_system=source_system,
                source_component=source_component,
                robust_parsing=True,
                **kwargs,
            )
        except Exception as exc:  # pymavlink raises OSError, SerialException, ValueError...
            raise ConfigError(f"connection = {connection!r}: cannot open: {exc}") from None
        self.conn.mav.robust_parsing = True
        self.connection = connection
        self.is_udp = isinstance(self.conn, mavutil.mavudp)
        self.signing = signing_key is not None
        if signing_key is not None:
            sign_and_refuse_unsigned(self.conn, signing_key)
        self.unknown_signature_rejected = 0
        self.bad_data_count = 0
        self.last_bad_data_reason = ""
        self.truncated_frame_count = 0
        self.io_error_count = 0
        self.last_io_error = ""
        self.messages_received = 0
        self.messages_sent = 0
        # serial only: the device failed (read/write error), its port is closed and reopened
        # by reopen_if_due; nothing is read or written meanwhile
        self.is_serial = isinstance(self.conn, mavutil.mavserial)
        self.device_lost = False
        self.reopen_count = 0
        self.reopen_attempt_count = 0
        self._reopen_delay_s = SERIAL_REOPEN_FIRST_S
        self._next_reopen_s: float | None = None

    @property
    def signature_rejected_count(self) -> int:
        """Packets dropped for a missing or wrong signature (0 when signing is off)."""
        if not self.signing:
            return 0
        return int(self.conn.mav.signing.reject_count) + self.unknown_signature_rejected

    def signed_if_signing(self, msg) -> bool:
        """On a signed link, whether a message outside the dialect (pymavlink checks none:
        PX4's EVENT) is validly signed; it is dropped and counted otherwise."""
        if not self.signing or msg.get_msgId() >= 0:
            return True
        if signature_ok(msg.get_msgbuf(), self.conn.mav.signing.secret_key):
            return True
        self.unknown_signature_rejected += 1
        return False

    @property
    def mav_count(self) -> int:
        return int(self.conn.mav_count)

    @property
    def mav_loss(self) -> int:
        return int(self.conn.mav_loss)

    def wait_readable(self, timeout_s: float) -> bool:
        """Until something can be read or `timeout_s` [s] has passed; True when readable."""
        import select

        fd = getattr(self.conn, "fd", None)
        if fd is None or self.device_lost:
            return False
        try:
            return bool(select.select([fd], [], [], max(0.0, timeout_s))[0])
        except (OSError, ValueError):
            return False

    def poll(self, max_datagrams: int = 256) -> list:
        """Read what is waiting (bounded), return the valid messages."""
        out = []
        mav = self.conn.mav
        for _ in range(max_datagrams):
            if self.device_lost:
                break
            try:
                data = self.conn.recv(4096)
            except OSError as exc:
                self.io_error_count += 1
                self.last_io_error = f"receive failed: {exc}"
                self._device_failed()
                break
            if not data:
                break
            try:
                msgs = mav.parse_buffer(data) or []
            except Exception as exc:  # robust parsing should prevent this; never crash on input
                msgs = []
                self.bad_data_count += 1
                self.last_bad_data_reason = f"parser error: {exc}"
                self._reset_parser()
            if self.is_udp and mav.buf_len() > 0:
                self.truncated_frame_count += 1
                self._reset_parser()
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    self.bad_data_count += 1
                    self.last_bad_data_reason = str(getattr(m, "reason", "bad data"))
                    continue
                self.conn.post_message(m)
                self.messages_received += 1
                out.append(m)
        return out

    def _reset_parser(self) -> None:
        mav = self.conn.mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavutil.mavlink.HEADER_LEN_V1 + 2

    def send(self, msg) -> bool:
        """Encode and write one message; False (and counted) if the OS refused it, False while a
        serial device is lost."""
        if self.device_lost:
            return False
        try:
            self.conn.mav.send(msg)
        except OSError as exc:
            self.io_error_count += 1
            self.last_io_error = f"send failed: {exc}"
            self._device_failed()
            return False
        if self.is_serial and self.conn.portdead:  # pymavlink's write swallows the error
            self.io_error_count += 1
            self.last_io_error = f"send failed: device {self.conn.device} is dead"
            self._device_failed()
            return False
        self.messages_sent += 1
        return True

    def _device_failed(self) -> None:
        """A serial device that errs is gone (unplugged) until reopened: close it, so that the
        kernel can hand the same name to the adapter when it comes back."""
        if not self.is_serial or self.device_lost:
            return
        self.device_lost = True
        self._reopen_delay_s = SERIAL_REOPEN_FIRST_S
        self._next_reopen_s = None
        try:
            self.conn.port.close()
        except Exception:
            pass

    def reopen_if_due(self, now: float) -> bool:
        """Try to reopen a lost serial device when its back-off delay has passed (delays
        SERIAL_REOPEN_FIRST_S doubling to SERIAL_REOPEN_MAX_S); True when it was reopened."""
        if not self.device_lost:
            return False
        if self._next_reopen_s is None:
            self._next_reopen_s = now + self._reopen_delay_s
        if now < self._next_reopen_s:
            return False
        import serial  # pyserial, as pymavlink's mavserial opens it

        self.reopen_attempt_count += 1
        try:
            port = serial.Serial(
                self.conn.device, self.conn.baud, timeout=0, dsrdtr=False, rtscts=False
            )
        except (OSError, ValueError) as exc:
            self.last_io_error = f"reopen of {self.conn.device} failed: {exc}"
            self._reopen_delay_s = min(2.0 * self._reopen_delay_s, SERIAL_REOPEN_MAX_S)
            self._next_reopen_s = now + self._reopen_delay_s
            return False
        self.conn.port, self.conn.fd, self.conn.portdead = port, port.fileno(), False
        self._reset_parser()
        self.device_lost = False
        self.reopen_count += 1
        return True

    def close(self) -> None:
        try:
            self.conn.close()
        except Exception:
            pass
