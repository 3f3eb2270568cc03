"""The transport of an upload: its Content-Encoding undone (gzip, with the size limit applied
to the decompressed body: 413; any other encoding: 415), then the body decoded and checked
(:func:`app.trips.decoding.read_upload`)."""

from __future__ import annotations

import zlib

from app.core.config import Settings
from app.core.errors import InvalidInput, PayloadTooLarge, UnsupportedMediaType
from app.trips.decoding import Upload, read_upload


def decode_transfer(body: bytes, content_encoding: str | None, settings: Settings,
                    limit: int | None = None) -> bytes:
    """Undo ``Content-Encoding: gzip`` with the size limit (``limit``, else
    ``max_body_bytes``) applied to the decompressed body."""
    limit = settings.max_body_bytes if limit is None else limit
    enc = (content_encoding or "identity").strip().lower()
    if enc in ("", "identity"):
        return body
    if enc not in ("gzip", "x-gzip"):
        raise UnsupportedMediaType(
            f"Content-Encoding {enc!r} is not accepted; send gzip or nothing.",
            field="Content-Encoding")
    d = zlib.decompressobj(16 + zlib.MAX_WBITS)
    try:
        out = d.decompress(body, limit + 1)
    except zlib.error:
        raise InvalidInput("The body is not valid gzip.", field="Content-Encoding") from None
    if len(out) > limit or d.unconsumed_tail:
        raise PayloadTooLarge(f"The decompressed body is larger than the limit of {limit} bytes.")
    if not d.eof:
        raise InvalidInput("The gzip body is truncated.", field="Content-Encoding")
    if d.unused_data:
        raise InvalidInput("The body holds data after the end of its gzip stream.",
                           field="Content-Encoding")
    return out


def decode_request(
    body: bytes, *, content_encoding: str | None, content_type: str | None,
    filename: str | None, client_trip_id: str | None, vehicle_id: str | None,
    wheelbase_m: float | None, received_at: float, settings: Settings,
) -> Upload:
    """The request's body as a checked :class:`Upload`: gzip undone, then
    :func:`read_upload`. CPU-bound (about 0.8 s for a 3-hour trip): the endpoint runs it in a
    worker thread, within one of the process's decoding slots."""
    data = decode_transfer(body, content_encoding, settings)
    return read_upload(data, content_type=content_type, filename=filename,
                       client_trip_id=client_trip_id, vehicle_id=vehicle_id,
                       wheelbase_m=wheelbase_m, received_at=received_at,
                       gzip_body=body if data is not body else None)
