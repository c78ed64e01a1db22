"""Bytes -> MAVLink messages, the one frame parser of both sides: the planner's links
(adapters/mavlink) and the fake autopilots (sitl/links.py). pymavlink is only the codec (MAVLink
2, ardupilotmega dialect); garbage is counted, never raised, so a forged or noisy link cannot
crash either side.

A well-framed frame of a message id the dialect does not define (PX4 1.16 sends EVENT, 410,
LINK_NODE_STATUS, 8, CURRENT_MODE, 436 and others that pymavlink's ardupilotmega does not have) is
not malformed: it is counted in ``unknown_frames``, not in ``bad_frames``. Its fields and its CRC
cannot be checked without the definition, so it is never read; a caller that wants to know who
sent it (``keep_unknown``) gets it with its header (system, component) and its bytes, for the
same source and signature checks as any frame.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink


def is_unknown(msg) -> bool:
    """A frame of a message id the dialect does not define (``FrameParser.feed(keep_unknown=True)``)."""
    return isinstance(msg, mavlink.MAVLink_unknown)


def _with_header(msg: mavlink.MAVLink_unknown) -> mavlink.MAVLink_unknown:
    # pymavlink returns an unknown frame before it sets the header; restore it from the frame's bytes
    buf = bytes(msg.get_msgbuf())
    if buf[0] == mavlink.PROTOCOL_MARKER_V2:
        msg._header = mavlink.MAVLink_header(buf[7] | buf[8] << 8 | buf[9] << 16, buf[2], buf[3], buf[1],
                                             buf[4], buf[5], buf[6])
    else:
        msg._header = mavlink.MAVLink_header(buf[5], 0, 0, buf[1], buf[2], buf[3], buf[4])
    return msg


class FrameParser:
    """Bytes in, valid MAVLink messages out; anything malformed is counted in ``bad_frames`` and
    dropped, frames of ids the dialect does not define in ``unknown_frames`` (module docstring)."""

    def __init__(self) -> None:
        self._mav = self._new()
        self.bad_frames = 0
        self.unknown_frames = 0

    @staticmethod
    def _new() -> mavlink.MAVLink:
        mav = mavlink.MAVLink(None)
        mav.robust_parsing = True
        return mav

    def feed(self, data: bytes, datagram: bool = False, *, keep_unknown: bool = False) -> list:
        """Parse bytes; ``datagram``: the bytes are one UDP packet, so nothing carries over.
        ``keep_unknown``: return frames of unknown ids too (``is_unknown``), with their headers."""
        try:
            msgs = self._mav.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - pymavlink raises on some malformed frames
            self.bad_frames += 1
            self._mav = self._new()
            return []
        if datagram and self._mav.buf_len() > 0:
            self.bad_frames += 1          # a truncated frame at the end of a datagram never completes
            self._mav = self._new()
        good = []
        for m in msgs:
            if is_unknown(m):
                self.unknown_frames += 1
                if keep_unknown:
                    good.append(_with_header(m))
            elif m.get_type() == "BAD_DATA" or m.get_msgId() < 0:
                self.bad_frames += 1
            else:
                good.append(m)
        return good
