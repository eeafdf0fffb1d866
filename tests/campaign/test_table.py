"""The results table: per-trial fragments, folded into one Parquet file with typed columns."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from coopmanip.campaign.table import ResultsTable, read_table, rows_to_table


def _row(i: int, **extra):
    return {"campaign": "c", "trial_id": f"t{i}", "point": i, "label": f"p{i}",
            "seed_index": 0, "seed": 100 + i, "status": "ok", "error": "",
            "wall_time_s": 0.25 * i, "metric.ok_flag": i % 2 == 0, **extra}  # fmt: skip


def test_fragments_keep_every_value_and_fold_into_typed_columns(tmp_path):
    table = ResultsTable(tmp_path)
    table.append(_row(0, **{"metric.x": 1.5, "metric.n": 3, "metric.none": None}))
    table.append(_row(1, **{"metric.x": np.float64(2.5), "metric.n": np.int64(4),
                            "param.graph": "ring", "metric.none": None}))  # fmt: skip
    frags = sorted((tmp_path / "fragments").iterdir())
    assert [p.suffix for p in frags] == [".json", ".json"]
    assert json.loads(frags[0].read_text())["metric.n"] == 3
    # readable before any compaction, and the same after it
    before = read_table(tmp_path).sort_values("trial_id").reset_index(drop=True)
    assert table.compact() == 2
    assert not list((tmp_path / "fragments").iterdir())
    after = pd.read_parquet(tmp_path / "results.parquet")
    pd.testing.assert_frame_equal(before[after.columns], after, check_like=False)
    schema = pq.read_schema(tmp_path / "results.parquet")
    kinds = {n: str(schema.field(n).type) for n in schema.names}
    assert kinds["metric.n"] == "int64" and kinds["point"] == "int64"
    assert kinds["metric.x"] == "double" and kinds["metric.ok_flag"] == "bool"
    assert kinds["param.graph"] == "string" and kinds["metric.none"] == "double"
    assert after["metric.x"].tolist() == [1.5, 2.5]
    assert after["param.graph"].isna().tolist() == [True, False]  # absent from row 0


def test_a_parquet_fragment_of_an_earlier_version_is_folded_in(tmp_path):
    table = ResultsTable(tmp_path)
    (tmp_path / "fragments").mkdir(parents=True)
    pq.write_table(rows_to_table([_row(7)]), tmp_path / "fragments" / "t7.parquet")
    table.append(_row(8))
    assert set(table.rows()) == {"t7", "t8"}
    assert table.compact() == 2
    assert sorted(pd.read_parquet(tmp_path / "results.parquet")["seed"]) == [107, 108]


def test_a_file_that_is_not_a_fragment_is_dropped_by_the_writer(tmp_path):
    table = ResultsTable(tmp_path)
    table.append(_row(1))
    (tmp_path / "fragments" / "junk.json").write_text("[1, 2]")
    assert table.compact() == 1
    assert not (tmp_path / "fragments" / "junk.json").exists()


def test_a_slow_compaction_is_repeated_less_often(monkeypatch):
    """The sweep compacts every ``compact_every`` s of wall time, but a compaction that
    takes long (it rewrites the whole table) is repeated at most every
    ``COMPACT_SHARE`` times its own duration."""
    import types
    from collections import Counter

    from coopmanip.campaign import sweep as sw

    clock = [0.0]
    monkeypatch.setattr(sw, "time", types.SimpleNamespace(monotonic=lambda: clock[0]))
    monkeypatch.setattr(sw, "_row", lambda task, outcome, out: {"status": "ok"})
    table = types.SimpleNamespace(append=lambda row: None)

    def outcomes(n):
        for i in range(n):
            clock[0] += 1.0  # a trial finishes every second
            yield i, None

    def run(cost: float) -> int:
        calls = []

        def compact():
            calls.append(clock[0])
            clock[0] += cost

        clock[0] = 0.0
        sw._record(outcomes(400), None, table, Counter(), [], None, 400, compact, 5.0)
        return len(calls)

    fast, slow = run(0.01), run(4.0)
    assert 60 <= fast <= 70  # every 5 s of the 400 s: a cheap compaction keeps the cadence
    # a 4 s compaction: every max(5, 20 x 4) = 80 s, so about 400 / (80 + 4) times
    assert 4 <= slow <= 5 and slow < fast / 10
