"""The simulator is pure: importing it pulls in no web, database or task-queue package."""

import subprocess
import sys


def test_simulator_imports_only_numpy_and_scipy():
    code = (
        "import sys, app.simulator\n"
        "bad = {'fastapi', 'sqlalchemy', 'celery', 'redis', 'pydantic', 'httpx', 'psycopg',"
        " 'alembic', 'geoalchemy2', 'matplotlib', 'uvicorn'}\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
