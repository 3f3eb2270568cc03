"""Columns of numbers from the CSV files and JSON records that phone apps write.

A :class:`Table` is one file (or one sensor's records) with named columns; its
:meth:`Table.numbers` turns a column into floats and names the row and the text
when a cell is not a number. Empty cells and ``NaN`` are "not known" where the
caller allows it. The delimiter (comma, tab or semicolon, phyphox lets the user
choose) and a decimal comma are detected from the file.
"""

from __future__ import annotations

import csv
import math

import numpy as np

from app.importers.base import UploadError

_MISSING = {"", "nan", "-nan", "+nan", "null", "none", "na", "n/a"}


def _decode(data: bytes, name: str) -> str:
    if b"\x00" in data[:4096]:
        raise UploadError(
            f"{name} is not a text file (it holds binary data); expected CSV.", field=name
        )
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return data.decode("latin-1")


class _Columns:
    """Columns looked up by name, case-insensitively; a missing one is an UploadError."""

    name: str
    header: list[str]

    def find(self, *names: str) -> int | None:
        """Index of the first column whose name is one of ``names`` (case-insensitive)."""
        lower = [h.lower() for h in self.header]
        for n in names:
            if n.lower() in lower:
                return lower.index(n.lower())
        return None

    def require(self, column: str, expected: str) -> int:
        i = self.find(column)
        if i is None:
            raise self._missing(column, expected)
        return i

    def _missing(self, column: str, expected: str) -> UploadError:
        raise NotImplementedError


class Table(_Columns):
    """One CSV file: a header and text rows, parsed into numbers column by column."""

    def __init__(
        self, name: str, header: list[str], lines: list[str], delimiter: str, decimal_comma: bool
    ) -> None:
        self.name = name
        self.header = header
        self._lines = lines
        self._delimiter = delimiter
        self._decimal_comma = decimal_comma
        self._rows: list[list[str]] | None = None

    @classmethod
    def from_csv(cls, data: bytes, name: str) -> Table:
        """Parse the header of a CSV file; :class:`UploadError` for an empty or binary file."""
        text = _decode(data, name)
        lines = text.splitlines()
        while lines and not lines[-1].strip():
            lines.pop()
        if not lines or not lines[0].strip():
            raise UploadError(
                f"{name} is empty; expected a header line and rows of numbers.", field=name
            )
        first = lines[0]
        if first.count("\t") > 0:
            delimiter = "\t"
        elif first.count(";") > first.count(","):
            delimiter = ";"
        else:
            delimiter = ","
        header = [h.strip() for h in next(csv.reader([first], delimiter=delimiter))]
        sample = "".join(lines[1:20])
        decimal_comma = delimiter != "," and "," in sample
        return cls(name, header, lines[1:], delimiter, decimal_comma)

    @property
    def n_rows(self) -> int:
        return len(self._lines)

    def _missing(self, column: str, expected: str) -> UploadError:
        return UploadError(
            f"{self.name} has no {column!r} column; expected the columns {expected} "
            f"(found: {', '.join(self.header) or 'none'}).",
            field=f"{self.name}:{column}",
        )

    def _split_rows(self) -> list[list[str]]:
        if self._rows is None:
            self._rows = list(csv.reader(self._lines, delimiter=self._delimiter))
        return self._rows

    def numbers(self, index: int, *, allow_missing: bool = False) -> np.ndarray:
        """Column ``index`` as floats; missing cells NaN when ``allow_missing``, else an error."""
        column = self.header[index]
        if not self._decimal_comma and self._rows is None:
            try:  # numpy's C parser: fast and small; on any trouble the loop below says where
                out = np.loadtxt(
                    self._lines,
                    delimiter=self._delimiter,
                    usecols=[index],
                    dtype=float,
                    comments=None,
                    quotechar='"',
                    ndmin=1,
                )
            except ValueError:
                pass
            else:
                if out.shape == (len(self._lines),) and (allow_missing or np.all(np.isfinite(out))):
                    return out
        rows = self._split_rows()
        out = np.empty(len(rows))
        for r, row in enumerate(rows):
            cell = row[index].strip() if index < len(row) else ""
            if cell.lower() in _MISSING:
                if not allow_missing:
                    raise UploadError(
                        f"{self.name} row {r + 2} has no value in column {column!r}; "
                        "expected a number.",
                        field=f"{self.name}:{column}",
                    )
                out[r] = math.nan
                continue
            if self._decimal_comma:
                cell = cell.replace(",", ".")
            try:
                out[r] = float(cell)
            except ValueError:
                raise UploadError(
                    f"{self.name} row {r + 2} holds {cell[:40]!r} in column {column!r}, "
                    "which is not a number.",
                    field=f"{self.name}:{column}",
                ) from None
        if not allow_missing and not np.all(np.isfinite(out)):
            r = int(np.argmax(~np.isfinite(out)))
            raise UploadError(
                f"{self.name} row {r + 2} holds a value that is not finite in column {column!r}.",
                field=f"{self.name}:{column}",
            )
        return out


class RecordTable(_Columns):
    """One sensor's records of a JSON export (a list of objects), read like a :class:`Table`."""

    def __init__(self, name: str, records: list[dict]) -> None:
        self.name = name
        self._records = records
        header: list[str] = []
        seen: set[str] = set()
        for rec in records[:50]:
            for k in rec:
                if k not in seen:
                    seen.add(k)
                    header.append(k)
        self.header = header

    @property
    def n_rows(self) -> int:
        return len(self._records)

    def _missing(self, column: str, expected: str) -> UploadError:
        return UploadError(
            f"The {self.name} records have no {column!r} value; expected {expected} "
            f"(found: {', '.join(self.header) or 'none'}).",
            field=f"{self.name}.{column}",
        )

    def numbers(self, index: int, *, allow_missing: bool = False) -> np.ndarray:
        key = self.header[index]
        values = [rec.get(key) for rec in self._records]
        try:  # strings of numbers (the app's way) or numbers; on any trouble the loop says where
            out = np.array(values, dtype=float)
        except (TypeError, ValueError):
            pass
        else:
            if out.shape == (len(values),) and (allow_missing or np.all(np.isfinite(out))):
                return out
        out = np.empty(len(self._records))
        for r, rec in enumerate(self._records):
            value = rec.get(key)
            if isinstance(value, bool):
                value = None if allow_missing else str(value)
            if value is None or (isinstance(value, str) and value.strip().lower() in _MISSING):
                if not allow_missing:
                    raise UploadError(
                        f"{self.name} record {r + 1} has no {key!r} value; expected a number.",
                        field=f"{self.name}.{key}",
                    )
                out[r] = math.nan
                continue
            try:
                out[r] = float(value)
            except (TypeError, ValueError):
                raise UploadError(
                    f"{self.name} record {r + 1} holds {str(value)[:40]!r} for {key!r}, "
                    "which is not a number.",
                    field=f"{self.name}.{key}",
                ) from None
        if not allow_missing and not np.all(np.isfinite(out)):
            r = int(np.argmax(~np.isfinite(out)))
            raise UploadError(
                f"{self.name} record {r + 1} holds a value that is not finite for {key!r}.",
                field=f"{self.name}.{key}",
            )
        return out

    def strings(self, key: str) -> list[str]:
        return [str(rec.get(key, "")) for rec in self._records]
