from __future__ import annotations

import hashlib
import secrets

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from app.core.db import utcnow
from app.core.errors import Unauthorized
from app.devices.models import Device

#: Random bytes of a token (``secrets.token_urlsafe``): 256 bits.
TOKEN_BYTES = 32


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def new_token() -> str:
    return secrets.token_urlsafe(TOKEN_BYTES)


def create_device(*, session: Session, label: str | None) -> tuple[Device, str]:
    """Register a device; returns it with its token (32 random bytes, stored hashed)."""
    token = new_token()
    device = Device(token_hash=hash_token(token), label=label)
    session.add(device)
    session.flush()
    return device, token


def device_for_token(*, session: Session, token: str) -> Device | None:
    """The device holding ``token``, or None (also for a revoked device)."""
    if len(token) > 200:
        return None
    return session.scalar(select(Device).where(Device.token_hash == hash_token(token),
                                               Device.revoked_at.is_(None)))


def _swap_token(session: Session, device: Device, **values) -> bool:
    """Replace the device's token hash if it is still the one the request came with (two
    rotations at once: the second finds the hash changed and is refused)."""
    stmt = (update(Device).where(Device.id == device.id,
                                 Device.token_hash == device.token_hash,
                                 Device.revoked_at.is_(None))
            .values(**values).execution_options(synchronize_session=False))
    return session.execute(stmt).rowcount == 1


def rotate_token(*, session: Session, device: Device) -> str:
    """Give the device a new token; the one it had stops working when this commits."""
    token = new_token()
    if not _swap_token(session, device, token_hash=hash_token(token)):
        raise Unauthorized("The bearer token was rotated or revoked meanwhile; it is no "
                           "longer valid.")
    return token


def revoke_device(*, session: Session, device: Device) -> None:
    """Revoke the device: its token stops working and no token will work for it again (the
    hash of a token nobody was given replaces its own). Its trips, their results and their
    detections in the anomaly map stay."""
    if not _swap_token(session, device, token_hash=hash_token(new_token()),
                       revoked_at=utcnow()):
        raise Unauthorized("The bearer token was rotated or revoked meanwhile; it is no "
                           "longer valid.")
