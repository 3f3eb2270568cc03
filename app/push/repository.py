"""The queries of push sessions and messages."""

from __future__ import annotations

from datetime import datetime
from typing import NamedTuple

from sqlalchemy import Connection, Engine, and_, bindparam, case, delete, func, or_, select, update
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session, aliased

from app.core.db import utcnow
from app.devices.models import Device
from app.push.models import PushMessage, PushSecret, PushSession, SessionStatus
from app.trips import repository as trips_repository

# -- a message's fast path: statements built once, run on a DBAPI cursor (:class:`FastLane`);
# the slow path below handles what it does not (a new part, a late message), in a session

_secrets, _devices = PushSecret.__table__, Device.__table__
_sessions, _messages = PushSession.__table__, PushMessage.__table__
_latest = aliased(PushSession.__table__, name="latest")
_earlier = aliased(PushSession.__table__, name="earlier")

#: The device of a live secret, and its session's latest part (if any), with the highest
#: messageId of the parts before it: what a message needs to be placed, in one query.
_LOOKUP = (
    select(_secrets.c.device_id, _latest.c.id, _latest.c.part, _latest.c.status,
           _latest.c.trip_id, _latest.c.first_time_ns, _latest.c.last_time_ns,
           select(func.max(_earlier.c.max_message_id))
           .where(_earlier.c.device_id == _secrets.c.device_id,
                  _earlier.c.session_key == bindparam("key"),
                  _earlier.c.part < _latest.c.part).scalar_subquery())
    .select_from(
        _secrets.join(_devices, _devices.c.id == _secrets.c.device_id).outerjoin(
            _latest, and_(
                _latest.c.device_id == _secrets.c.device_id,
                _latest.c.session_key == bindparam("key"),
                _latest.c.part == select(func.max(_sessions.c.part)).where(
                    _sessions.c.device_id == _secrets.c.device_id,
                    _sessions.c.session_key == bindparam("key")).scalar_subquery())))
    .where(_secrets.c.secret_hash == bindparam("hash"), _secrets.c.revoked_at.is_(None),
           _devices.c.revoked_at.is_(None))
)


class Placement(NamedTuple):
    """What :func:`placement` found: the device of the secret, and its session's latest part
    (``part_id`` None when the session has none yet)."""

    device_id: str
    part_id: str | None
    part: int | None
    status: str | None
    trip_id: str | None
    first_time_ns: int | None
    last_time_ns: int | None
    #: The highest messageId of the parts before the latest (None: it is the first).
    earlier_max_message_id: int | None


#: RETURNING tells whether the row went in (rowcount is not reliable for every driver here).
_INSERT_MESSAGE = {
    "sqlite": sqlite.insert(_messages).values(
        {c: bindparam(c) for c in _messages.c.keys()}).on_conflict_do_nothing()
    .returning(_messages.c.message_id),
    # received by the database's clock (as :func:`now` says)
    "postgresql": postgresql.insert(_messages).values(
        {c: bindparam(c) for c in _messages.c.keys() if c != "received_at"}
        | {"received_at": func.clock_timestamp()})
    .on_conflict_do_nothing().returning(_messages.c.message_id),
}


def _extend_statement(dialect: str):
    s = _sessions.c
    if dialect == "postgresql":  # the database's clock; two-argument min and max by name
        now, least, greatest = func.clock_timestamp(), func.least, func.greatest
    else:
        now, least, greatest = bindparam("now"), func.min, func.max
    return (update(_sessions)
            .where(s.id == bindparam("part_id"), s.status == SessionStatus.recording)
            .values(last_message_at=now, messages=s.messages + 1,
                    samples=s.samples + bindparam("add_samples"),
                    first_time_ns=least(s.first_time_ns, bindparam("first_ns")),
                    last_time_ns=greatest(s.last_time_ns, bindparam("last_ns")),
                    max_message_id=greatest(s.max_message_id, bindparam("message_id")))
            .returning(s.first_time_ns, s.last_time_ns, s.samples))


_EXISTS = (select(_messages.c.push_session_id)
           .where(_messages.c.device_id == bindparam("device_id"),
                  _messages.c.session_key == bindparam("session_key"),
                  _messages.c.message_id == bindparam("message_id")))
_DELETE = (delete(_messages)
           .where(_messages.c.device_id == bindparam("device_id"),
                  _messages.c.session_key == bindparam("session_key"),
                  _messages.c.message_id == bindparam("message_id")))
_REPEAT = (update(_sessions).where(_sessions.c.id == bindparam("part_id"))
           .values(repeats=_sessions.c.repeats + 1))


class _Prepared(NamedTuple):
    """A statement compiled once for a dialect, to run on a DBAPI cursor: its SQL, the
    order of its parameters (None: by name), the values compiled into it and the
    conversions of its parameters (a datetime into SQLite's text)."""

    sql: str
    order: tuple[str, ...] | None
    fixed: dict
    convert: dict

    @classmethod
    def of(cls, statement, dialect) -> _Prepared:
        compiled = statement.compile(dialect=dialect)
        convert = {}
        for name, bind in compiled.binds.items():
            processor = bind.type.dialect_impl(dialect).bind_processor(dialect)
            if processor is not None:
                convert[name] = processor
        fixed = {k: v for k, v in compiled.params.items() if v is not None}
        order = tuple(compiled.positiontup) if compiled.positiontup is not None else None
        return cls(str(compiled), order, fixed, convert)

    def parameters(self, values: dict):
        values = {**self.fixed, **values}
        for name, processor in self.convert.items():
            if name in values:
                values[name] = processor(values[name])
        return values if self.order is None else [values[name] for name in self.order]


_PREPARED: dict[tuple[str, str], dict[str, _Prepared]] = {}


def _prepared(dialect) -> dict[str, _Prepared]:
    key = (dialect.name, dialect.driver)
    found = _PREPARED.get(key)
    if found is None:
        found = _PREPARED[key] = {name: _Prepared.of(statement, dialect) for name, statement in {
            "lookup": _LOOKUP, "insert": _INSERT_MESSAGE[dialect.name],
            "extend": _extend_statement(dialect.name), "exists": _EXISTS, "repeat": _REPEAT,
            "delete": _DELETE,
            "progress": trips_repository.PROGRESS}.items()}
    return found


class FastLane:
    """One transaction of a pushed message's common case on a DBAPI connection of the
    engine's pool: the statements above, compiled once per dialect and run on its cursor
    without SQLAlchemy's execution around each (the events, the result's machinery), which
    cost about as much as the database's own work. Begun at once (``BEGIN IMMEDIATE`` on
    SQLite, as the engine's transactions are); rolled back unless :meth:`commit` was
    called. The Core functions below do the same on a SQLAlchemy connection."""

    def __init__(self, engine: Engine) -> None:
        self._statements = _prepared(engine.dialect)
        self._connection = engine.raw_connection()
        try:
            self._cursor = self._connection.cursor()
            if engine.dialect.name == "sqlite":
                self._cursor.execute("BEGIN IMMEDIATE")
        except BaseException:
            self._connection.close()
            raise
        self.postgresql = engine.dialect.name == "postgresql"

    def __enter__(self) -> FastLane:
        return self

    def __exit__(self, *_exc) -> None:
        self.close()

    def _run(self, name: str, values: dict):
        statement = self._statements[name]
        self._cursor.execute(statement.sql, statement.parameters(values))
        return self._cursor

    def placement(self, secret_hash: str, session_key: str) -> Placement | None:
        """The device whose live secret has this hash (None: no such secret, or the device is
        revoked) and the latest part of its session ``session_key`` (one query)."""
        row = self._run("lookup", {"hash": secret_hash, "key": session_key}).fetchone()
        return None if row is None else Placement(*row)

    def insert_message(self, values: dict) -> bool:
        """Store a message unless its key (device, session, messageId) is stored already;
        True when it was stored (one INSERT ... ON CONFLICT DO NOTHING, no exception). On
        PostgreSQL ``received_at`` is the database's clock, whatever ``values`` says."""
        return self._run("insert", values).fetchone() is not None

    def message_exists(self, device_id: str, session_key: str, message_id: int) -> str | None:
        """The push session a stored message belongs to, or None."""
        row = self._run("exists", {"device_id": device_id, "session_key": session_key,
                                   "message_id": message_id}).fetchone()
        return None if row is None else row[0]

    def delete_message(self, device_id: str, session_key: str, message_id: int) -> None:
        """Take back a message this transaction stored."""
        self._run("delete", {"device_id": device_id, "session_key": session_key,
                             "message_id": message_id})

    def count_repeat(self, part_id: str) -> None:
        self._run("repeat", {"part_id": part_id})

    def extend_part(self, part_id: str, *, now, first_ns: int, last_ns: int, message_id: int,
                    samples: int) -> tuple[int, int, int] | None:
        """:func:`extend` on the lane: the part extended by one message if it is still
        recording (its span and samples), else None."""
        row = self._run("extend", {
            "part_id": part_id, "now": now, "add_samples": samples, "first_ns": first_ns,
            "last_ns": last_ns, "message_id": message_id}).fetchone()
        return None if row is None else (int(row[0]), int(row[1]), int(row[2]))

    def set_progress(self, trip_id: str, *, duration_s: float, samples: int) -> None:
        """``app.trips.repository.set_progress`` on the lane."""
        self._run("progress", {"trip_id": trip_id, "duration_s": duration_s,
                               "samples": samples})

    def commit(self) -> None:
        self._connection.commit()

    def close(self) -> None:
        """Back to the pool, which rolls back what was not committed."""
        self._connection.close()


def revoke_secrets(session: Session, device_id: str, now: datetime) -> int:
    """Revoke every live secret of the device; returns how many."""
    return session.execute(
        update(PushSecret).where(PushSecret.device_id == device_id,
                                 PushSecret.revoked_at.is_(None))
        .values(revoked_at=now).execution_options(synchronize_session=False)).rowcount


def now(session: Session):
    """The time a message is received: the database's clock on PostgreSQL, computed by the
    statement that stores it (``clock_timestamp()``, no round trip of its own), this
    process's on SQLite (``app.core.db.database_now``)."""
    if session.get_bind().dialect.name == "postgresql":
        return func.clock_timestamp()
    return utcnow()


def message_exists(session: Session | Connection, device_id: str, session_key: str,
                   message_id: int) -> str | None:
    """The push session a stored message belongs to, or None."""
    return session.scalar(select(PushMessage.push_session_id).where(
        PushMessage.device_id == device_id, PushMessage.session_key == session_key,
        PushMessage.message_id == message_id))


def latest_part(session: Session, device_id: str, session_key: str) -> PushSession | None:
    return session.scalar(
        select(PushSession).where(PushSession.device_id == device_id,
                                  PushSession.session_key == session_key)
        .order_by(PushSession.part.desc()).limit(1)
        .execution_options(populate_existing=True))


def earlier_part_holding(session: Session, device_id: str, session_key: str, part: int,
                         message_id: int) -> str | None:
    """The trip of the latest part before ``part`` whose messageIds reach ``message_id``."""
    return session.scalar(
        select(PushSession.trip_id).where(PushSession.device_id == device_id,
                                          PushSession.session_key == session_key,
                                          PushSession.part < part,
                                          PushSession.max_message_id >= message_id)
        .order_by(PushSession.part.desc()).limit(1))


def count_repeat(session: Session | Connection, push_session_id: str) -> None:
    session.execute(update(PushSession).where(PushSession.id == push_session_id)
                    .values(repeats=PushSession.repeats + 1)
                    .execution_options(synchronize_session=False))


def extend(session: Session, push_session_id: str, *, now: datetime, first_ns: int,
           last_ns: int, message_id: int, samples: int) -> tuple[int, int, int] | None:
    """Add one message to a session that is still recording (one UPDATE, which also locks
    the row until the commit, as the close does); returns its span (ns) and samples, or None
    when it is no longer recording (the sweep closed it meanwhile)."""
    s = PushSession
    stmt = (
        update(s).where(s.id == push_session_id, s.status == SessionStatus.recording)
        .values(last_message_at=now, messages=s.messages + 1, samples=s.samples + samples,
                first_time_ns=case((s.first_time_ns > first_ns, first_ns),
                                   else_=s.first_time_ns),
                last_time_ns=case((s.last_time_ns < last_ns, last_ns), else_=s.last_time_ns),
                max_message_id=case((s.max_message_id < message_id, message_id),
                                    else_=s.max_message_id))
        .returning(s.first_time_ns, s.last_time_ns, s.samples)
        .execution_options(synchronize_session=False)
    )
    row = session.execute(stmt).first()
    return None if row is None else (int(row[0]), int(row[1]), int(row[2]))


def mark_full(session: Session, push_session_id: str) -> bool:
    return session.execute(
        update(PushSession).where(PushSession.id == push_session_id,
                                  PushSession.status == SessionStatus.recording)
        .values(status=SessionStatus.full).execution_options(synchronize_session=False)
    ).rowcount == 1


def due(session: Session, *, quiet_before: datetime, limit: int) -> list[str]:
    """Sessions to close: those that outgrew the longest trip, and those still recording
    whose last message came before ``quiet_before``, oldest first."""
    return list(session.scalars(
        select(PushSession.id).where(or_(
            PushSession.status == SessionStatus.full,
            (PushSession.status == SessionStatus.recording)
            & (PushSession.last_message_at < quiet_before)))
        .order_by(PushSession.last_message_at).limit(limit)))


def lock_open(session: Session, push_session_id: str) -> PushSession | None:
    """The session, locked (skipped when another transaction holds it), if not closed."""
    return session.scalar(
        select(PushSession).where(PushSession.id == push_session_id,
                                  PushSession.status != SessionStatus.closed)
        .with_for_update(skip_locked=True).execution_options(populate_existing=True))


def messages_of(session: Session, push_session_id: str) -> list[PushMessage]:
    """The session's messages, in the time order of their readings."""
    return list(session.scalars(
        select(PushMessage).where(PushMessage.push_session_id == push_session_id)
        .order_by(PushMessage.first_time_ns, PushMessage.message_id)))


def drop_messages(session: Session, push_session_id: str) -> int:
    return session.execute(delete(PushMessage).where(
        PushMessage.push_session_id == push_session_id)).rowcount
