"""CORS: a browser map on an agency's own site reads the public routes (``/v1/anomalies``,
``/v1/anomalies/{id}``, ``/healthz``), preflight included; the device routes
(``/v1/devices``, ``/v1/trips``, ``/v1/vehicles``) never answer a cross-origin request."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from app.core.config import Settings
from app.fleet.phone import Phone
from app.main import create_app

SITE = "https://roads.example.gov"
BOX = "174.76,-36.85,174.77,-36.84"
PUBLIC = (f"/v1/anomalies?bbox={BOX}", "/v1/anomalies/987654321", "/healthz",
          f"/v1/anomalies?bbox={BOX}&limit=0")  # a 404 and a 422 carry it too
DEVICE_ROUTES = [("POST", "/v1/devices"), ("POST", "/v1/trips"), ("GET", "/v1/trips/some-trip"),
                 ("GET", "/v1/trips/some-trip/profile"), ("GET", "/v1/vehicles/some-car")]


def _preflight(client, path: str, method: str = "GET", headers: str | None = None,
               origin: str = SITE):
    asked = {"Origin": origin, "Access-Control-Request-Method": method}
    if headers:
        asked["Access-Control-Request-Headers"] = headers
    return client.options(path, headers=asked)


@pytest.fixture(scope="module")
def client(stack_client):
    return stack_client


def test_public_routes_answer_any_origin_and_their_preflight(client):
    for path in PUBLIC:
        r = client.get(path, headers={"Origin": SITE})
        assert r.status_code in (200, 404, 422), (path, r.text)
        assert r.headers["Access-Control-Allow-Origin"] == "*", path
        assert "Access-Control-Allow-Credentials" not in r.headers
        pre = _preflight(client, path, headers="X-API-Key")
        assert pre.status_code == 200, (path, pre.text)
        assert pre.headers["Access-Control-Allow-Origin"] == "*"
        assert {m.strip() for m in pre.headers["Access-Control-Allow-Methods"].split(",")} == {
            "GET", "HEAD"}
        assert "x-api-key" in pre.headers["Access-Control-Allow-Headers"].lower()
        assert pre.headers["Access-Control-Max-Age"] == "600"
    # a page may not write there, nor send a device's token
    for method, headers in (("POST", None), ("DELETE", None), ("GET", "Authorization")):
        pre = _preflight(client, f"/v1/anomalies?bbox={BOX}", method=method, headers=headers)
        assert pre.status_code == 400, (method, headers)
        assert pre.json()["detail"].startswith("This cross-origin request is not allowed here")


def test_device_routes_answer_no_cross_origin_request(client):
    phone = Phone(client, "cors")
    for method, path in DEVICE_ROUTES:
        r = client.request(method, path, headers={**phone.headers, "Origin": SITE})
        assert r.status_code < 500, (method, path, r.text)
        assert not any(h.lower().startswith("access-control-") for h in r.headers), (path, r)
        pre = _preflight(client, path, method=method, headers="Authorization")
        assert pre.status_code == 405, (path, pre.text)  # no OPTIONS route, no CORS answer
        assert not any(h.lower().startswith("access-control-") for h in pre.headers), path
        assert "Access-Control-Allow-Origin" not in pre.headers


def test_a_configured_list_allows_only_its_origins(tmp_path):
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'cors.sqlite3'}",
                        cors_origins="https://roads.example.gov, https://maps.example.org:8443")
    with TestClient(create_app(settings)) as c:
        for origin in ("https://roads.example.gov", "https://maps.example.org:8443"):
            r = c.get(f"/v1/anomalies?bbox={BOX}", headers={"Origin": origin})
            assert r.headers["Access-Control-Allow-Origin"] == origin
            assert "Origin" in r.headers["Vary"]
            assert _preflight(c, "/healthz", origin=origin).status_code == 200
        r = c.get(f"/v1/anomalies?bbox={BOX}", headers={"Origin": "https://evil.example"})
        assert r.status_code == 200
        assert "Access-Control-Allow-Origin" not in r.headers
        pre = _preflight(c, "/healthz", origin="https://evil.example")
        assert pre.status_code == 400
        assert pre.json() == {"detail": "This cross-origin request is not allowed here (origin): "
                              "the public routes allow GET and HEAD, the X-API-Key header, "
                              "and the origins of PAVETRACE_CORS_ORIGINS."}


def test_an_empty_list_turns_cors_off(tmp_path):
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'off.sqlite3'}", cors_origins="")
    with TestClient(create_app(settings)) as c:
        r = c.get(f"/v1/anomalies?bbox={BOX}", headers={"Origin": SITE})
        assert r.status_code == 200
        assert "Access-Control-Allow-Origin" not in r.headers


@pytest.mark.parametrize(("value", "words"), [
    ("roads.example.gov", "origins as a browser sends them"),
    ("https://roads.example.gov/map", "origins as a browser sends them"),
    ("*, https://roads.example.gov", "not both"),
])
def test_bad_origins_are_refused_with_a_sentence(value, words):
    with pytest.raises(ValueError, match=words):
        Settings(cors_origins=value)


def test_the_variable_is_read_as_a_comma_separated_list(monkeypatch):
    monkeypatch.setenv("PAVETRACE_CORS_ORIGINS", "https://A.example.gov/,https://b.example.org")
    assert Settings().cors_origins == ["https://a.example.gov", "https://b.example.org"]
