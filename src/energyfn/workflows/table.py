"""A small table: rows of plain values with ``to_pandas`` and ``to_csv`` (the batch
assessment's and the screen's ranking)."""

from __future__ import annotations

import csv
from dataclasses import dataclass

from ..errors import ParameterError


@dataclass(frozen=True)
class ResultTable:
    """Rows of plain values (one dict per row), with ``to_pandas`` and ``to_csv``."""

    rows: tuple[dict, ...]
    columns: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.rows)

    def __iter__(self):
        return iter(self.rows)

    def column(self, name: str) -> list:
        return [r.get(name) for r in self.rows]

    def to_pandas(self):
        try:
            import pandas as pd
        except ImportError as exc:   # pragma: no cover - pandas is optional
            raise ParameterError("to_pandas needs pandas (pip install pandas)") from exc
        return pd.DataFrame(list(self.rows), columns=list(self.columns))

    def to_csv(self, path) -> None:
        from ..outputs import write_atomic

        def write(fh):
            w = csv.writer(fh)
            w.writerow(self.columns)
            for r in self.rows:
                w.writerow(["" if r.get(c) is None else
                            (repr(r[c]) if isinstance(r[c], float) else r[c])
                            for c in self.columns])

        write_atomic(path, write)
