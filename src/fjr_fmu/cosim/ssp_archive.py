"""An SSP system's files as they come: a folder or an .ssp archive (a zip
file), the archive's SSDs and what one of them references unpacked into
a temporary folder (each member checked by :mod:`fjr_fmu.cosim.fmu.unpack`),
and an FMU's variable names read from its archive without unpacking it."""

from __future__ import annotations

import os
import shutil
import stat
import tempfile
import zipfile
from pathlib import Path, PurePosixPath

from .errors import SSPError
from .fmu import EXTRACT_LIMIT, checked_members, extract, refuse_dtd
from .ssp_xml import NS, SSD_NAME, _parser


def _safe_extract(archive: Path, limit: float) -> Path:
    """The SSDs at the root of an .ssp (its variants), unpacked into a new
    temporary folder (what one of them references: :func:`_extract_sources`)."""
    target = Path(tempfile.mkdtemp(prefix="fjr_ssp_"))
    try:
        try:
            with zipfile.ZipFile(archive) as z:
                names = z.namelist()
            if SSD_NAME not in names:
                raise SSPError(f"{archive}: no {SSD_NAME} at the root of the archive")
            extract(archive, target, limit,
                    {PurePosixPath(n) for n in names if "/" not in n and n.endswith(".ssd")})
        except (zipfile.BadZipFile, OSError, EOFError) as e:
            raise SSPError(f"{archive}: not an SSP archive (a zip file): {e}") from None
    except BaseException:
        shutil.rmtree(target, ignore_errors=True)
        raise
    return target


def _extract_sources(archive: Path, target: Path, limit: float, ssd: Path) -> None:
    """The files the SSD ``ssd`` references that are not unpacked into
    ``target`` yet (another variant's FMUs are), unpacked from ``archive``."""
    wanted = {m for m in _referenced(ssd) if not target.joinpath(*m.parts).exists()}
    try:
        extract(archive, target, limit, wanted)
    except (zipfile.BadZipFile, OSError, EOFError) as e:
        raise SSPError(f"{archive}: not an SSP archive (a zip file): {e}") from None


def _referenced(ssd: Path) -> set[PurePosixPath]:
    """The files an SSD names as sources (components, parameter files),
    read without validation: what extraction needs; the full reading
    checks them."""
    from lxml import etree
    try:
        root = etree.fromstring(ssd.read_bytes(), _parser())
    except etree.XMLSyntaxError:
        return set()                           # the full reading reports it
    return {PurePosixPath(el.get("source")) for el in root.iter(f"{{{NS['ssd']}}}Component",
                                                                 f"{{{NS['ssd']}}}ParameterBinding")
            if el.get("source")}


def input_kind(path: Path) -> str:
    """"file" or "folder"; anything else (missing, a FIFO, a device) is
    refused without opening it."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise SSPError(f"{path}: no such file or folder") from None
    except OSError as e:
        raise SSPError(f"{path}: cannot be read: {e.strerror}") from None
    if stat.S_ISDIR(mode):
        return "folder"
    if not stat.S_ISREG(mode):
        raise SSPError(f"{path}: not a regular file or folder (a FIFO, device or socket)")
    return "file"


def fmu_variable_names(fmu: Path, limit: float = EXTRACT_LIMIT) -> set[str]:
    """Variable names of an FMU, from its modelDescription.xml alone (none
    if it cannot be read within ``limit`` bytes: the run says why)."""
    from lxml import etree
    try:
        with zipfile.ZipFile(fmu) as z:
            checked_members(fmu, z, limit, {PurePosixPath("modelDescription.xml")})
            with z.open("modelDescription.xml") as md:
                data = md.read(int(limit) + 1)[:int(limit)]
        refuse_dtd(data, fmu)
        root = etree.fromstring(data, _parser())
    except (zipfile.BadZipFile, KeyError, OSError, etree.XMLSyntaxError, SSPError):
        return set()
    return {sv.get("name") for sv in root.iter("ScalarVariable")}
