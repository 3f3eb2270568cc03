"""The queries of push sessions and messages."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import case, delete, func, or_, select, update
from sqlalchemy.orm import Session

from app.core.db import utcnow
from app.devices.models import Device
from app.push.models import PushMessage, PushSecret, PushSession, SessionStatus


def device_of_secret(session: Session, secret_hash: str) -> Device | None:
    """The device whose live secret has this hash, if the device is not revoked (one query)."""
    return session.scalar(
        select(Device).join(PushSecret, PushSecret.device_id == Device.id)
        .where(PushSecret.secret_hash == secret_hash, PushSecret.revoked_at.is_(None),
               Device.revoked_at.is_(None)))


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


def message_exists(session: Session, device_id: str, session_key: str,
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


def count_repeat(session: Session, push_session_id: str) -> None:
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
