import numpy as np
import pytest

from hil.record.trace import TraceWriter, read_trace, read_trace_closed


def test_rows_and_columns_round_trip(tmp_path):
    p = tmp_path / "t.arrows"
    with TraceWriter(p, ["a", "b"]) as w:
        for i in range(10):
            w.append((i, 2.0 * i))
        w.write_columns({"a": np.arange(3.0), "b": np.ones(3)})
    d = read_trace(p)
    assert d["a"].tolist() == list(range(10)) + [0, 1, 2]
    assert w.rows_written == 13


def test_blocks_of_rows_round_trip_and_a_wrong_width_is_refused(tmp_path):
    p = tmp_path / "t.arrows"
    with TraceWriter(p, ["a", "b"]) as w:
        w.append_rows(np.arange(6.0).reshape(3, 2))
        w.append((6.0, 7.0))
        w.append_rows(np.arange(8.0, 12.0).reshape(2, 2))
        with pytest.raises(ValueError, match="rows of 3 values for a trace of 2 columns"):
            w.append_rows(np.zeros((4, 3)))
    d = read_trace(p)
    assert d["a"].tolist() == [0, 2, 4, 6, 8, 10]
    assert d["b"].tolist() == [1, 3, 5, 7, 9, 11]


def test_a_truncated_stream_keeps_its_complete_batches(tmp_path):
    p = tmp_path / "t.arrows"
    w = TraceWriter(p, ["a"])
    for i in range(5):
        w.append((float(i),))
    w.flush()
    for i in range(5):
        w.append((float(i),))
    w.flush()  # not closed: as if the process were killed now
    data = p.read_bytes()
    cut = tmp_path / "cut.arrows"
    cut.write_bytes(data[:-10])
    assert read_trace(p)["a"].size == 10
    assert read_trace(cut)["a"].size == 5


def test_not_a_trace(tmp_path):
    p = tmp_path / "x.arrows"
    p.write_bytes(b"hello")
    with pytest.raises(ValueError, match="not a trace"):
        read_trace(p)


def test_closed_tells_a_stream_its_writer_closed_from_one_cut_short(tmp_path):
    p = tmp_path / "t.arrows"
    w = TraceWriter(p, ["a"])
    for batch in range(2):
        for i in range(5):
            w.append((float(batch * 5 + i),))
        w.flush()
    open_bytes = p.read_bytes()  # as a kill leaves it: between batches, no end-of-stream marker
    w.close()
    closed_bytes = p.read_bytes()
    cuts = {"closed": closed_bytes, "between batches": open_bytes, "mid-batch": open_bytes[:-10],
            "mid end marker": closed_bytes[:-4]}  # fmt: skip
    for name, data in cuts.items():
        path = tmp_path / f"{name}.arrows"
        path.write_bytes(data)
        trace, closed = read_trace_closed(path)
        assert closed is (name == "closed"), name
        assert trace["a"].tolist() == list(range(5 if name == "mid-batch" else 10)), name
