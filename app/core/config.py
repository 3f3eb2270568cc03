"""The service's settings: one pydantic-settings class, read from ``PAVETRACE_*`` variables."""

from __future__ import annotations

import json
from functools import lru_cache
from typing import Annotated, Literal
from urllib.parse import urlsplit

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict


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
    #: A trip still queued this long after its job was sent, never claimed, has its job sent
    #: again (a job lost with the broker, or with a worker before it claimed the trip) (s).
    stuck_after_s: float = Field(default=600.0, gt=0)
    #: How often the sweep runs (s): it takes back the trips whose lease lapsed and sends the
    #: jobs that are due (a crash's backoff over, a lost job). A killed worker's trip runs
    #: again at most ``lease_s + sweep_interval_s`` after its last heartbeat.
    sweep_interval_s: float = Field(default=5.0, gt=0)
    #: Processing attempts before a trip that keeps crashing (or keeps killing its worker)
    #: is marked failed.
    max_attempts: int = Field(default=5, ge=1)
    #: How long a worker holds the trip it processes without renewing its lease (s); a lease
    #: that lapsed (its worker was killed) is taken back by the sweep. Six heartbeats: a
    #: worker slowed down for a few seconds (a busy machine, a database failover) keeps it.
    lease_s: float = Field(default=30.0, gt=0)
    #: How often the working process renews its lease (s).
    heartbeat_s: float = Field(default=5.0, gt=0)
    #: Wait before the first retry of a trip whose processing crashed (s); each further retry
    #: waits ``retry_backoff_factor`` times longer (5, 15, 45, 135 s: with ``max_attempts``
    #: 5 a trip that always crashes ends failed about four minutes after its first attempt).
    retry_backoff_s: float = Field(default=5.0, gt=0)
    retry_backoff_factor: float = Field(default=3.0, ge=1)
    #: The longest wait between two retries (s).
    retry_backoff_max_s: float = Field(default=600.0, gt=0)
    #: Redis gives a message that is not acknowledged (``acks_late``: not before its trip is
    #: processed) to another worker after this long (s). The sweep restarts a dead worker's
    #: trip well before (``lease_s + sweep_interval_s``), so the broker's copy finds it done
    #: or taken and is dropped; a trip processed for longer than this gets one duplicate
    #: delivery, dropped too (its lease is live). Longer than any countdown Celery holds
    #: (Celery's documentation, "Redis: Visibility timeout").
    broker_visibility_timeout_s: float = Field(default=300.0, gt=0)
    #: Days a trip's raw upload is kept after it was received; then the sweep drops it and
    #: keeps the result (profile, anomalies, roughness). A trip whose upload was dropped can
    #: never be processed again. 0: kept for ever.
    raw_upload_retention_days: float = Field(default=30.0, ge=0)
    #: How often the sweep looks for uploads past their retention (s): an hour, since a day's
    #: precision is all the retention promises. While a batch comes back full it goes on at
    #: every sweep (``sweep_interval_s``) until the backlog is gone.
    raw_upload_retention_interval_s: float = Field(default=3600.0, gt=0)
    #: Uploads dropped in one transaction: short enough that the sweep, which also takes back
    #: lapsed leases, never stalls on it.
    raw_upload_retention_batch: int = Field(default=200, ge=1, le=100_000)
    #: Devices one client address may register (``POST /v1/devices``), in the rate notation
    #: of the ``limits`` package ("10/hour", "100 per day"; empty: no limit). A phone registers
    #: once; ten an hour leave room for a household or an office behind one address, and
    #: reinstalls, but not for a script minting devices.
    registration_rate_limit: str = "10/hour"
    #: Uploads one device may send (``POST /v1/trips``), in the same notation. An app that
    #: uploads every minute of driving sends 60 an hour; 120 leave room for its retries.
    upload_rate_limit: str = "120/hour"
    #: Proxies in front of the API that append the client's address to X-Forwarded-For. 0 (the
    #: default): the header is ignored and the client address is the TCP peer's; N: the
    #: address N entries from the right of X-Forwarded-For (the one the outermost trusted
    #: proxy saw), since whatever a client writes there itself stands to the left.
    trusted_proxy_hops: int = Field(default=0, ge=0, le=10)
    #: Threads of the embedded worker (used only without a broker).
    embedded_workers: int = Field(default=1, ge=1, le=16)
    #: Run the migrations when the API starts (the embedded default does).
    migrate_on_start: bool | None = None
    #: The URL at which clients reach the service's root (``https://pavetrace.example.org``);
    #: links in answers (``self``, ``next``) start with it. None: links are relative
    #: (``/v1/anomalies?...``), never built from the request's Host header.
    public_base_url: str | None = None
    #: Host names the API answers to (``api.example.org``, ``*.example.org``; a comma-separated
    #: list in the variable); a request with another Host header is refused with 400. Empty:
    #: any host (the embedded default on a laptop).
    allowed_hosts: Annotated[list[str], NoDecode] = Field(default_factory=list)
    #: Uploads decoded at once by one API process. Decoding is CPU-bound and holds the GIL for
    #: most of its time, so more than the machine's cores gives no speed, only memory (a
    #: 3-hour trip at 100 Hz, 46 MB of JSON, takes about 0.8 s and 230 MiB while it is
    #: decoded, measured with tracemalloc on the 2-core development machine).
    max_concurrent_decodes: int = Field(default=2, ge=1, le=64)
    #: How long an upload waits for a decoding slot before it is refused with 503 (s). A
    #: one-minute trip decodes in about 2 ms (measured as above), so 32 clients at once pass
    #: well within it; a queue of 3-hour trips does not.
    decode_wait_s: float = Field(default=1.0, ge=0)
    #: The Retry-After of that 503 (s): a few times a 3-hour trip's decoding time.
    decode_retry_after_s: int = Field(default=5, ge=1)
    #: Distinct devices whose trips must have seen an anomaly before it is published (shown
    #: to anyone by ``GET /v1/anomalies``). One script can register any number of devices, but
    #: one device alone cannot put a pothole on the public map; its own detections stay
    #: visible to it (``mine=true``) and to agencies (``X-API-Key``).
    publish_min_devices: int = Field(default=2, ge=1)
    #: Origins whose browser pages may read the public routes (``/v1/anomalies...``,
    #: ``/healthz``) across origins (CORS): ``*`` (the default: the map is public) or a
    #: comma-separated list such as ``https://roads.example.gov``. Empty: no CORS headers.
    #: The device routes never answer CORS.
    cors_origins: Annotated[list[str], NoDecode] = Field(default_factory=lambda: ["*"])
    #: The background tiles of the map page (``GET /``): an XYZ tile URL as Leaflet takes it
    #: ({z}, {x}, {y}; {s} for subdomains). The default is OpenStreetMap's standard tiles,
    #: whose tile usage policy (operations.osmfoundation.org/policies/tiles) asks for the
    #: attribution below. Empty: no background tiles. The browser fetches them, never the
    #: service; where they cannot be reached (a closed network) the map keeps a plain
    #: background and everything else works.
    map_tile_url: str = Field(default="https://tile.openstreetmap.org/{z}/{x}/{y}.png",
                              max_length=500)
    #: The attribution shown with those tiles (HTML, as Leaflet shows it).
    map_tile_attribution: str = Field(
        default='&copy; <a href="https://www.openstreetmap.org/copyright">OpenStreetMap</a> '
        "contributors", max_length=500)
    #: Where the map page opens, until the reader moves it (WGS 84 degrees and a zoom level
    #: of 0 to 19). The default is the middle of the simulated town that ``pavetrace fleet``
    #: drives over (the simulator's origin, app/simulator/road.py).
    map_center_lat: float = Field(default=37.2290, ge=-85, le=85)
    map_center_lon: float = Field(default=-80.4139, ge=-180, le=180)
    map_zoom: int = Field(default=15, ge=0, le=19)
    #: A Sensor Logger push session whose last message came this long ago is closed and
    #: becomes a trip (s): the app pushes every batch period (about 1 s and up), so two
    #: minutes of silence is a recording that stopped (or a phone that lost its network for
    #: longer than a tunnel).
    push_quiet_s: float = Field(default=120.0, gt=0)
    #: Largest push message (bytes, after gzip too): 413 above it. A 10 s batch of every
    #: motion sensor at 200 Hz is about 2.5 MB of the app's JSON.
    push_max_message_bytes: int = Field(default=4 * 1024 * 1024, ge=1024)
    #: Threads of one API process that store push messages at once; 0: one on SQLite (one
    #: writer at a time), four on PostgreSQL (``app.push.writer.PUSH_THREADS``).
    push_threads: int = Field(default=0, ge=0, le=64)

    @property
    def is_sqlite(self) -> bool:
        return self.database_url.startswith("sqlite")

    @property
    def should_migrate_on_start(self) -> bool:
        if self.migrate_on_start is not None:
            return self.migrate_on_start
        return self.is_sqlite

    @field_validator("allowed_hosts", "cors_origins", mode="before")
    @classmethod
    def _comma_list(cls, value):
        """A list given as ``a, b, c`` (or as JSON) in the environment."""
        if isinstance(value, str):
            text = value.strip()
            if text.startswith("["):
                return json.loads(text)
            return [part.strip() for part in text.split(",") if part.strip()]
        return value

    @field_validator("cors_origins")
    @classmethod
    def _check_origins(cls, value: list[str]) -> list[str]:
        for origin in value:
            if origin == "*":
                continue
            parts = urlsplit(origin)
            if parts.scheme not in ("http", "https") or not parts.netloc \
                    or parts.path not in ("", "/") or parts.query or parts.fragment:
                raise ValueError(
                    f"PAVETRACE_CORS_ORIGINS holds {origin!r}; give * or origins as a browser "
                    "sends them, scheme and host (and port) only: https://roads.example.gov")
        if "*" in value and len(value) > 1:
            raise ValueError("PAVETRACE_CORS_ORIGINS is * or a list of origins, not both")
        return [o if o == "*" else o.rstrip("/").lower() for o in value]

    @field_validator("allowed_hosts")
    @classmethod
    def _lower_hosts(cls, value: list[str]) -> list[str]:
        for h in value:
            name = h.split("]")[-1] if h.startswith("[") else h  # [::1] has colons of its own
            if "/" in name or ":" in name or ("*" in h and h != "*" and not h.startswith("*.")):
                raise ValueError(
                    f"PAVETRACE_ALLOWED_HOSTS holds {h!r}; give host names without scheme, port "
                    "or path (api.example.org, *.example.org or *)")
        return [h.lower() for h in value]

    @field_validator("registration_rate_limit", "upload_rate_limit")
    @classmethod
    def _check_rate(cls, value: str, info) -> str:
        from limits import parse

        text = value.strip()
        if text:
            try:
                parse(text)
            except ValueError:
                raise ValueError(
                    f"PAVETRACE_{info.field_name.upper()} is {value!r}; give a rate such as "
                    "10/hour or 120 per hour (empty: no limit)") from None
        return text

    @field_validator("public_base_url")
    @classmethod
    def _check_base_url(cls, value: str | None) -> str | None:
        if value is None or not value.strip():
            return None
        parts = urlsplit(value.strip())
        if parts.scheme not in ("http", "https") or not parts.netloc or parts.query \
                or parts.fragment:
            raise ValueError(
                f"PAVETRACE_PUBLIC_BASE_URL is {value!r}; give an absolute http(s) URL without "
                "query or fragment, such as https://pavetrace.example.org")
        return value.strip().rstrip("/")

    @model_validator(mode="after")
    def _refuse_unsafe(self) -> Settings:
        if self.lease_s < 2 * self.heartbeat_s:
            raise ValueError(
                f"PAVETRACE_LEASE_S ({self.lease_s:g} s) must be at least twice "
                f"PAVETRACE_HEARTBEAT_S ({self.heartbeat_s:g} s): a lease must outlive a "
                "missed heartbeat"
            )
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
