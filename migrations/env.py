"""Alembic environment: the URL comes from the Config (set by app.run.migrate)
or from the service's settings (PAVETRACE_DATABASE_URL)."""

from __future__ import annotations

from alembic import context

# Every model must be imported so that the metadata is complete.
from app.agencies import models as _agencies  # noqa: F401
from app.anomalies import models as _anomalies  # noqa: F401
from app.core.config import get_settings
from app.core.db import Base, make_engine
from app.devices import models as _devices  # noqa: F401
from app.roughness import models as _roughness  # noqa: F401
from app.trips import models as _trips  # noqa: F401
from app.vehicles import models as _vehicles  # noqa: F401

config = context.config
target_metadata = Base.metadata


def _url() -> str:
    return config.get_main_option("sqlalchemy.url") or get_settings().database_url


def run_offline() -> None:
    context.configure(url=_url(), target_metadata=target_metadata, literal_binds=True)
    with context.begin_transaction():
        context.run_migrations()


def run_online() -> None:
    connection = config.attributes.get("connection")
    if connection is not None:
        context.configure(connection=connection, target_metadata=target_metadata)
        with context.begin_transaction():
            context.run_migrations()
        return
    engine = make_engine(_url())
    try:
        with engine.connect() as conn:
            context.configure(connection=conn, target_metadata=target_metadata,
                              render_as_batch=conn.dialect.name == "sqlite")
            with context.begin_transaction():
                context.run_migrations()
            conn.commit()
    finally:
        engine.dispose()


if context.is_offline_mode():
    run_offline()
else:
    run_online()
