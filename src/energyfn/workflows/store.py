"""The screen's store: one row per contingency in SQLite (``results.sqlite`` in the output
folder), committed as it arrives, so an interrupted screen resumes without recomputing or
duplicating anything; a store of other inputs, or of an older contingency naming, is
refused."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import numpy as np

from ..errors import ParameterError


NAMING = 2      # contingency naming: 2 = one name per circuit (``fault7_trip7-8c2``)


class Store:
    """One row per contingency in SQLite (``results.sqlite`` in the output folder); every
    row is committed as it arrives."""

    def __init__(self, folder: Path, meta: dict, resume: bool):
        from ..outputs import writable_dir

        writable_dir(folder)
        self.path = folder / "results.sqlite"
        if self.path.exists() and not resume:
            raise ParameterError(f"{self.path} exists: pass --resume to continue that screen, "
                                 f"or choose another --out")
        try:
            self.db = sqlite3.connect(self.path)
            self.db.execute("CREATE TABLE IF NOT EXISTS meta (k TEXT PRIMARY KEY, v TEXT)")
            self.db.execute("CREATE TABLE IF NOT EXISTS results (key TEXT PRIMARY KEY, row TEXT)")
            self.db.execute("CREATE TABLE IF NOT EXISTS confirm (key TEXT PRIMARY KEY, row TEXT)")
            old = dict(self.db.execute("SELECT k, v FROM meta").fetchall())
        except sqlite3.Error as exc:
            raise self._unreadable(exc) from None
        mj = json.dumps(meta, sort_keys=True)
        if old and old.get("meta") != mj:
            self._refuse_old_naming(old.get("meta"), meta)
            raise ParameterError(f"{self.path} holds a screen with other inputs ({old.get('meta')}); "
                                 f"choose another --out")
        self._write("INSERT OR IGNORE INTO meta VALUES ('meta', ?)", (mj,))

    def _refuse_old_naming(self, stored: str | None, meta: dict) -> None:
        """A store from before NAMING (version 1: a trip A-B took out every parallel
        circuit, and the list had one line per bus pair) cannot be resumed: its rows are of
        other contingencies under the same names."""
        try:
            was = json.loads(stored or "{}")
        except ValueError:
            return
        if isinstance(was, dict) and was.get("naming", 1) != meta.get("naming"):
            raise ParameterError(f"{self.path} holds a screen with contingency naming version "
                                 f"{was.get('naming', 1)} (a trip took out every parallel "
                                 f"circuit); this version names each circuit (version "
                                 f"{meta.get('naming')}): start a new screen in another --out")

    def _unreadable(self, exc) -> ParameterError:
        return ParameterError(f"{self.path}: not a readable screen store ({exc}); remove it to "
                              f"start over, or choose another --out")

    def _write(self, sql: str, args) -> None:
        from ..errors import OutputError

        try:
            self.db.execute(sql, args)
            self.db.commit()
        except (sqlite3.OperationalError, OSError) as exc:   # full disk, read-only: before
            raise OutputError(f"cannot write: {exc}", path=str(self.path)) from None
        except sqlite3.DatabaseError as exc:                  # its parent class (corrupt)
            raise self._unreadable(exc) from None

    def done(self, table: str = "results") -> dict:
        try:
            rows = self.db.execute(f"SELECT key, row FROM {table}").fetchall()
        except sqlite3.Error as exc:
            raise self._unreadable(exc) from None
        out = {}
        for k, v in rows:
            try:
                out[k] = json.loads(v)
            except (TypeError, ValueError):
                raise ParameterError(f"{self.path}: the stored row {k!r} of '{table}' is not "
                                     f"valid JSON; remove the store to start over") from None
        return out

    def put(self, key: str, row: dict, table: str = "results") -> None:
        self._write(f"INSERT OR IGNORE INTO {table} VALUES (?, ?)",
                    (key, json.dumps(row, default=_jsonable)))

    def close(self) -> None:
        self.db.close()


def _jsonable(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    return str(v)
