from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class DeviceCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    label: str | None = Field(default=None, max_length=200)


class DeviceCreated(BaseModel):
    device_id: str
    token: str = Field(description="Shown this once; the service keeps only its SHA-256 hash.")


class DeviceToken(BaseModel):
    device_id: str
    token: str = Field(description="The device's new token, shown this once; the one before "
                       "it no longer works.")
