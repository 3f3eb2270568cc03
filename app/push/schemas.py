from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, Field


class PushUrl(BaseModel):
    url: str = Field(description="What to paste into Sensor Logger's HTTP Push URL: "
                     "PAVETRACE_PUBLIC_BASE_URL (else the address this request reached) "
                     "followed by path. Shown this once; the service keeps only the hash of "
                     "its secret")
    path: str = Field(description="The URL's path, /v1/push/sensorlogger/{secret}")
    created_at: datetime
    quiet_s: float = Field(description="A recording becomes a trip once no message came for "
                           "this long (PAVETRACE_PUSH_QUIET_S)")


class PushAccepted(BaseModel):
    """What a push message became. Sensor Logger reads only the status (200)."""

    outcome: Literal["stored", "repeat", "late", "empty"] = Field(
        description="stored: kept for its session's trip; repeat: this messageId of the "
        "session was stored before (kept once); late: its session's trip was already made, "
        "so it is not used; empty: it holds no reading pavetrace uses (accelerometer, "
        "gravity, gyroscope, location...), as the app's test push")
    trip_id: str | None = Field(description="The trip the session makes (GET "
                                "/v1/trips/{trip_id}); null for an empty message")
    message_id: int
