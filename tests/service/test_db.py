"""SQLite sessions: writers begin IMMEDIATE (one at a time), readers never wait for them."""

from __future__ import annotations

import pytest
from sqlalchemy import text
from sqlalchemy.exc import OperationalError

from app.core.db import make_engine, read_only


def _no_waiting(conn) -> None:
    """Fail at once instead of waiting for a lock (set below SQLAlchemy: no autobegin)."""
    conn.connection.dbapi_connection.execute("PRAGMA busy_timeout = 0")


def test_readers_do_not_wait_for_a_writer_but_writers_do(sqlite_url):
    engine = make_engine(sqlite_url)
    writer = engine.connect()
    writer.begin()  # BEGIN IMMEDIATE: holds the write lock
    writer.execute(text("UPDATE devices SET label = label"))
    try:
        with read_only(engine).connect() as reader:
            _no_waiting(reader)
            with reader.begin():
                assert reader.execute(text("SELECT count(*) FROM trips")).scalar() >= 0
        with engine.connect() as second_writer:
            _no_waiting(second_writer)
            with pytest.raises(OperationalError, match="locked"), second_writer.begin():
                pass
    finally:
        writer.rollback()
        writer.close()
        engine.dispose()
