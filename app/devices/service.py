from __future__ import annotations

import hashlib
import secrets

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.devices.models import Device


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def create_device(*, session: Session, label: str | None) -> tuple[Device, str]:
    """Register a device; returns it with its token (32 random bytes, stored hashed)."""
    token = secrets.token_urlsafe(32)
    device = Device(token_hash=hash_token(token), label=label)
    session.add(device)
    session.flush()
    return device, token


def device_for_token(*, session: Session, token: str) -> Device | None:
    """The device holding ``token``, or None."""
    if len(token) > 200:
        return None
    return session.scalar(select(Device).where(Device.token_hash == hash_token(token)))
