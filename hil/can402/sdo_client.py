"""SDO client (CiA 301): expedited and segmented upload/download over a request/response function."""

from __future__ import annotations

import struct
from collections.abc import Callable

from hil.can402.protocol import SdoAbort, SdoAbortCode

MAX_UPLOAD_BYTES = 65536  # a server that keeps sending segments past this is aborted


class SdoClient:
    """request(data) sends an 8-byte SDO request and returns the server's 8-byte response.

    Whatever the server answers, a transfer ends in a value or an SdoAbort (never another exception)."""

    def __init__(self, request: Callable[[bytes], bytes]) -> None:
        self._request = request

    def _exchange(self, data: bytes, index: int, subindex: int) -> bytes:
        response = bytes(self._request(data)).ljust(8, b"\0")  # a short response reads as zeros
        if response[0] == 0x80:
            raise SdoAbort(struct.unpack_from("<I", response, 4)[0], index, subindex)
        return response

    def upload(self, index: int, subindex: int) -> bytes:
        """Read an object's bytes."""
        r = self._exchange(struct.pack("<BHB4x", 0x40, index, subindex), index, subindex)
        if r[0] >> 5 != 2:
            raise SdoAbort(SdoAbortCode.COMMAND_SPECIFIER, index, subindex)
        if r[0] & 0x02:  # expedited
            n = 4 - ((r[0] >> 2) & 0x03) if r[0] & 0x01 else 4
            return bytes(r[4 : 4 + n])
        size = struct.unpack_from("<I", r, 4)[0] if r[0] & 0x01 else None
        data = bytearray()
        toggle = 0
        while True:
            r = self._exchange(bytes([0x60 | toggle << 4]) + bytes(7), index, subindex)
            if r[0] >> 5 != 0 or (r[0] >> 4) & 0x01 != toggle:
                raise SdoAbort(SdoAbortCode.TOGGLE_BIT, index, subindex)
            data += r[1 : 8 - ((r[0] >> 1) & 0x07)]
            toggle ^= 1
            if r[0] & 0x01:
                break
            if len(data) > MAX_UPLOAD_BYTES:
                raise SdoAbort(SdoAbortCode.LENGTH_HIGH, index, subindex)
        if size is not None and size != len(data):
            raise SdoAbort(SdoAbortCode.LENGTH_MISMATCH, index, subindex)
        return bytes(data)

    def download(self, index: int, subindex: int, data: bytes) -> None:
        """Write an object's bytes (expedited up to 4 bytes, segmented above)."""
        if len(data) <= 4:
            command = 0x23 | ((4 - len(data)) << 2)
            self._exchange(struct.pack("<BHB", command, index, subindex) + data.ljust(4, b"\0"), index, subindex)
            return
        self._exchange(struct.pack("<BHBI", 0x21, index, subindex, len(data)), index, subindex)
        toggle = 0
        for offset in range(0, len(data), 7):
            chunk = data[offset : offset + 7]
            last = offset + 7 >= len(data)
            command = toggle << 4 | (7 - len(chunk)) << 1 | int(last)
            r = self._exchange(bytes([command]) + chunk.ljust(7, b"\0"), index, subindex)
            if r[0] >> 5 != 1 or (r[0] >> 4) & 0x01 != toggle:
                raise SdoAbort(SdoAbortCode.TOGGLE_BIT, index, subindex)
            toggle ^= 1

    def read(self, index: int, subindex: int, fmt: str) -> int:
        """Read a numeric object with struct format fmt (e.g. 'H', 'i')."""
        data = self.upload(index, subindex)
        if len(data) != struct.calcsize("<" + fmt):
            raise SdoAbort(SdoAbortCode.LENGTH_MISMATCH, index, subindex)
        return struct.unpack("<" + fmt, data)[0]

    def write(self, index: int, subindex: int, value: int, fmt: str) -> None:
        """Write a numeric object with struct format fmt."""
        self.download(index, subindex, struct.pack("<" + fmt, value))
