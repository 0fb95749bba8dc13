"""A campaign's results directory: rows appended as flights complete, so a rerun skips what is done.

``OUT/rows.jsonl``     one JSON row per finished flight, appended and flushed as each arrives (the source of truth)
``OUT/manifest.json``  the campaign's name and hash (a rerun with another version of the campaign is refused)
``OUT/results.parquet``, ``OUT/results.csv``   the table, one row per flight, rewritten at the end of each run
                                               (also after Ctrl-C), sorted by flight key

A row is written once per key: a key already in ``rows.jsonl`` is never appended again, whichever worker or run
produced it. A torn last line (the process killed while writing it) is dropped on reading, and its flight rerun.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

__all__ = ["ResultStore"]


class ResultStore:
    def __init__(self, out: str | Path, name: str, digest: str, restart: bool = False):
        from ..config import ConfigError

        self.dir = Path(out)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.rows_path = self.dir / "rows.jsonl"
        man = self.dir / "manifest.json"
        if restart:
            for p in (self.rows_path, self.dir / "results.parquet", self.dir / "results.csv"):
                p.unlink(missing_ok=True)
        if man.exists() and self.rows_path.exists():
            old = json.loads(man.read_text())
            if old.get("hash") != digest:
                raise ConfigError(str(man), "hash", f"{self.dir} holds results of another version of campaign "
                                  f"'{old.get('name')}' ({old.get('hash')}, this one is {digest}): choose another "
                                  "--out, or --restart to discard them")
        man.write_text(json.dumps({"name": name, "hash": digest}) + "\n")
        self.rows: dict[str, dict] = {}
        self._read()
        self._fh = open(self.rows_path, "a", encoding="utf-8")
        self._synced = time.monotonic()

    def _read(self) -> None:
        if not self.rows_path.exists():
            return
        text = self.rows_path.read_text(encoding="utf-8")
        good = 0
        for line in text.splitlines(keepends=True):
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                break
            if not line.endswith("\n"):
                break
            self.rows.setdefault(row["key"], row)
            good += len(line.encode("utf-8"))
        if good != len(text.encode("utf-8")):  # a torn tail: cut it, its flight runs again
            with open(self.rows_path, "r+b") as fh:
                fh.truncate(good)

    def done(self) -> set[str]:
        return set(self.rows)

    def add(self, key: str, row: dict) -> bool:
        """Append ``row`` unless its key is done; False if it was (a duplicate is never counted)."""
        if key in self.rows:
            return False
        self.rows[key] = row
        self._fh.write(json.dumps(row, sort_keys=True) + "\n")
        self._fh.flush()
        if time.monotonic() - self._synced > 1.0:
            os.fsync(self._fh.fileno())
            self._synced = time.monotonic()
        return True

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()

    def write_tables(self) -> list[Path]:
        """results.parquet (pyarrow) and results.csv, one row per finished flight, sorted by key."""
        import pyarrow as pa
        import pyarrow.csv as pacsv
        import pyarrow.parquet as pq

        rows = [self.rows[k] for k in sorted(self.rows)]
        if not rows:
            return []
        cols = sorted({c for r in rows for c in r})
        first = ["key", "scenario", "vehicle", "box", "failure", "seed", "draw"]
        cols = [c for c in first if c in cols] + [c for c in cols if c not in first]
        table = pa.table({c: [r.get(c) for r in rows] for c in cols})
        pq_path, csv_path = self.dir / "results.parquet", self.dir / "results.csv"
        pq.write_table(table, pq_path)
        pacsv.write_csv(table, csv_path)
        return [pq_path, csv_path]
