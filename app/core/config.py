"""The service's settings: one pydantic-settings class, read from ``PAVETRACE_*`` variables."""

from __future__ import annotations

from functools import lru_cache
from typing import Literal

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Every setting of the web service and its workers.

    With no variables at all the service runs on the embedded default: a SQLite
    file in the working folder and an in-process worker.
    """

    model_config = SettingsConfigDict(env_prefix="PAVETRACE_", extra="ignore")

    environment: Literal["development", "production"] = "development"
    database_url: str = "sqlite:///./pavetrace.sqlite3"
    #: Celery broker (``redis://...``); None runs trips in the API process.
    broker_url: str | None = None
    #: Largest accepted request body, after gzip decompression too (bytes).
    #: The default holds a 4-hour trip at 100 Hz in the project's JSON (about 70 MB).
    max_body_bytes: int = Field(default=128 * 1024 * 1024, ge=1024)
    #: Largest bounding box of ``GET /v1/anomalies`` (km^2): a city or county.
    max_bbox_area_km2: float = Field(default=5000.0, gt=0)
    #: Detections this close to a trip's start or end are never published (m).
    privacy_margin_m: float = Field(default=200.0, ge=0)
    #: Smallest and largest merge radius (m); between them 2 sqrt(acc_a^2 + acc_b^2).
    merge_radius_min_m: float = Field(default=5.0, gt=0)
    merge_radius_max_m: float = Field(default=25.0, gt=0)
    #: GPS accuracy assumed when the phone gave none (m).
    default_accuracy_m: float = Field(default=10.0, gt=0)
    #: A trip queued or processing for longer than this is enqueued again (s).
    stuck_after_s: float = Field(default=600.0, gt=0)
    #: How often the sweep for stuck trips runs (s).
    sweep_interval_s: float = Field(default=60.0, gt=0)
    #: Processing attempts before a trip that keeps crashing is marked failed.
    max_attempts: int = Field(default=5, ge=1)
    #: Threads of the embedded worker (used only without a broker).
    embedded_workers: int = Field(default=1, ge=1, le=16)
    #: Run the migrations when the API starts (the embedded default does).
    migrate_on_start: bool | None = None

    @property
    def is_sqlite(self) -> bool:
        return self.database_url.startswith("sqlite")

    @property
    def should_migrate_on_start(self) -> bool:
        if self.migrate_on_start is not None:
            return self.migrate_on_start
        return self.is_sqlite

    @model_validator(mode="after")
    def _refuse_unsafe(self) -> Settings:
        if self.merge_radius_max_m < self.merge_radius_min_m:
            raise ValueError(
                "PAVETRACE_MERGE_RADIUS_MAX_M must not be below PAVETRACE_MERGE_RADIUS_MIN_M"
            )
        if self.environment == "production":
            if self.is_sqlite:
                raise ValueError(
                    "PAVETRACE_ENVIRONMENT=production needs PAVETRACE_DATABASE_URL=postgresql+psycopg://..."
                )
            if not self.broker_url:
                raise ValueError(
                "PAVETRACE_ENVIRONMENT=production needs PAVETRACE_BROKER_URL=redis://..."
            )
        return self


@lru_cache
def get_settings() -> Settings:
    """The settings of this process, read once from the environment."""
    return Settings()
