"""Agency API keys: made by ``pavetrace agency-key create NAME`` (the key is printed once),
kept only as a hash, the same SHA-256 as device tokens (``app.devices.service.hash_token``)."""

from __future__ import annotations

import re
import secrets
from collections.abc import Sequence

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.agencies.models import AgencyKey
from app.core.db import utcnow
from app.devices.service import hash_token

#: A key's name, shown in the request log and by ``agency-key list``: letters, digits and
#: ``. _ @ -`` and spaces inside, so that a log line can never be forged through it.
NAME_PATTERN = re.compile(r"[^\W_][\w .@-]{0,199}")
#: Random bytes of a key, as of a device token: 256 bits, beyond any guessing.
KEY_BYTES = 32
#: Longer than any key this module makes: such a header is refused before it is hashed.
MAX_KEY_CHARS = 200


class AgencyKeyError(ValueError):
    """A key cannot be made or revoked; the message says why."""


def check_name(name: str) -> str:
    name = name.strip()
    if not NAME_PATTERN.fullmatch(name):
        raise AgencyKeyError(
            f"{name!r} is not a key name: use 1 to 200 letters, digits, spaces and . _ @ -, "
            "starting with a letter or digit (for example 'city-of-turin').")
    return name


def create_key(*, session: Session, name: str) -> tuple[AgencyKey, str]:
    """A new key named ``name`` (unique among all keys, revoked ones included, so that a log
    line names one key); returns it with the key itself, which is stored only hashed."""
    name = check_name(name)
    if session.scalar(select(AgencyKey.id).where(AgencyKey.name == name)) is not None:
        raise AgencyKeyError(f"There is already a key named {name!r}; choose another name "
                             "(a revoked key keeps its name).")
    key = secrets.token_urlsafe(KEY_BYTES)
    agency_key = AgencyKey(name=name, key_hash=hash_token(key))
    session.add(agency_key)
    session.flush()
    return agency_key, key


def key_for(*, session: Session, key: str) -> AgencyKey | None:
    """The live (not revoked) agency key ``key`` is, or None."""
    if not key or len(key) > MAX_KEY_CHARS:
        return None
    return session.scalar(select(AgencyKey).where(AgencyKey.key_hash == hash_token(key),
                                                  AgencyKey.revoked_at.is_(None)))


def list_keys(*, session: Session) -> Sequence[AgencyKey]:
    return session.scalars(select(AgencyKey).order_by(AgencyKey.id)).all()


def revoke_key(*, session: Session, name: str) -> AgencyKey:
    """Revoke the key named ``name``: from now on it is answered 401."""
    agency_key = session.scalar(select(AgencyKey).where(AgencyKey.name == name.strip()))
    if agency_key is None:
        raise AgencyKeyError(f"There is no key named {name.strip()!r} "
                             "(pavetrace agency-key list shows them).")
    if agency_key.revoked_at is not None:
        raise AgencyKeyError(f"The key {agency_key.name!r} was already revoked.")
    agency_key.revoked_at = utcnow()
    session.flush()
    return agency_key
