"""The shipped EDS: what the drive builds from it is what an independent master (canopen) reads."""

from __future__ import annotations

import canopen
import pytest

from hil.can402.objects import EDS_PATH, ObjectDictionary, load_eds
from hil.can402.protocol import SdoAbort, SdoAbortCode


def _canopen_entries(node_id: int) -> dict[tuple[int, int], object]:
    od = canopen.import_od(str(EDS_PATH), node_id=node_id)
    out = {}
    for obj in od.values():
        if isinstance(obj, canopen.objectdictionary.ODVariable):
            out[(obj.index, 0)] = obj
        else:
            for var in obj.values():
                out[(var.index, var.subindex)] = var
    return out


@pytest.mark.parametrize("node_id", [1, 5, 127])
def test_eds_agrees_with_canopen(node_id: int) -> None:
    ours = load_eds(node_id)
    theirs = _canopen_entries(node_id)
    assert set(ours) == set(theirs)
    for key, e in ours.items():
        var = theirs[key]
        assert e.data_type == var.data_type, key
        assert e.default == var.default, key
        assert e.readable == var.readable and e.writable == var.writable, key
        assert e.pdo_mappable == var.pdo_mappable, key
        assert (e.low, e.high) == (var.min, var.max), key


def test_cia402_objects_present_with_their_types() -> None:
    od = ObjectDictionary(load_eds(3))
    types = {0x6040: 0x06, 0x6041: 0x06, 0x6060: 0x02, 0x6061: 0x02, 0x6071: 0x03, 0x6072: 0x06,
             0x6077: 0x03, 0x6064: 0x04, 0x606C: 0x04, 0x6007: 0x03, 0x1017: 0x06}
    for index, data_type in types.items():
        assert od.entry(index, 0).data_type == data_type
    assert od.values[(0x1800, 1)] == 0x183 and od.values[(0x1400, 1)] == 0x203


def test_missing_entries_abort() -> None:
    od = ObjectDictionary(load_eds(3))
    with pytest.raises(SdoAbort) as info:
        od.entry(0x1018, 5)
    assert info.value.code == SdoAbortCode.NO_SUBINDEX
    with pytest.raises(SdoAbort) as info:
        od.entry(0x1234, 0)
    assert info.value.code == SdoAbortCode.NO_OBJECT
