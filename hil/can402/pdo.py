"""PDO mapping (CiA 301): mapping-entry checks and the packed layout of one PDO."""

from __future__ import annotations

import struct
from dataclasses import dataclass

from hil.can402.objects import ObjectDictionary
from hil.can402.protocol import SdoAbort, SdoAbortCode

MAX_PDO_BITS = 64
MAX_MAPPED = 8


@dataclass(frozen=True)
class Field:
    """One mapped object: index, subindex and struct format character (e.g. 'H', 'i')."""

    index: int
    subindex: int
    fmt: str

    @property
    def mapping(self) -> int:
        """The 32-bit mapping entry (index << 16 | subindex << 8 | bits)."""
        return self.index << 16 | self.subindex << 8 | 8 * struct.calcsize("<" + self.fmt)


class PdoLayout:
    """The packed image of one PDO: fields in order, little-endian, with one struct."""

    def __init__(self, fields: tuple[Field, ...]) -> None:
        self.fields = fields
        self.keys = tuple((f.index, f.subindex) for f in fields)
        self.struct = struct.Struct("<" + "".join(f.fmt for f in fields))
        self.size = self.struct.size


def mapped_field(od: ObjectDictionary, mapping: int, receive: bool) -> Field:
    """The field a mapping entry names, or abort 0x06040041 if it cannot go in this PDO."""
    index, subindex, bits = mapping >> 16, (mapping >> 8) & 0xFF, mapping & 0xFF
    e = od.entries.get((index, subindex))
    ok = (
        e is not None
        and e.pdo_mappable
        and e.format is not None
        and e.size_bits == bits
        and (e.writable if receive else e.readable)
    )
    if not ok or e is None or e.format is None:
        raise SdoAbort(SdoAbortCode.NOT_MAPPABLE)
    return Field(index, subindex, e.format[1:])


def layout(od: ObjectDictionary, map_index: int, receive: bool) -> PdoLayout:
    """The layout currently configured in mapping record map_index (0x1600+ or 0x1A00+)."""
    count = int(od.values[(map_index, 0)])
    fields = tuple(mapped_field(od, int(od.values[(map_index, sub)]), receive) for sub in range(1, count + 1))
    return PdoLayout(fields)


def check_count(od: ObjectDictionary, map_index: int, count: int, receive: bool) -> None:
    """Checks for writing sub0 = count: the entries must be mappable and fit in 64 bits."""
    if count > MAX_MAPPED:
        raise SdoAbort(SdoAbortCode.VALUE_HIGH)
    bits = 0
    for sub in range(1, count + 1):
        mapping = int(od.values[(map_index, sub)])
        mapped_field(od, mapping, receive)
        bits += mapping & 0xFF
    if bits > MAX_PDO_BITS:
        raise SdoAbort(SdoAbortCode.PDO_LENGTH)
