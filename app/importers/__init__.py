"""Importers: what phones and apps upload, turned into the engine's :class:`~app.engine.Recording`.

- the project's own JSON (:mod:`app.importers.native`),
- Sensor Logger's zipped CSV and JSON exports (:mod:`app.importers.sensorlogger`),
- phyphox's zipped CSV export (:mod:`app.importers.phyphox`).

:func:`load_upload` (bytes and a content type, for the web service) and
:func:`load_path` (a file or folder, for the command line) recognise the kind
by its contents and return an :class:`ImportedTrip`; anything they cannot use is
an :class:`UploadError` with an HTTP status and one sentence.
"""

from app.importers.base import ImportedTrip, UploadError
from app.importers.upload import default_client_trip_id, load_path, load_upload

__all__ = ["ImportedTrip", "UploadError", "default_client_trip_id", "load_path", "load_upload"]
