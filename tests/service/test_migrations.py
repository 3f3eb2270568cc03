"""The migrations are code: they build the models' schema on both databases, and go down
and up again."""

from __future__ import annotations

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import create_engine, inspect

from app.core.db import Base
from app.core.runtime import alembic_config, migrate


def _differences(url: str) -> list:
    engine = create_engine(url)
    with engine.connect() as conn:
        diffs = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    engine.dispose()
    # what the models do not map on purpose: PostGIS's geom and tables, SQLite's R*Tree
    ignored = ("geom", "anomalies_rtree", "spatial_ref_sys")
    return [d for d in diffs if not any(name in repr(d) for name in ignored)]


def test_sqlite_schema_matches_the_models_and_goes_down_and_up(tmp_path):
    url = f"sqlite:///{tmp_path / 'm.sqlite3'}"
    migrate(url=url)
    assert _differences(url) == []
    engine = create_engine(url)
    assert "anomalies_rtree" in inspect(engine).get_table_names()
    engine.dispose()
    command.downgrade(alembic_config(url), "base")
    engine = create_engine(url)
    assert set(inspect(engine).get_table_names()) == {"alembic_version"}
    engine.dispose()
    migrate(url=url)
    assert _differences(url) == []


@pytest.mark.postgres
def test_postgres_schema_matches_the_models_with_a_gist_index(postgres_url):
    assert _differences(postgres_url) == []
    engine = create_engine(postgres_url)
    indexes = {i["name"] for i in inspect(engine).get_indexes("anomalies")}
    engine.dispose()
    assert "ix_anomalies_geom" in indexes


@pytest.mark.postgres
def test_postgres_goes_down_and_up():
    from .conftest import drop_postgres_database, fresh_postgres_database

    name = "pavetrace_test_migrations"
    url = fresh_postgres_database(name)
    try:
        migrate(url=url)
        command.downgrade(alembic_config(url), "base")
        engine = create_engine(url)
        tables = set(inspect(engine).get_table_names()) - {"spatial_ref_sys"}
        engine.dispose()
        assert tables == {"alembic_version"}
        migrate(url=url)
        assert _differences(url) == []
    finally:
        drop_postgres_database(name)
