"""The rows of a sweep on disk: one CSV line per finished run, appended
in one write and fsync'ed, read back (a last line cut short dropped), and
the runs already done for ``--resume``."""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path
from typing import Iterator

from .spec import SpecError


def _line(values: list[object]) -> str:
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerow(
        [repr(v) if isinstance(v, float) else v for v in values])
    return out.getvalue()


class RowWriter:
    """Appends whole lines: one os.write and one fsync per group of rows
    (a chunk's)."""

    def __init__(self, path: Path, columns: list[str]):
        self.path, self.columns = path, columns
        new = not path.exists()
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        except OSError as e:
            raise OSError(f"cannot write the sweep to {path}: {e.strerror}") from None
        if new:
            self._write(_line(columns))

    def rows(self, rows: list[dict[str, object]]) -> None:
        if rows:
            self._write("".join(_line([values.get(c, "") for c in self.columns]) for values in rows))

    def _write(self, text: str) -> None:
        os.write(self.fd, text.encode())
        os.fsync(self.fd)

    def close(self) -> None:
        os.close(self.fd)


def read_rows(path: Path) -> tuple[list[str], Iterator[list[str]]]:
    """Header and rows of a sweep CSV (streamed); a last line cut short
    is dropped."""
    f = open(path, newline="")
    header = next(csv.reader([f.readline()]), [])

    def rows():
        with f:
            for line in f:
                if line.endswith("\n"):
                    yield next(csv.reader([line]))
    return header, rows()


def resumable(path: Path, columns: list[str], names: tuple[str, ...]) -> set[tuple[str, ...]]:
    """The varied values of the rows already in ``path``; a cut last line
    is cut off the file, so the next row starts on a line of its own."""
    header, rows = read_rows(path)
    if header != columns:
        raise SpecError(f"--resume: {path} has other columns than this sweep "
                        f"({','.join(header[:len(names)])} ...)")
    done = {tuple(row[:len(names)]) for row in rows}
    with open(path, "rb+") as f:
        data_end = f.seek(0, os.SEEK_END)
        if data_end:
            f.seek(max(data_end - 65536, 0))
            tail = f.read()
            if not tail.endswith(b"\n"):
                f.truncate(data_end - len(tail) + tail.rfind(b"\n") + 1)
    return done

