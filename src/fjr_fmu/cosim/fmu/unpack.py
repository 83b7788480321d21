"""The safe unpacking of an archive (an .ssp, an .fmu): every member
checked before anything is written, the bytes counted while writing, and
the rule of every XML document read (no DTD, no entities).

Members may not leave the extraction folder or nest deeper than MAX_DEPTH
folders; an archive may unpack to at most ``limit`` bytes (EXTRACT_LIMIT
unless --max-extract-mb says otherwise), declared and actual. An SSPError
says why.
"""

from __future__ import annotations

import zipfile
from pathlib import Path, PurePosixPath

from ..errors import SSPError

EXTRACT_LIMIT = 500e6     # bytes an archive may unpack to (--max-extract-mb)
MAX_DEPTH = 64            # folders an archive member or a source may be nested in


def refuse_dtd(data: bytes, where) -> None:
    """An SSPError if the document ``data`` (from ``where``) declares a DTD
    or entities: refused before parsing, so no entity is ever expanded or
    fetched. The rule of every XML document read: SSDs, .ssv files and
    FMUs' modelDescription.xml."""
    if b"<!DOCTYPE" in data or b"<!ENTITY" in data:
        raise SSPError(f"{where}: DOCTYPE declarations (DTDs, entities) are not allowed")


def model_description_problem(fmu: Path, limit: float = EXTRACT_LIMIT) -> str | None:
    """Why the modelDescription.xml of the FMU archive ``fmu`` may not be
    read (a DTD or entities), or None (also when it cannot be read at all:
    the reading says why)."""
    try:
        with zipfile.ZipFile(fmu) as z:
            checked_members(fmu, z, limit, {PurePosixPath("modelDescription.xml")})
            with z.open("modelDescription.xml") as md:
                refuse_dtd(md.read(int(limit) + 1), f"{fmu.name}: modelDescription.xml")
    except SSPError as e:
        return str(e)
    except (zipfile.BadZipFile, KeyError, OSError):
        return None
    return None


def extract(archive: Path, target: Path, limit: float, wanted=None) -> None:
    """Unpack the members of a zip ``archive`` named in ``wanted`` (all if
    None) into ``target``, at most ``limit`` bytes: their declared sizes are
    checked before anything is written, the bytes actually written while
    writing. Member names that would leave ``target`` or nest deeper than
    MAX_DEPTH folders are refused. An SSPError says why; zipfile's errors
    (not a zip, a corrupt member) go on."""
    with zipfile.ZipFile(archive) as z:
        members = checked_members(archive, z, limit, wanted)
        written = 0
        for member in members:
            path = target.joinpath(*PurePosixPath(member.filename).parts)
            if member.is_dir():
                path.mkdir(parents=True, exist_ok=True)
                continue
            path.parent.mkdir(parents=True, exist_ok=True)
            with z.open(member) as src, open(path, "xb") as dst:
                while chunk := src.read(1 << 20):
                    written += len(chunk)
                    if written > limit:
                        raise SSPError(f"{archive}: {member.filename} unpacks to more than the "
                                       f"limit of {limit / 1e6:g} MB (--max-extract-mb raises it)")
                    dst.write(chunk)


def checked_members(archive: Path, z: zipfile.ZipFile, limit: float, wanted=None) -> list:
    """The members of ``z`` named in ``wanted`` (all if None), once their
    names and declared sizes are checked (see :func:`extract`)."""
    members, seen = z.infolist(), set()
    for member in members:
        _check_member(archive, member.filename)
        if member.filename in seen:
            raise SSPError(f"{archive}: member {member.filename!r} appears twice")
        seen.add(member.filename)
    if wanted is not None:
        members = [m for m in members if PurePosixPath(m.filename) in wanted and not m.is_dir()]
    declared = sum(m.file_size for m in members)
    if declared > limit:
        raise SSPError(f"{archive}: unpacks to {declared / 1e6:.6g} MB, more than the limit of "
                       f"{limit / 1e6:g} MB (--max-extract-mb raises it)")
    return members


def _check_member(archive: Path, filename: str) -> None:
    name = PurePosixPath(filename)
    if name.is_absolute() or ".." in name.parts or "\\" in filename:
        raise SSPError(f"{archive}: member {filename!r} would be written "
                       f"outside the extraction folder")
    check_depth(f"{archive}: member", filename)


def check_depth(what: str, path: str) -> None:
    """Refuse a path nested deeper than MAX_DEPTH folders (a zip with 2000
    of them reached Python's recursion limit in the folder making)."""
    depth = len(PurePosixPath(path).parts) - 1
    if depth >= MAX_DEPTH:
        raise SSPError(f"{what} {path[:60]!r}... is nested {depth} folders deep (at most {MAX_DEPTH})")
