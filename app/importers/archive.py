"""Reading the files of an export (a zip, or a folder) safely.

Uploads come from anyone, so a zip is read with limits: how many members it may
hold, how much it may expand to in total and how strongly a member may be
compressed (a "zip bomb" is a small file that expands to gigabytes), and members
are decompressed in chunks, so that a member lying about its size is stopped
as soon as it passes the limit. Nothing is ever written to disk, but paths that
would escape a folder (``..``, absolute paths) are refused all the same: no app
writes them, so they mean the file was made by hand or by an attacker.
"""

from __future__ import annotations

import io
import os
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from app.importers.base import UploadError

#: The largest upload accepted, in bytes (as sent: the zip or the JSON).
MAX_UPLOAD_BYTES = 256 * 1024 * 1024
#: The most that the members read from one export may expand to, in bytes.
MAX_UNCOMPRESSED_BYTES = 500 * 1024 * 1024
#: The strongest compression accepted for a member larger than 1 MiB once expanded.
MAX_COMPRESSION_RATIO = 200.0
#: The most members (files and folders) a zip may hold.
MAX_MEMBERS = 2000
#: The deepest a data file may sit inside an export (after one top folder is removed).
MAX_DEPTH = 4

_CHUNK = 1 << 20
_IGNORED_PARTS = {"__MACOSX", ".DS_Store", "Thumbs.db"}


def _mib(n: float) -> str:
    return f"{n / (1024 * 1024):.0f} MB"


@dataclass
class Members:
    """The files of one export: relative POSIX paths, read on demand with the limits above."""

    kind: str  # "zip" or "folder"
    names: list[str]
    _read: dict[str, object] = field(repr=False, default_factory=dict)
    _budget: list[int] = field(repr=False, default_factory=lambda: [MAX_UNCOMPRESSED_BYTES])
    _cache: dict[str, bytes] = field(repr=False, default_factory=dict)

    def basenames(self) -> dict[str, str]:
        """Lower-cased file name -> path (the first one when names repeat in subfolders)."""
        out: dict[str, str] = {}
        for n in self.names:
            out.setdefault(PurePosixPath(n).name.lower(), n)
        return out

    def read(self, name: str) -> bytes:
        """The bytes of one member (read once, then kept)."""
        if name not in self._cache:
            reader = self._read[name]
            self._cache[name] = reader(self._budget)  # type: ignore[operator]
        return self._cache[name]

    def describe(self, limit: int = 8) -> str:
        shown = ", ".join(self.names[:limit])
        more = f" and {len(self.names) - limit} more" if len(self.names) > limit else ""
        return (shown + more) if self.names else "no files"


def _check_path(raw: str) -> str | None:
    """The member's path normalised to POSIX, None for ignorable entries; raises on unsafe paths."""
    name = raw.replace("\\", "/")
    if "\x00" in name:
        raise UploadError("The zip holds a file whose name contains a NUL character.", field="zip")
    if name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        raise UploadError(
            f"The zip holds a file with an absolute path ({raw!r}); an app's export only has "
            "paths inside the export.",
            field="zip",
        )
    parts = [p for p in name.split("/") if p not in ("", ".")]
    if any(p == ".." for p in parts):
        raise UploadError(
            f"The zip holds a file whose path leaves the export ({raw!r}); an app's export "
            "only has paths inside the export.",
            field="zip",
        )
    if not parts or name.endswith("/"):
        return None
    if any(p in _IGNORED_PARTS or p.startswith("._") for p in parts):
        return None
    return "/".join(parts)


def _strip_common_folder(names: list[str]) -> dict[str, str]:
    """Map display path -> original path, removing up to two top folders every file shares."""
    mapping = {n: n for n in names}
    for _ in range(2):
        firsts = {n.split("/", 1)[0] for n in mapping}
        if len(firsts) != 1 or any("/" not in n for n in mapping):
            break
        mapping = {n.split("/", 1)[1]: orig for n, orig in mapping.items()}
    return mapping


def open_zip(data: bytes) -> Members:
    """The members of a zip held in memory; :class:`UploadError` for damaged or unsafe zips."""
    if len(data) > MAX_UPLOAD_BYTES:
        raise UploadError(
            f"The zip is {_mib(len(data))}; at most {_mib(MAX_UPLOAD_BYTES)} are accepted.",
            status_code=413,
            field="zip",
        )
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
        infos = zf.infolist()
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, ValueError, OSError):
        raise UploadError(
            "The zip file is damaged or truncated: its table of contents cannot be read "
            "(was the download or the upload cut short?).",
            field="zip",
        ) from None
    if len(infos) > MAX_MEMBERS:
        raise UploadError(
            f"The zip holds {len(infos)} entries; at most {MAX_MEMBERS} are accepted.",
            status_code=413,
            field="zip",
        )
    declared = sum(i.file_size for i in infos)
    if declared > 4 * MAX_UNCOMPRESSED_BYTES:
        raise UploadError(
            f"The zip expands to {_mib(declared)}; at most {_mib(MAX_UNCOMPRESSED_BYTES)} "
            "are read from one export.",
            status_code=413,
            field="zip",
        )
    by_name: dict[str, zipfile.ZipInfo] = {}
    for info in infos:
        name = _check_path(info.filename)
        if name is None:
            continue
        if name.lower() in {n.lower() for n in by_name}:
            raise UploadError(
                f"The zip holds the file {name!r} twice; an app's export holds each file once.",
                field="zip",
            )
        by_name[name] = info
    mapping = _strip_common_folder(list(by_name))
    names = sorted(n for n in mapping if n.count("/") < MAX_DEPTH)

    def reader(info: zipfile.ZipInfo, shown: str):
        def read(budget: list[int]) -> bytes:
            if info.flag_bits & 0x1:
                raise UploadError(
                    f"{shown} in the zip is encrypted; upload the export without a password.",
                    field=shown,
                )
            if info.file_size > budget[0]:
                raise UploadError(
                    f"The zip expands to more than {_mib(MAX_UNCOMPRESSED_BYTES)} "
                    f"({shown} alone is {_mib(info.file_size)}).",
                    status_code=413,
                    field=shown,
                )
            out = io.BytesIO()
            try:
                with zf.open(info) as fh:
                    while True:
                        chunk = fh.read(_CHUNK)
                        if not chunk:
                            break
                        out.write(chunk)
                        size = out.tell()
                        if size > budget[0]:
                            raise UploadError(
                                f"The zip expands to more than {_mib(MAX_UNCOMPRESSED_BYTES)}; "
                                "it is refused as a possible zip bomb.",
                                status_code=413,
                                field=shown,
                            )
                        if size > _CHUNK and size > MAX_COMPRESSION_RATIO * max(
                            info.compress_size, 1
                        ):
                            raise UploadError(
                                f"{shown} in the zip is compressed more than "
                                f"{MAX_COMPRESSION_RATIO:.0f} to 1; it is refused as a possible "
                                "zip bomb.",
                                status_code=413,
                                field=shown,
                            )
            except UploadError:
                raise
            except (zipfile.BadZipFile, EOFError, zlib.error, OSError, ValueError) as exc:
                raise UploadError(
                    f"The zip file is damaged or truncated: {shown} cannot be read to its "
                    f"end ({exc}).",
                    field=shown,
                ) from None
            except NotImplementedError:
                raise UploadError(
                    f"{shown} in the zip uses a compression method pavetrace cannot read; "
                    "expected the usual deflate.",
                    field=shown,
                ) from None
            budget[0] -= out.tell()
            return out.getvalue()

        return read

    members = Members("zip", names)
    for shown in names:
        members._read[shown] = reader(by_name[mapping[shown]], shown)
    return members


def open_folder(path: Path) -> Members:
    """The files of a folder (an unzipped export), read with the same limits as a zip."""
    root = Path(path)
    found: list[str] = []
    for dirpath, dirnames, filenames in os.walk(root):
        rel = Path(dirpath).relative_to(root)
        depth = len(rel.parts)
        dirnames[:] = sorted(
            d for d in dirnames if d not in _IGNORED_PARTS and not d.startswith(".")
        )
        if depth >= MAX_DEPTH:
            dirnames[:] = []
        for f in sorted(filenames):
            if f in _IGNORED_PARTS or f.startswith("."):
                continue
            found.append((rel / f).as_posix())
            if len(found) > MAX_MEMBERS:
                raise UploadError(
                    f"The folder holds more than {MAX_MEMBERS} files; at most {MAX_MEMBERS} "
                    "are accepted.",
                    status_code=413,
                    field="folder",
                )
    mapping = _strip_common_folder(found)
    names = sorted(mapping)

    def reader(full: Path, shown: str):
        def read(budget: list[int]) -> bytes:
            size = full.stat().st_size
            if size > budget[0]:
                raise UploadError(
                    f"The export holds more than {_mib(MAX_UNCOMPRESSED_BYTES)} of data "
                    f"({shown} alone is {_mib(size)}).",
                    status_code=413,
                    field=shown,
                )
            data = full.read_bytes()
            budget[0] -= len(data)
            return data

        return read

    members = Members("folder", names)
    for shown in names:
        members._read[shown] = reader(root / mapping[shown], shown)
    return members
