"""Agency API keys: made, listed and revoked by ``pavetrace agency-key``, kept hashed as
device tokens are, sent as ``X-API-Key`` (never confused with a device's Bearer token),
logged by name and never by key; an unknown or revoked key is 401 in the service's shape."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from app.agencies.models import AgencyKey
from app.agencies.service import AgencyKeyError, create_key, key_for
from app.cli import main
from app.core.config import Settings, get_settings
from app.devices.service import hash_token
from app.fleet.phone import Phone
from app.main import create_app
from app.run import migrate

ROOT = Path(__file__).resolve().parents[2]
BOX = "151.20,-33.87,151.21,-33.86"


def test_keys_are_kept_hashed_as_device_tokens_are(session):
    made, key = create_key(session=session, name="Roads Dept")
    other, other_key = create_key(session=session, name="roads-2")
    stored = session.scalar(select(AgencyKey).where(AgencyKey.id == made.id))
    assert stored.key_hash == hash_token(key) != hash_token(other_key)
    assert key not in repr([getattr(stored, c.key) for c in AgencyKey.__table__.columns])
    assert len(key) >= 43  # 32 random bytes
    assert key_for(session=session, key=key).name == "Roads Dept"
    assert key_for(session=session, key=key + "x") is None
    assert key_for(session=session, key="k" * 500) is None
    for bad in ("", " ", "-dash-first", "new\nline", "x" * 201, "tab\there"):
        with pytest.raises(AgencyKeyError, match="is not a key name"):
            create_key(session=session, name=bad)
    with pytest.raises(AgencyKeyError, match="already a key named 'Roads Dept'"):
        create_key(session=session, name="Roads Dept")


@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)])
def database(request, tmp_path, monkeypatch):
    """A database of its own, named in PAVETRACE_DATABASE_URL as the command reads it."""
    from .conftest import drop_postgres_database, fresh_postgres_database

    name = f"pavetrace_test_agency_keys_{os.getpid()}"
    if request.param == "sqlite":
        url = f"sqlite:///{tmp_path / 'keys.sqlite3'}"
    else:
        url = fresh_postgres_database(name)
        migrate(url=url)
    monkeypatch.setenv("PAVETRACE_DATABASE_URL", url)
    get_settings.cache_clear()
    yield url
    get_settings.cache_clear()
    if request.param != "sqlite":
        drop_postgres_database(name)


def _cli(capsys, *argv) -> tuple[int, str, str]:
    status = main(["agency-key", *argv])
    out, err = capsys.readouterr()
    return status, out, err


def test_the_command_makes_lists_and_revokes_keys(database, capsys):
    assert _cli(capsys, "list")[:2] == (0, "(no agency key; pavetrace agency-key create NAME "
                                           "makes one)\n")
    status, out, _ = _cli(capsys, "create", "City of Turin")
    assert status == 0
    key = out.splitlines()[1]
    assert "shown only now" in out
    assert "X-API-Key" in out
    status, out, _ = _cli(capsys, "list")
    assert status == 0
    assert out.startswith("City of Turin\tcreated ")
    assert out.rstrip().endswith("\tlive")
    assert key not in out
    assert hash_token(key) not in out

    settings = Settings(database_url=database, migrate_on_start=database.startswith("sqlite"))
    with TestClient(create_app(settings)) as c:
        assert c.get(f"/v1/anomalies?bbox={BOX}", headers={"X-API-Key": key}).status_code == 200
        assert _cli(capsys, "revoke", "City of Turin")[0] == 0
        r = c.get(f"/v1/anomalies?bbox={BOX}", headers={"X-API-Key": key})
        assert r.status_code == 401  # refused at once: nothing is cached
    status, out, _ = _cli(capsys, "list")
    assert "\trevoked " in out
    assert "live" not in out

    assert _cli(capsys, "create", "City of Turin")[::2] == (
        2, "pavetrace agency-key create: There is already a key named 'City of Turin'; choose "
        "another name (a revoked key keeps its name).\n")
    status, _, err = _cli(capsys, "revoke", "City of Turin")
    assert (status, err) == (2, "pavetrace agency-key revoke: The key 'City of Turin' was "
                                "already revoked.\n")
    status, _, err = _cli(capsys, "revoke", "Nobody")
    assert status == 2
    assert "There is no key named 'Nobody'" in err
    status, _, err = _cli(capsys, "create", "bad\nname")
    assert status == 2
    assert "is not a key name" in err


def test_an_unusable_database_is_a_sentence(monkeypatch, capsys):
    monkeypatch.setenv("PAVETRACE_DATABASE_URL", "postgresql+psycopg://nobody@127.0.0.1:1/none")
    get_settings.cache_clear()
    try:
        status, _, err = _cli(capsys, "list")
    finally:
        get_settings.cache_clear()
    assert status == 2
    assert err.startswith("pavetrace agency-key list: the database cannot be used (")
    assert "PAVETRACE_DATABASE_URL" in err
    assert "\n" not in err.rstrip("\n")


@pytest.fixture(scope="module")
def client(stack_client):
    return stack_client


@pytest.fixture(scope="module")
def key(client) -> str:
    with client.app.state.runtime.session_factory() as s:
        _made, key = create_key(session=s, name="Roads Dept")
        s.commit()
    return key


def test_requests_are_logged_by_the_keys_name_never_the_key(client, key, caplog):
    caplog.set_level(logging.INFO, logger="pavetrace.agency_requests")
    r = client.get(f"/v1/anomalies?bbox={BOX}&min_observations=1", headers={"X-API-Key": key})
    assert r.status_code == 200
    lines = [rec.getMessage() for rec in caplog.records
             if rec.name == "pavetrace.agency_requests"]
    assert lines == [f"agency key 'Roads Dept': GET /v1/anomalies?bbox={BOX}"
                     "&min_observations=1 200"]
    caplog.clear()
    assert client.get("/v1/anomalies/987654321", headers={"X-API-Key": key}).status_code == 404
    assert client.get(f"/v1/anomalies?bbox={BOX}",
                      headers={"X-API-Key": key[:-1]}).status_code == 401
    assert client.get(f"/v1/anomalies?bbox={BOX}").status_code == 200  # no key: no line
    lines = [rec.getMessage() for rec in caplog.records
             if rec.name == "pavetrace.agency_requests"]
    assert lines == ["agency key 'Roads Dept': GET /v1/anomalies/987654321 404",
                     "GET /v1/anomalies: refused an unknown X-API-Key"]
    assert key not in caplog.text
    assert key[:-1] not in caplog.text


def test_unknown_and_revoked_keys_are_401_in_the_error_shape(client, key):
    for path in (f"/v1/anomalies?bbox={BOX}", "/v1/anomalies/1"):
        r = client.get(path, headers={"X-API-Key": "no-such-key"})
        assert r.status_code == 401
        assert r.json() == {
            "detail": "The X-API-Key header holds no agency's key, or a revoked one; ask the "
                      "service's operators for a key (pavetrace agency-key create NAME).",
            "field": "X-API-Key"}
        assert r.headers["WWW-Authenticate"] == 'ApiKey header="X-API-Key"'


def test_an_agency_key_is_no_device_token_and_a_device_token_no_agency_key(client, key):
    phone = Phone(client, "not an agency")
    r = client.get(f"/v1/anomalies?bbox={BOX}", headers={"X-API-Key": phone.token})
    assert r.status_code == 401
    assert r.json()["field"] == "X-API-Key"
    as_bearer = {"Authorization": f"Bearer {key}"}
    r = client.get(f"/v1/anomalies?bbox={BOX}&mine=true", headers=as_bearer)
    assert (r.status_code, r.json()["detail"]) == (401, "The bearer token is not valid.")
    assert client.get("/v1/trips/some-trip", headers=as_bearer).status_code == 401
    assert client.post("/v1/trips", content=b"{}", headers={
        "X-API-Key": key, "Content-Type": "application/json"}).status_code == 401


def test_the_log_line_is_written_under_the_services_own_logging(tmp_path):
    """Without any logging configured (as under ``pavetrace serve``, whose uvicorn configures
    only its own loggers), the line still reaches stderr; the key never does."""
    script = f"""
from fastapi.testclient import TestClient
from app.agencies.service import create_key
from app.core.config import Settings
from app.main import create_app
with TestClient(create_app(Settings(database_url="sqlite:///{tmp_path / 'log.sqlite3'}"))) as c:
    with c.app.state.runtime.session_factory() as s:
        _made, key = create_key(session=s, name="Harbour Authority")
        s.commit()
    assert c.get("/v1/anomalies?bbox={BOX}", headers={{"X-API-Key": key}}).status_code == 200
    print(key)
"""
    done = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                          text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0, done.stderr
    key = done.stdout.strip().splitlines()[-1]
    assert f"INFO:     agency key 'Harbour Authority': GET /v1/anomalies?bbox={BOX} 200" \
        in done.stderr
    assert key not in done.stderr
