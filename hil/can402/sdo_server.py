"""SDO server (CiA 301): expedited and segmented upload/download; block transfer is refused."""

from __future__ import annotations

import struct
from collections.abc import Callable

from hil.can402.protocol import SdoAbort, SdoAbortCode

_HEADER = struct.Struct("<BHB")


def abort_frame(index: int, subindex: int, code: int) -> bytes:
    """The 8 data bytes of an SDO abort."""
    return struct.pack("<BHBI", 0x80, index, subindex, code)


class SdoServer:
    """One node's SDO server. `handle` takes a request's data and returns the response's (or None).

    read(index, subindex) -> bytes and write(index, subindex, data) raise SdoAbort to refuse;
    on_malformed() is called for each request that was not a valid SDO command.
    """

    def __init__(
        self,
        read: Callable[[int, int], bytes],
        write: Callable[[int, int, bytes], None],
        on_malformed: Callable[[], None],
    ) -> None:
        self._read = read
        self._write = write
        self._on_malformed = on_malformed
        self._reset_transfer()

    def _reset_transfer(self) -> None:
        self._mode: str | None = None  # "upload" or "download" while segmented
        self._index = 0
        self._subindex = 0
        self._buffer = bytearray()
        self._size: int | None = None
        self._toggle = 0

    def handle(self, data: bytes) -> bytes | None:
        if len(data) != 8:
            self._on_malformed()
            padded = bytes(data[:8]).ljust(8, b"\0")
            _, index, subindex = _HEADER.unpack_from(padded)
            self._reset_transfer()
            return abort_frame(index, subindex, SdoAbortCode.COMMAND_SPECIFIER)
        command = data[0]
        ccs = command >> 5
        if ccs == 4:  # abort from the client: drop the transfer, no answer
            self._reset_transfer()
            return None
        try:
            if ccs == 1:
                return self._initiate_download(command, data)
            if ccs == 0:
                return self._download_segment(command, data)
            if ccs == 2:
                return self._initiate_upload(data)
            if ccs == 3:
                return self._upload_segment(command)
            if ccs not in (5, 6):  # 5, 6 are block transfers: valid but not supported
                self._on_malformed()
            raise SdoAbort(SdoAbortCode.COMMAND_SPECIFIER, *_HEADER.unpack_from(data)[1:])
        except SdoAbort as exc:
            self._reset_transfer()
            return abort_frame(exc.index, exc.subindex, exc.code)

    def _initiate_download(self, command: int, data: bytes) -> bytes:
        _, index, subindex = _HEADER.unpack_from(data)
        self._reset_transfer()
        expedited, size_given = command & 0x02, command & 0x01
        if expedited:
            n = 4 - ((command >> 2) & 0x03) if size_given else 4
            self._call_write(index, subindex, bytes(data[4 : 4 + n]))
        else:
            self._mode = "download"
            self._index, self._subindex = index, subindex
            self._size = struct.unpack_from("<I", data, 4)[0] if size_given else None
        return struct.pack("<BHBI", 0x60, index, subindex, 0)

    def _call_write(self, index: int, subindex: int, payload: bytes) -> None:
        try:
            self._write(index, subindex, payload)
        except SdoAbort as exc:
            raise SdoAbort(exc.code, index, subindex) from None

    def _download_segment(self, command: int, data: bytes) -> bytes:
        if self._mode != "download":
            self._on_malformed()
            raise SdoAbort(SdoAbortCode.COMMAND_SPECIFIER)
        toggle = (command >> 4) & 0x01
        if toggle != self._toggle:
            raise SdoAbort(SdoAbortCode.TOGGLE_BIT, self._index, self._subindex)
        n = 7 - ((command >> 1) & 0x07)
        self._buffer += data[1 : 1 + n]
        response = bytes([0x20 | (toggle << 4)]) + bytes(7)
        self._toggle ^= 1
        if command & 0x01:
            index, subindex, payload, size = self._index, self._subindex, bytes(self._buffer), self._size
            self._reset_transfer()
            if size is not None and size != len(payload):
                raise SdoAbort(SdoAbortCode.LENGTH_MISMATCH, index, subindex)
            self._call_write(index, subindex, payload)
        return response

    def _initiate_upload(self, data: bytes) -> bytes:
        _, index, subindex = _HEADER.unpack_from(data)
        self._reset_transfer()
        try:
            payload = self._read(index, subindex)
        except SdoAbort as exc:
            raise SdoAbort(exc.code, index, subindex) from None
        if len(payload) <= 4:
            command = 0x43 | ((4 - len(payload)) << 2)
            return struct.pack("<BHB", command, index, subindex) + payload.ljust(4, b"\0")
        self._mode = "upload"
        self._index, self._subindex = index, subindex
        self._buffer = bytearray(payload)
        return struct.pack("<BHBI", 0x41, index, subindex, len(payload))

    def _upload_segment(self, command: int) -> bytes:
        if self._mode != "upload":
            self._on_malformed()
            raise SdoAbort(SdoAbortCode.COMMAND_SPECIFIER)
        toggle = (command >> 4) & 0x01
        if toggle != self._toggle:
            raise SdoAbort(SdoAbortCode.TOGGLE_BIT, self._index, self._subindex)
        chunk = bytes(self._buffer[:7])
        del self._buffer[:7]
        last = not self._buffer
        response = bytes([(toggle << 4) | ((7 - len(chunk)) << 1) | int(last)]) + chunk.ljust(7, b"\0")
        self._toggle ^= 1
        if last:
            self._reset_transfer()
        return response
